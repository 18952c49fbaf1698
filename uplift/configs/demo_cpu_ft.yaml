# A CPU-sized fine-tuning of demo_cpu (not a paper recipe): a Human3.6M-format corpus
# (`mocap-pipeline h36m`), 200 steps from the pre-trained weights. Train S1, S5, S6, S7,
# S8; validation on S9, S11 (split test), as h36m_351_pt.
frames: 25
out_stride: 2
in_strides: [2, 4]
batch_size: 64            # 32 windows + their mirrors
in_batch_flip: true
flip: true
shuffle: global
steps_per_epoch: 100
epochs: 2
lr: 5.0e-4
weight_decay: 5.0e-6
lr_decay: 0.85
alpha: [0.5, 0.5]
loss_root: authors
optimizer: authors
precision: fp32
phase_draw: uniform
eval_weights: last        # checkpoint.pt, as the authors report (best.pt is
                          # selected on S9 / S11, the test subjects)
ema: 0.0
centre_stride: 1
val_centre_stride: 4
val_interval: 1
val_flip: true
best_metric: aw_mpjpe_mm
train_split: train
val_split: test
model:                    # demo_cpu's model (245 k parameters at 13 tokens)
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
