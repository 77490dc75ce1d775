# What `make demo` runs: the quick world (6 scenes, 120 keyframes, 640x360), one seed, the raw baseline and
# the LWSIS-painted detector. Budget: <= 20 min on 2 cores from a fresh clone (install excluded).
# Short schedules on 80 training keyframes: the table is noisy (a few mAP points between seeds) and
# shows that the chain works and which way painting points. configs/experiment/benchmark.yaml is the
# measurement (docs/RESULTS.md).
name: quick
seeds: [0]
rows: [raw, lwsis]
data:
  world: configs/world/quick.yaml
  world_seed: 0
  world_workers: 2
  version: v1.0-synthetic
  train_split: synthetic_train
  val_split: synthetic_val
seg2d:
  variants: [lwsis]
  # the benchmark schedule is 2000 iterations at 320x180 input; 640x360 x 0.5 is the same input size.
  # Warm-ups keep the schedule's ratio (a tenth).
  overrides: [train.iterations=600, input.scale=0.5, train.warmup_iters=30, train.checkpoint_interval=200,
              boxinst.warmup_iters=60, pla.warmup_iters=60, gcr.warmup_iters=60]
paint:
  nsweeps: 10
det3d:
  raw: configs/det3d/synthetic_raw.yaml
  painted: configs/det3d/synthetic_painted.yaml
  # 80 training keyframes: twice the benchmark's epochs is still 1/3 of its steps
  overrides: [train.epochs=16]
notes: >
  The demo: one seed, short schedules on a small world (80 training and 40 validation keyframes). Expect
  the LWSIS-painted row to differ from raw by a few mAP points either way between seeds; the benchmark
  preset (configs/experiment/benchmark.yaml, >= 2 seeds, 480/160 keyframes) is the measurement.
