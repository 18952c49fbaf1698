# Demo pipeline over the files `mocap-pipeline demo --output demo_out` writes:
#   mocap-pipeline run pipelines/demo.yaml --input demo_out/amass --body-models demo_out/models --output demo_out/corpus2
# The synthetic models are NOT SMPL: the corpus is for trying the tool, not for research.
input: ../demo_out/amass
body_models: ../demo_out/models
output: ../demo_out/corpus_from_pipelines
regressor: h36m17          # picks the shipped regressor matching the model's topology
joint_set: h36m17
fps: 50.0
splits: amass              # shipped split table (mocap_pipeline/data/splits/amass.yaml)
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
format: parquet
shard_frames: 5000
seed: 0
