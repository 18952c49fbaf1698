# The 24 skeleton joints of SMPL in kinematic order (the `kinematic` regressor's default).
name: smpl24
description: >-
  SMPL's own 24 skeleton joints. On SMPL-H and SMPL-X models the two hand joints (22, 23)
  are taken as the middle-finger base joints, which is where SMPL puts them.
names: [pelvis, left_hip, right_hip, spine1, left_knee, right_knee, spine2, left_ankle,
        right_ankle, spine3, left_foot, right_foot, neck, left_collar, right_collar, head,
        left_shoulder, right_shoulder, left_elbow, right_elbow, left_wrist, right_wrist,
        left_hand, right_hand]
parents: [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
root: 0
flip_left: [1, 4, 7, 10, 13, 16, 18, 20, 22]
flip_right: [2, 5, 8, 11, 14, 17, 19, 21, 23]
