name: h36m17_synthetic_smplx
joint_set: h36m17
topology: synthetic_smplx
num_vertices: 10475
approximate: true
source: regressors/build_synthetic.py
description: 'h36m17 joints on the project''s SYNTHETIC smplx mesh (not SMPL): each
  row averages about 6 template vertices around a point defined from the model''s
  own rest skeleton; for tests and demos only'
