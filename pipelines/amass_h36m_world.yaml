# AMASS -> a world corpus for pre-training as the uplifting authors did: every resampled
# sequence stored once and whole, 17 Human3.6M joints at 50 Hz in the AMASS world frame
# (z up, metres), no placement, no views, no cuts. The views are drawn at training time,
# a new one for every window and pass, from the Human3.6M rig named below (its 28
# subject-camera pairs, as the authors draw them) by the placement rule below
# (`mocap_pipeline.loader`, views="fresh"). About a quarter of the size of a 4-view corpus.
# Real data paths come from the environment (or --input / --body-models / --output):
#   AMASS_ROOT, BODY_MODELS, CORPUS_OUT, H36M_REGRESSOR: as in amass_h36m.yaml.
# Readers of stored views (uplift evaluate / predict, `export --format videopose3d`) need a
# view corpus: make one with amass_h36m.yaml (or target datasets with `mocap-pipeline h36m`).
input: ${AMASS_ROOT}
body_models: ${BODY_MODELS}
output: ${CORPUS_OUT}
regressor: ${H36M_REGRESSOR}
allow_approximate_regressor: false
joint_set: h36m17
fps: 50.0
splits: uplift_paper
fps_overrides: {}
store: world
# the rig and placement rule the training loader draws each window's view with (recorded
# in the manifest's config and its `world` block)
rig: h36m
placement:
  margin_px: 10.0
  near_m: 0.5
  max_retries: 32
  method: view
  min_root_depth_m: 3.0
  max_root_depth_m: 10.0
format: parquet
shard_frames: 500000
shard_order: mixed
seed: 0
