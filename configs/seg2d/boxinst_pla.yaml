# LWSIS Table 4 row 2: BoxInst + PLA point loss.
variant: boxinst_pla
num_classes: 10
# Light defaults that train from scratch on CPU; training-schedule keys arrive in phase 2.
backbone: {depth: 18, width: 32, norm: gn, pretrained: null}
fpn: {channels: 64, top_level: 5}
fcos:
  num_convs: 2
  prior_prob: 0.01
  focal_alpha: 0.25
  focal_gamma: 2.0
  center_sample_radius: 1.5
  sizes_of_interest: [64, 128]
condinst:
  mask_branch_channels: 64
  mask_branch_convs: 4
  mask_channels: 8
  head_channels: 8
  head_layers: 3
  max_proposals_per_image: 64
# LWSIS released: pairwise warm-up 1k iterations (BoxInst: 10k).
boxinst: {pairwise_size: 3, pairwise_dilation: 2, color_thresh: 0.3, warmup_iters: 1000}
# PLA: released-code window (30 px, steps 10/5, skip top 200 of 900 rows; scaled to the image height),
# 100 points stored per instance and 20 drawn per iteration, point loss weight 0.1, warmed up;
# label propagation (paper Eq. 6) is ours, the released code lacks it.
pla:
  min_depth: 1.0
  window: 30
  step_u: 10
  step_v: 5
  top_skip: 200
  ref_height: 900
  depth_ratio: 0.25
  store_points: 100
  train_points: 20
  loss_weight: 0.1
  warmup_iters: 1000
  propagate: true
  propagation_tau: 0.9
  propagation_radius: 1
