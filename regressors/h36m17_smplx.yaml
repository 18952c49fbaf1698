# APPROXIMATE Human3.6M 17-joint regressor for the real SMPL-X mesh (V = 10475),
# hand-annotated from published vertex ids and the model's own skeleton joints.
name: h36m17_smplx
joint_set: h36m17
topology: smplx
num_vertices: 10475
approximate: true
source: regressors/h36m17_smplx.yaml (hand-annotated)
description: >-
  APPROXIMATE stand-in for a fitted Human3.6M regressor, not a fit: limbs are SMPL-X's own
  hip/knee/ankle/shoulder/elbow/wrist joints, pelvis the mean of its hips, spine its
  spine2, thorax half neck half spine3, neck/nose the nose vertex 9120, head half SMPL-X's
  head joint and half the eye vertices 9448 (left) and 9929 (right) (vertex ids from
  smplx's vertex_ids table; no ear ids are used). Expect differences of a few centimetres
  from Human3.6M's own joints; fine for pre-training, not for benchmark numbers.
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
  neck_nose: {vertices: [9120], weights: [1.0], note: nose}
  head: {vertices: [9448, 9929], weights: [0.25, 0.25], kinematic: {head: 0.5},
         note: eyes and the head joint}
  left_shoulder: {kinematic: {left_shoulder: 1.0}}
  left_elbow: {kinematic: {left_elbow: 1.0}}
  left_wrist: {kinematic: {left_wrist: 1.0}}
  right_shoulder: {kinematic: {right_shoulder: 1.0}}
  right_elbow: {kinematic: {right_elbow: 1.0}}
  right_wrist: {kinematic: {right_wrist: 1.0}}
