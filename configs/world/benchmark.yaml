# The benchmark world: the full experiment's train and val data. Sixteen 20-second scenes
# (12 train, 4 val; 640 keyframes), 800x450 images, all 10 classes. Budget: <= ~10 min on 2 cores.
name: benchmark
train_scenes: 12
val_scenes: 4
scene:
  keyframes: 40
  sweeps_per_keyframe: 10
  ego_stop_prob: 0.15
  intersection_prob: 0.6
camera:
  width: 800
  height: 450
traffic:
  objects_per_100m: 24.0
  construction_zone_prob: 0.6
