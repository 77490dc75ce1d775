# What `make demo` runs: the quick world (6 scenes, 120 keyframes, 640x360), one seed, the raw baseline and
# the LWSIS-painted detector. Budget: <= 20 min on 2 cores once .venv exists.
# Short schedules on 80 training keyframes; otherwise the benchmark's settings (the report lists every
# difference). Its seed noise is measured once with 3 seeds and published in docs/results/quick.json; the
# demo's report sets its one-seed gain against it. configs/experiment/benchmark.yaml is the measurement
# (docs/RESULTS.md).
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
  # the benchmark schedule is 3000 iterations at 320x180 input (800x450 x 0.4); 640x360 x 0.5 is the same
  # input size. Warm-ups keep the schedule's ratios.
  overrides: [train.iterations=600, input.scale=0.5, train.warmup_iters=20, train.checkpoint_interval=200,
              boxinst.warmup_iters=60, pla.warmup_iters=60, gcr.warmup_iters=60]
paint:
  nsweeps: 10
  seg_min_score: 0.2              # the benchmark's held-out choice (configs/experiment/benchmark.yaml)
det3d:
  raw: configs/det3d/synthetic_raw.yaml
  painted: configs/det3d/synthetic_painted.yaml
  # 80 training keyframes: twice the benchmark's epochs is still 1/3 of its steps
  overrides: [train.epochs=16]
  processes: 2                    # as the benchmark: 1.5x the 1-process step on 2 cores
report:
  compare_to: configs/experiment/benchmark.yaml
  seed_std: docs/results/quick.json
notes: >
  The demo: one seed, short schedules on a small world (80 training and 40 validation keyframes). Its
  gain is set against the preset's seed noise, measured once with 3 seeds (below); the benchmark preset
  (configs/experiment/benchmark.yaml, >= 2 seeds, 480/160 keyframes) is the measurement.
