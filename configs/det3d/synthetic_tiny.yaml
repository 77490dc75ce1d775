# Overfit check on the tiny world (tests): the benchmark architecture, no augmentation, trained on the
# 3 train keyframes and evaluated on the same keyframes. It proves the whole chain can learn.
name: synthetic_tiny
points:
  nsweeps: 10
voxel:
  point_range: [-50.0, -50.0, -5.0, 50.0, 50.0, 3.0]
  voxel_size: [0.25, 0.25, 8.0]
  max_points_per_voxel: 1000     # effectively dynamic voxelization: the mean of every point, no shuffle needed
  max_voxels_train: 60000
  max_voxels_eval: 60000
backbone:
  channels: [16, 32, 64]
  blocks: [0, 1, 1]          # stem only at full resolution: the 0.25 m level is the costliest
  residual: false
  z_kernel: 1
  out_channels: 64
neck:
  layer_nums: [0, 2]
  strides: [1, 2]
  channels: [32, 64]
  upsample_strides: [1, 2]
  upsample_channels: [32, 32]
head:
  share_channels: 32
  head_convs: 1
  final_kernel: 1
augment:
  gt_sampling: false
  flip_x: false
  flip_y: false
  rotation: [0.0, 0.0]
  scale: [1.0, 1.0]
  translation_std: 0.0
  shuffle_points: false
train:
  epochs: 30
  batch_size: 1
  lr_max: 0.003
  num_workers: 1
  log_every: 5
