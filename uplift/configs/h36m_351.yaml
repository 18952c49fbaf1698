# Human3.6M from scratch, N = 351 (the authors' config/h36m_351.json).
# Train S1, S5, S6, S7, S8 (their trainval); validation on S9, S11 (split test).
frames: 351
out_stride: 5
in_strides: [5, 10, 20]
batch_size: 512           # 256 windows + their mirrors
in_batch_flip: true
flip: true
shuffle: global
steps_per_epoch: 6000
epochs: 120
lr: 4.0e-5
weight_decay: 4.0e-6
lr_decay: 0.99
alpha: [0.5, 0.5]
loss_root: authors        # ground truth root-relative, the prediction not (their train.py)
optimizer: authors        # tfa AdamW as Keras steps it (eps on sqrt(v)); torch: torch's AdamW
precision: fp32           # as theirs; bf16 / fp16 (CUDA) on request
phase_draw: uniform       # their draws are effectively uniform at N = 351
eval_weights: last        # checkpoint.pt, as the authors report (best.pt is
                          # selected on S9 / S11, the test subjects)
ema: 0.0
centre_stride: 1
val_centre_stride: 4
val_interval: 1
val_flip: true
best_metric: aw_mpjpe_mm
train_split: train
val_split: test           # S9, S11. The authors' README trains with --val_subset none and
                          # evaluates the LAST weights (checkpoint.pt here); best.pt is
                          # selected by AW-MPJPE on these test subjects
model:                  # the paper's model (10,404,902 parameters at 71 tokens)
  d_joint: 32
  d_temp: 384             # the paper's text says 348; the code uses 384
  spatial_blocks: 4
  temporal_blocks: 4
  strided_blocks: 3
  heads: 8
  mlp_ratio: 2.0
  drop_path: [0.1, 0.1, 0.0]
  qkv_bias: true
  duta_blocks: 1
