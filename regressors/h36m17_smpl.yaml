# APPROXIMATE Human3.6M 17-joint regressor for the real SMPL / SMPL-H mesh (V = 6890),
# hand-annotated from published vertex ids and the model's own skeleton joints.
# For the fitted matrix (J_regressor_h36m.npy) see README.md.
name: h36m17_smpl
joint_set: h36m17
topology: smpl
num_vertices: 6890
approximate: true
source: regressors/h36m17_smpl.yaml (hand-annotated)
description: >-
  APPROXIMATE stand-in for the fitted Human3.6M regressor, not a fit: limbs are SMPL's own
  hip/knee/ankle/shoulder/elbow/wrist joints, pelvis the mean of SMPL's hips, spine SMPL's
  spine2, thorax half neck half spine3, neck/nose the nose-tip vertex 332, head the middle
  of the ear vertices 583 and 4071 (vertex ids from smplx's vertex_ids table). Expect
  differences of a few centimetres from Human3.6M's own joints (most on the spine, thorax,
  neck/nose and head rows); fine for pre-training, not for benchmark numbers.
joints:
  pelvis: {kinematic: {left_hip: 0.5, right_hip: 0.5}}
  right_hip: {kinematic: {right_hip: 1.0}}
  right_knee: {kinematic: {right_knee: 1.0}}
  right_ankle: {kinematic: {right_ankle: 1.0}}
  left_hip: {kinematic: {left_hip: 1.0}}
  left_knee: {kinematic: {left_knee: 1.0}}
  left_ankle: {kinematic: {left_ankle: 1.0}}
  spine: {kinematic: {spine2: 1.0}}
  thorax: {kinematic: {neck: 0.5, spine3: 0.5}}
  neck_nose: {vertices: [332], weights: [1.0], note: nose tip}
  head: {vertices: [583, 4071], weights: [0.5, 0.5], note: left and right ear}
  left_shoulder: {kinematic: {left_shoulder: 1.0}}
  left_elbow: {kinematic: {left_elbow: 1.0}}
  left_wrist: {kinematic: {left_wrist: 1.0}}
  right_shoulder: {kinematic: {right_shoulder: 1.0}}
  right_elbow: {kinematic: {right_elbow: 1.0}}
  right_wrist: {kinematic: {right_wrist: 1.0}}
