# What `make demo` runs: the quick world (8 scenes, 160 keyframes, 640x360), one seed, the raw baseline and
# the LWSIS-painted detector. Target: <= 20 min on 2 cores once .venv exists; measured 14.4 min with 40 val
# keyframes and 10 detector epochs (2026-12-24, Zen 5 VM; docs/RESULTS.md "The demo at the benchmark's model
# input"); 80 val keyframes and 16 epochs since: 13.3 min on a day the VM ran ~1.35x faster (~18 min at
# the earlier day's speed; docs/RESULTS.md "The demo on 80 validation keyframes").
# The schedules split that budget by what each stage costs there (no val was looked at): the segmenter's
# 1000 iterations (6.5 min at 2 threads at 400x225) against the detectors' 16 epochs (6-8 min each at 1
# process, side by side with painting). Short schedules on 80 training keyframes; otherwise the benchmark's
# settings (the report lists every difference). Its seed noise is measured once with 3 seeds and published
# in docs/results/quick.json; the demo's report sets its one-seed gain against it.
# configs/experiment/benchmark.yaml is the measurement (docs/RESULTS.md).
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
  # the benchmark schedule is 3000 iterations at 400x225 input (800x450 x 0.5, chosen on held-out training
  # scenes, docs/BENCHMARKS.md); the demo takes the same 400x225 model input (640x360 x 0.625: objects
  # the same size in pixels) and a third of the iterations. Warm-ups keep the schedule's ratios.
  overrides: [train.iterations=1000, input.scale=0.625, train.warmup_iters=33, train.checkpoint_interval=250,
              boxinst.warmup_iters=100, pla.warmup_iters=100, gcr.warmup_iters=100]
  threads: 2                      # alone on both cores: 0.46 s/step against 0.96 at 1 thread (docs/BENCHMARKS.md)
paint:
  nsweeps: 10
  seg_min_score: 0.2              # the benchmark's held-out choice (configs/experiment/benchmark.yaml)
  # bf16 segmenter inference where the CPU has AMX or AVX512-BF16, else fp32: 1.27x faster painting, 99.5%
  # of painted points with the fp32 top channel (docs/BENCHMARKS.md, "bf16 inference for painting")
  seg_precision: auto
det3d:
  raw: configs/det3d/synthetic_raw.yaml
  painted: configs/det3d/synthetic_painted.yaml
  # the benchmark's 16 epochs (its held-out learning curve, docs/RESULTS.md "det3d: the schedule from a
  # held-out learning curve"), on 80 training keyframes: 1/6 of its steps (480 x 16). 10 until 2026-12-24.
  overrides: [train.epochs=16]
  processes: 1                    # the raw detector trains beside painting, the painted one after it
jobs: 2
report:
  compare_to: configs/experiment/benchmark.yaml
  seed_std: docs/results/quick.json
notes: >
  The demo: one seed, short schedules on a small world (80 training and 80 validation keyframes). Its
  gain is set against the preset's seed noise, measured once with 3 seeds (below); the benchmark preset
  (configs/experiment/benchmark.yaml, >= 2 seeds, 480/160 keyframes) is the measurement.
