# The quick world: what `make demo` runs. Six 10-second scenes (4 train, 2 val), 120 keyframes,
# all 10 classes, 640x360 images. Budget: <= ~2-3 min on 2 cores (--workers 2).
name: quick
train_scenes: 4
val_scenes: 2
scene:
  keyframes: 20
  sweeps_per_keyframe: 10
  ego_stop_prob: 0.15
  intersection_prob: 0.7
camera:
  width: 640
  height: 360
traffic:
  objects_per_100m: 24.0
  construction_zone_prob: 0.7
