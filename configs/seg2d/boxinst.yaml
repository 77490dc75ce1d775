# LWSIS Table 4 row 1: BoxInst (projection + colour pairwise losses only).
variant: boxinst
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
