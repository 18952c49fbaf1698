# APPROXIMATE MPI-INF-3DHP 17-joint regressor for the real SMPL / SMPL-H mesh (V = 6890),
# hand-annotated from published vertex ids and the model's own skeleton joints.
name: mpi_inf_3dhp17_smpl
joint_set: mpi_inf_3dhp17
topology: smpl
num_vertices: 6890
approximate: true
source: regressors/mpi_inf_3dhp17_smpl.yaml (hand-annotated)
description: >-
  APPROXIMATE, not a fit: limbs and neck are SMPL's own joints, pelvis the mean of its
  hips, spine the mean of spine1 and spine2, head the middle of the ear vertices 583 and
  4071, head top the vertex 412 on the crown (ids from smplx's vertex_ids table and the
  SMPL-Anthropometry landmark list). Expect differences of a few centimetres from the
  dataset's own joints; fine for pre-training, not for benchmark numbers.
joints:
  head_top: {vertices: [412], weights: [1.0], note: crown of the head}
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
  head: {vertices: [583, 4071], weights: [0.5, 0.5], note: left and right ear}
