# CenterPoint VoxelNet on real nuScenes, the paper's settings (CenterPoint's nuScenes VoxelNet config; det3d/README.md), painted points.
# Older copy of nuscenes_raw.yaml (which now serves both rows): differs only in name and in stating points.channels,
# which must match the --painted DIR store's manifest. Kept because configs name it.
# A GPU is expected: python scripts/train_det3d.py --config configs/det3d/nuscenes_raw.yaml --device cuda ...
name: nuscenes_painted
points:
  channels: 16           # x, y, z, intensity, time_lag + background and 10 class scores
  nsweeps: 10
voxel:
  point_range: [-54.0, -54.0, -5.0, 54.0, 54.0, 3.0]
  voxel_size: [0.075, 0.075, 0.2]
  max_points_per_voxel: 10
  max_voxels_train: 120000
  max_voxels_eval: 160000
backbone:                # sparse ResNet 16/32/64/128 to stride 8, z squeezed by a (3,1,1)/(2,1,1) conv
  channels: [16, 32, 64, 128]
  blocks: [2, 2, 2, 2]
  residual: true
  z_kernel: 3
  out_channels: 128
neck:                    # RPN: 5 + 5 layers, 128 / 256 channels, upsampled to 256 + 256 = 512
  layer_nums: [5, 5]
  strides: [1, 2]
  channels: [128, 256]
  upsample_strides: [1, 2]
  upsample_channels: [256, 256]
head:
  tasks: [[car], [truck, construction_vehicle], [bus, trailer], [barrier], [motorcycle, bicycle],
          [pedestrian, traffic_cone]]
  share_channels: 64
  head_channels: 64
  head_convs: 2
  final_kernel: 3
  hm_bias: -2.19
  code_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2]
  reg_weight: 0.25
  min_overlap: 0.1
  min_radius: 2
  max_objects: 500
decode:
  score_threshold: 0.1
  nms: rotate
  nms_iou_threshold: 0.2
  circle_radius2: [4.0, 12.0, 10.0, 1.0, 0.85, 0.175]
  pre_max: 1000
  post_max: 83
  max_per_sample: 500
  center_range: [-61.2, -61.2, -10.0, 61.2, 61.2, 10.0]
augment:
  gt_sampling: true
  db_min_points: 5
  gt_sample_counts: {car: 2, truck: 3, construction_vehicle: 7, bus: 4, trailer: 6, barrier: 2,
                     motorcycle: 6, bicycle: 6, pedestrian: 2, traffic_cone: 2}
  flip_x: true
  flip_y: true
  rotation: [-0.7853981633974483, 0.7853981633974483]
  scale: [0.9, 1.1]
  translation_std: 0.5
  shuffle_points: true
train:
  epochs: 20
  batch_size: 16         # global; e.g. 4 per GPU on 4 GPUs under torchrun
  lr_max: 0.001
  weight_decay: 0.01
  div_factor: 10.0
  pct_start: 0.4
  momentum: [0.85, 0.95]
  grad_clip: 35.0
  seed: 0
  num_workers: 4
  log_every: 50
