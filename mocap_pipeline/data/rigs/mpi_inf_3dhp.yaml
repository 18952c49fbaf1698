# MPI-INF-3DHP test-set cameras (intrinsics as published with the test set).
#
# TS1-TS4 (studio, green screen) were filmed by training camera 8: 2048 x 2048 px,
#   focal about 1500.17 px, principal point about (1017.39, 1043.03), no distortion given.
# TS5-TS6 (outdoor) were filmed by a 1920 x 1080 camera with the distortion below, in the
#   usual Brown-Conrady (OpenCV / Bouguet) convention: distortion_model opencv.
#
# Extrinsics are NOT published for the test set (its annotations are in camera
# coordinates). The poses below are a plausible placement chosen for this project, not
# measured: each camera stands on the -y side of the stage at about chest height and looks
# at a point 0.9 m above the stage centre, at 3 to 5 m (cam 8) and 4.5 to 6.5 m (outdoor)
# from subjects in the region; typical subject distances of the test sequences.
# The two cameras belong to different sessions; they only share this world for placement.
# World: z-up, metres, floor z = 0. Camera frame: x right, y down, z forward.
name: mpi_inf_3dhp
description: MPI-INF-3DHP test-set cameras (published intrinsics, extrinsics INVENTED for this project)
world: z-up metres; extrinsics chosen, not published
region: {x_m: [-1.0, 1.0], y_m: [-1.0, 1.0]}
cameras:
  - name: TS1-4/camera8
    width: 2048
    height: 2048
    fx: 1500.17
    fy: 1500.17
    cx: 1017.39
    cy: 1043.03
    k: [0.0, 0.0, 0.0]
    p: [0.0, 0.0]
    distortion_model: opencv
    centre_m: [0.0, -4.0, 1.2]
    look_at_m: [0.0, 0.0, 0.9]
  - name: TS5-6/outdoor
    width: 1920
    height: 1080
    fx: 1683.98345952
    fy: 1672.59370772
    cx: 939.85754016
    cy: 560.140743168
    k: [-0.276859611, 0.131125256, -0.049318332]
    p: [-0.000360494, -0.001149441]
    distortion_model: opencv
    centre_m: [0.0, -5.5, 1.3]
    look_at_m: [0.0, 0.0, 0.9]
