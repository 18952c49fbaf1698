# AMASS -> Human3.6M-like corpus: 17 Human3.6M joints, 50 Hz, 4 virtual views per clip from
# the Human3.6M rig (28 subject-camera pairs). Real data paths come from the environment
# (or --input / --body-models / --output on the command line):
#   AMASS_ROOT     the extracted AMASS archive (<ROOT>/<SUBSET>/<SUBJECT>/<SEQ>.npz)
#   BODY_MODELS    folder with smplh/{male,female,neutral}/model.npz (AMASS "Extended
#                  SMPL+H", 16 betas), dmpls/<gender>/model.npz, smplx/SMPLX_<GENDER>.npz
#   CORPUS_OUT     output folder or URI
#   H36M_REGRESSOR the fitted Human3.6M regressor J_regressor_h36m.npy (17 x 6890, for SMPL
#                  and SMPL-H bodies; distributed with SPIN), or for the SMPL-X release the
#                  17 x 10475 matrix `mocap-pipeline compose-regressor` makes from it.
#                  Check a download first: `mocap-pipeline check-regressor FILE
#                  --body-models DIR` (a circulating copy has its legs mirrored).
# The shipped hand-annotated `h36m17` regressor is an approximation (joints centimetres
# from Human3.6M's): with real body models a run refuses it unless you also set
# `allow_approximate_regressor: true`.
input: ${AMASS_ROOT}
body_models: ${BODY_MODELS}
output: ${CORPUS_OUT}
regressor: ${H36M_REGRESSOR}
allow_approximate_regressor: false
joint_set: h36m17
fps: 50.0
splits: uplift_paper
# AMASS metadata disagrees between releases for some subsets; state the rate you trust.
fps_overrides: {}
rig: h36m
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
