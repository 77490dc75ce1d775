# The tiny world: for tests of every stage. Two short scenes (one train, one val), small images,
# the full LiDAR (so point counts and ring structure match the real rig). Generates in seconds.
name: tiny
train_scenes: 1
val_scenes: 1
scene:
  keyframes: 3
  sweeps_per_keyframe: 10
  sweeps_before_first: true
  ego_speed_min: 4.0
  ego_speed_max: 10.0
  ego_stop_prob: 0.0
  intersection_prob: 1.0
camera:
  width: 320
  height: 180
traffic:
  objects_per_100m: 24.0
  construction_zone_prob: 1.0
