# AMASS -> MPI-INF-3DHP-like corpus: 17 joints in 3DHP test-set order, 50 Hz, 4 views per clip from
# the 3DHP test-set cameras. Real data paths come from the environment
# (or --input / --body-models / --output on the command line):
#   AMASS_ROOT     the extracted AMASS archive (<ROOT>/<SUBSET>/<SUBJECT>/<SEQ>.npz)
#   BODY_MODELS    folder with smplh/{male,female,neutral}/model.npz (AMASS "Extended
#                  SMPL+H", 16 betas), dmpls/<gender>/model.npz, smplx/SMPLX_<GENDER>.npz
#   CORPUS_OUT     output folder or URI
# The regressor `mpi_inf_3dhp17` is the shipped hand-annotated approximation; for a fitted
# fitted matrix give its path instead (see regressors/README.md).
input: ${AMASS_ROOT}
body_models: ${BODY_MODELS}
output: ${CORPUS_OUT}
regressor: mpi_inf_3dhp17
joint_set: mpi_inf_3dhp17
fps: 50.0
splits: uplift_paper
# AMASS metadata disagrees between releases for some subsets; state the rate you trust.
fps_overrides: {}
rig: mpi_inf_3dhp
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
seed: 0
