name: h36m17_synthetic_smpl
joint_set: h36m17
topology: synthetic_smpl
num_vertices: 6890
approximate: true
source: regressors/build_synthetic.py
description: 'h36m17 joints on the project''s SYNTHETIC smpl mesh (not SMPL): each
  row averages about 6 template vertices around a point defined from the model''s
  own rest skeleton; for tests and demos only'
