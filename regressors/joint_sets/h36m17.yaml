# Human3.6M 17 joints in the order of common uplifting code (VideoPose3D and its followers).
name: h36m17
description: >-
  Human3.6M 17-joint skeleton: pelvis root, legs, spine, thorax, neck/nose, head, arms.
  Left means the subject's own left side.
names: [pelvis, right_hip, right_knee, right_ankle, left_hip, left_knee, left_ankle, spine,
        thorax, neck_nose, head, left_shoulder, left_elbow, left_wrist, right_shoulder,
        right_elbow, right_wrist]
parents: [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
root: 0
flip_left: [4, 5, 6, 11, 12, 13]
flip_right: [1, 2, 3, 14, 15, 16]
