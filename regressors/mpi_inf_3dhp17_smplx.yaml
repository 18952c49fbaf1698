# APPROXIMATE MPI-INF-3DHP 17-joint regressor for the real SMPL-X mesh (V = 10475),
# hand-annotated from published vertex ids and the model's own skeleton joints.
name: mpi_inf_3dhp17_smplx
joint_set: mpi_inf_3dhp17
topology: smplx
num_vertices: 10475
approximate: true
source: regressors/mpi_inf_3dhp17_smplx.yaml (hand-annotated)
description: >-
  APPROXIMATE, not a fit: limbs and neck are SMPL-X's own joints, pelvis the mean of its
  hips, spine the mean of spine1 and spine2, head half the head joint and half the eye
  vertices 9448 / 9929. No published SMPL-X crown vertex is used, so head top is the
  middle of the eye vertices: it sits about 10 cm BELOW the true head top. Use a fitted
  regressor where the head top matters.
joints:
  head_top: {vertices: [9448, 9929], weights: [0.5, 0.5], note: eyes (head top unknown)}
  neck: {kinematic: {neck: 1.0}}
  right_shoulder: {kinematic: {right_shoulder: 1.0}}
  right_elbow: {kinematic: {right_elbow: 1.0}}
  right_wrist: {kinematic: {right_wrist: 1.0}}
  left_shoulder: {kinematic: {left_shoulder: 1.0}}
  left_elbow: {kinematic: {left_elbow: 1.0}}
  left_wrist: {kinematic: {left_wrist: 1.0}}
  right_hip: {kinematic: {right_hip: 1.0}}
  right_knee: {kinematic: {right_knee: 1.0}}
  right_ankle: {kinematic: {right_ankle: 1.0}}
  left_hip: {kinematic: {left_hip: 1.0}}
  left_knee: {kinematic: {left_knee: 1.0}}
  left_ankle: {kinematic: {left_ankle: 1.0}}
  pelvis: {kinematic: {left_hip: 0.5, right_hip: 0.5}}
  spine: {kinematic: {spine1: 0.5, spine2: 0.5}}
  head: {vertices: [9448, 9929], weights: [0.25, 0.25], kinematic: {head: 0.5},
         note: eyes and the head joint}
