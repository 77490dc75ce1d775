# The quick world: what `make demo` runs. Eight 10-second scenes (4 train, 4 val), 160 keyframes,
# all 10 classes, 640x360 images. Budget: <= ~2-3 min on 2 cores (--workers 2). Val was 2 scenes until
# 2026-12-24: 40 keyframes left the demo's mAP with a seed std of 1.1 (docs/RESULTS.md), too coarse to show a
# gain twice its noise. Scenes are drawn per (world seed, index), so the 4 train scenes are unchanged.
name: quick
train_scenes: 4
val_scenes: 4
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
