# Human3.6M, N = 81 (the authors' config/h36m_81.json, the paper's ablation recipe):
# batch 256, EMA 0.999 with warm-up, flips as separate samples (each window once plain
# and once mirrored per pass, in one shuffle), no in-batch augmentation.
frames: 81
out_stride: 2
in_strides: [4, 10, 20]
batch_size: 256
in_batch_flip: false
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
phase_draw: authors       # their lockstep stride / phase generators (N = 81)
eval_weights: last        # checkpoint.pt, as the authors report (best.pt is
                          # selected on S9 / S11, the test subjects)
ema: 0.999
centre_stride: 1
val_centre_stride: 4
val_interval: 2
val_flip: true
best_metric: aw_mpjpe_mm
train_split: train
val_split: test           # S9, S11. The authors' README trains with --val_subset none and
                          # evaluates the LAST weights (checkpoint.pt here); best.pt is
                          # selected by AW-MPJPE on these test subjects
model:                  # the paper's model (10,377,254 parameters at 41 tokens)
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
