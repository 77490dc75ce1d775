# The benchmark-world detector, for the raw and the painted rows alike: points.channels comes from the input
# (the raw layout, or with --painted DIR the painted store's manifest; det3d.dataset.input_config).
# synthetic_painted.yaml is the older painted copy (explicit points.channels), kept for the configs that name it.
# Where and why this differs from CenterPoint's nuScenes VoxelNet (nuscenes_raw.yaml keeps the paper's): sized for
# the 2-core CPU budget (docs/BENCHMARKS.md, det3d section), 0.25 x 0.25 x 0.5 m voxels in +-50 m (not 0.075 x
# 0.075 x 0.2 in +-54 m; 0.5 m z cells keep the height profile that the old 8 m pillar collapsed, issue 13), a light
# sparse stack to stride 4 (1 m BEV cells), a light neck (32/64 channels), and a 1x1 fused head conv.
name: synthetic_raw
points:
  nsweeps: 10
voxel:
  point_range: [-50.0, -50.0, -5.0, 50.0, 50.0, 3.0]
  voxel_size: [0.25, 0.25, 0.5]
  max_points_per_voxel: 1000     # effectively dynamic voxelization: the mean of every point, no shuffle needed
  max_voxels_train: 60000
  max_voxels_eval: 60000
vfe:
  kind: mean
backbone:
  channels: [16, 32, 64]
  blocks: [0, 1, 1]          # stem only at full resolution: the 0.25 m level is the costliest
  residual: false
  z_kernel: 3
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
decode:
  score_threshold: 0.1
  nms: rotate
  nms_iou_threshold: 0.2
augment:
  gt_sampling: true
  db_min_points: 5
  # sized to the world's distinct instances (0.5, 1 repeat) measured 13.8 mAP on the held-out training scene
  # against 16.3 for CenterPoint's counts and entry draw (one seed; docs/RESULTS.md): off by that rule
  gt_sample_instance_fraction: 0.0
  gt_sample_max_repeats: 0
  flip_x: true
  flip_y: true
  rotation: [-0.7853981633974483, 0.7853981633974483]
  scale: [0.95, 1.05]
  translation_std: 0.5
  shuffle_points: false         # (hard voxelization's random subset is moot without a cap)
train:
  # chosen on held-out training scenes 10-11 (trained on 0-9, seed 0; val not looked at): 8 / 12 / 16 epochs gave
  # 46.5 / 53.8 / 59.4 mAP there (scripts/det3d_learning_curve.py, docs/RESULTS.md "det3d: the schedule")
  epochs: 16
  batch_size: 4
  lr_max: 0.002
  num_workers: 1
  log_every: 10
  seed: 0
