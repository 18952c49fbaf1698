# MPI-INF-3DHP 17 joints in the order of its test set (annot_data.mat).
name: mpi_inf_3dhp17
description: >-
  MPI-INF-3DHP test-set 17-joint skeleton. The tree is this project's choice (the dataset
  gives none): pelvis (14) is the root; spine (15) hangs off the pelvis, neck off the spine,
  head off the neck and head top off the head; shoulders off the neck, hips off the pelvis.
names: [head_top, neck, right_shoulder, right_elbow, right_wrist, left_shoulder, left_elbow,
        left_wrist, right_hip, right_knee, right_ankle, left_hip, left_knee, left_ankle,
        pelvis, spine, head]
parents: [16, 15, 1, 2, 3, 1, 5, 6, 14, 8, 9, 14, 11, 12, -1, 14, 1]
root: 14
flip_left: [5, 6, 7, 11, 12, 13]
flip_right: [2, 3, 4, 8, 9, 10]
