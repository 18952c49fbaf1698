# A CPU-sized pre-training for trying the tool (not a paper recipe): the demo's world
# corpus (`mocap-pipeline demo --world`), fresh views, a 245 k-parameter model at N = 25,
# 600 steps: a few minutes on a 2-core laptop CPU. Everything else as amass_351.
frames: 25
out_stride: 2
in_strides: [2, 4]
batch_size: 64            # 32 windows + their mirrors
in_batch_flip: true
flip: true
shuffle: global
views: fresh              # a camera of the rig drawn for every window and pass
view_rule: in_view
view_root_depth_m: []     # the rig's own range
steps_per_epoch: 100
epochs: 6
lr: 2.0e-3                # a small model learns at a larger rate than the paper's
weight_decay: 1.0e-5
lr_decay: 0.85
alpha: [0.5, 0.5]
loss_root: authors
optimizer: authors
precision: fp32
phase_draw: uniform
eval_weights: best
ema: 0.99
centre_stride: 1
val_centre_stride: 4
val_interval: 1
val_flip: true
best_metric: mpjpe_mm
train_split: train
val_split: val
model:                    # 245 k parameters at 13 tokens
  d_joint: 16
  d_temp: 64
  spatial_blocks: 1
  temporal_blocks: 2
  strided_blocks: 3
  heads: 4
  mlp_ratio: 2.0
  drop_path: 0.0
  qkv_bias: true
  duta_blocks: 1
