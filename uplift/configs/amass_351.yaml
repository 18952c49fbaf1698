# AMASS pre-training, N = 351 (the authors' config/amass_351.json).
# An epoch is 6,000 steps; lr and weight decay fall by 0.99 every 6,000 steps.
frames: 351
out_stride: 5
in_strides: [5, 10, 20]
batch_size: 512           # 256 windows + their mirrors
in_batch_flip: true
flip: true
shuffle: global
views: fresh              # a camera of the rig drawn for every window and pass (needs a
                          # corpus with world joints: keep_world, or a world corpus)
view_rule: in_view        # the window placed in the image; authors: their projection
view_root_depth_m: []     # in_view root depths: [] = the rig's own range (H36M 3.1-7.3 m)
steps_per_epoch: 6000
epochs: 100
lr: 4.0e-5
weight_decay: 4.0e-6      # decoupled: fraction of each weight removed per step
lr_decay: 0.99
alpha: [0.5, 0.5]
loss_root: authors        # ground truth root-relative, the prediction not (their train.py)
optimizer: authors        # tfa AdamW as Keras steps it (eps on sqrt(v)); torch: torch's AdamW
precision: fp32           # as theirs; bf16 / fp16 (CUDA) on request
phase_draw: uniform       # their draws are effectively uniform at N = 351
eval_weights: best        # best.pt: selected on the val split (not a test set)
ema: 0.0
centre_stride: 1
val_centre_stride: 8      # DATASET_VAL_3D_SUBSAMPLE_STEP
val_interval: 2
val_flip: true
best_metric: mpjpe_mm     # AMASS has no actions
train_split: train
val_split: val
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
