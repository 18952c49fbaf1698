# AMASS -> MPI-INF-3DHP-like corpus: 17 joints in 3DHP test-set order, 25 Hz (the rate the
# paper samples every 3DHP recording to), 4 views per clip drawn from the training cameras of
# a real 3DHP calibration file. Real data paths come from the environment
# (or --input / --body-models / --output on the command line):
#   AMASS_ROOT     the extracted AMASS archive (<ROOT>/<SUBSET>/<SUBJECT>/<SEQ>.npz)
#   BODY_MODELS    folder with smplh/{male,female,neutral}/model.npz (AMASS "Extended
#                  SMPL+H", 16 betas), dmpls/<gender>/model.npz, smplx/SMPLX_<GENDER>.npz
#   CORPUS_OUT     output folder or URI
#   MPI_INF_3DHP_CALIBRATION  one training sequence's camera.calibration, e.g.
#                  <3DHP>/S1/Seq1/camera.calibration (the studio's 14 calibrated cameras);
#                  the rig keeps the training cameras 0, 1, 2, 4, 5, 6, 7, 8 (the dataset's
#                  'vnect' set: chest high, knee high, two angled down; see
#                  mocap_pipeline/sources/mpi_inf_3dhp/training_set.py for why)
# Without the training set: `rig: mpi_inf_3dhp` is the test-set rig, published intrinsics
# with extrinsics INVENTED for this project (the test set publishes none); say so wherever
# its corpora are used.
# The regressor `mpi_inf_3dhp17` is the shipped hand-annotated approximation (no fitted
# SMPL regressor for 3DHP's joints comes with the common code bases): it is used knowingly
# here, `allow_approximate_regressor: true`. How far each joint is from 3DHP's definition,
# where that is known: regressors/README.md. A fitted matrix of your own: give its path.
input: ${AMASS_ROOT}
body_models: ${BODY_MODELS}
output: ${CORPUS_OUT}
regressor: mpi_inf_3dhp17
allow_approximate_regressor: true
joint_set: mpi_inf_3dhp17
fps: 25.0
splits: uplift_paper
# AMASS metadata disagrees between releases for some subsets; state the rate you trust.
fps_overrides: {}
rig: ${MPI_INF_3DHP_CALIBRATION}
views_per_sequence: 4
placement:
  margin_px: 10.0
  near_m: 0.5
  max_retries: 32
  min_clip_frames: 81
  root_slack_m: 1.0
  clip_frames: 0
  # view: the root may leave the rig's floor region as long as every joint stays in the
  # image and the root's depth in [min_root_depth_m, max_root_depth_m]; long walks then
  # stay whole clips far more often (benchmarks/bench_placement.py). region: the old rule.
  method: view
  min_root_depth_m: 3.0
  max_root_depth_m: 10.0
format: parquet
shard_frames: 500000
# inputs spread over the shards in a seeded order (one split per shard), so a training
# loader's pool of shards sees every subset at once
shard_order: mixed
seed: 0
