# The full experiment on the benchmark world (16 scenes: 480 train and 160 val keyframes, 800x450): the
# paper's Table 3 rows, two seeds. Budget: <= 130 min per seed on 2 cores (stage wall times in the report's
# provenance). Seeds vary the segmenter and the detector; the world (world_seed) is the same for both, so
# the std over seeds is training noise, not data noise.
#   scripts/run_experiment.py --config configs/experiment/benchmark.yaml --out runs/benchmark
# One seed at a time (the second run reuses the first seed's stages): --set 'seeds=[0]'.
name: benchmark
seeds: [0, 1]
rows: [raw, boxinst, lwsis, oracle]
data:
  world: configs/world/benchmark.yaml
  world_seed: 0
  world_workers: 2
  version: v1.0-synthetic
  train_split: synthetic_train
  val_split: synthetic_val
seg2d:
  variants: [boxinst, lwsis]
  # configs/seg2d/*.yaml carry the benchmark schedule (ImageNet EfficientNet-Lite0, 3000 iterations, 400x225 input)
  overrides: []
paint:
  nsweeps: 10
  # Paint only segmenter instances scoring >= 0.2: chosen on held-out training scenes 10-11 against the 3D
  # boxes, no masks (scripts/seg2d_paint_threshold.py, docs/BENCHMARKS.md "painting threshold").
  seg_min_score: 0.2
  # No cross-class suppression (1.0: off). On held-out scenes 10-11 it cost the detector 1.4 mAP at IoU 0.4
  # (docs/BENCHMARKS.md, "Cross-class suppression before painting").
  seg_cross_class_iou: 1.0
  # No depth gate (seg_depth_gate unset). At 4 m, the held-out balance's choice, it lowered the held-out bleed
  # from 5.5% to 3.5%, but it gained the held-out detector only +0.55 mAP over two seeds at the median, and
  # +1.54 mAP at seg_depth_gate_quantile 0.25. Both are below the 2.0 adoption bar (docs/BENCHMARKS.md,
  # "The depth gate"). No ground filter either (seg_ground_height unset): on held-out scenes the balance
  # kept it off (docs/BENCHMARKS.md, "Ground instances").
det3d:
  raw: configs/det3d/synthetic_raw.yaml
  painted: configs/det3d/synthetic_painted.yaml
  overrides: []
  # 1 process of 1 thread per detector, two detectors side by side (jobs below). On the no-AMX VM one run
  # steps at 3.10 s idle and 3.4-3.8 s beside another 1-thread run, so two side by side move ~1.7x one
  # run's samples, against 1.51x for one run in 2 DDP processes (docs/BENCHMARKS.md "Two cores for one
  # training"; spconv's CPU convs are single-threaded). The rows of docs/results/benchmark.json were
  # trained this way, 1 process each (the oracle seed 0: 2).
  processes: 1
  # the training split's mAP beside val's, so underfitting shows (benchmark.json train_mAP): ~5 min per run
  eval_train: true
# Two stages at a time, one core each, as soon as what they read is done (experiment.schedule): BoxInst
# beside LWSIS, the raw detector beside a segmenter or another detector.
jobs: 2
notes: >
  The measurement. Every row has the same detector config and seed except for the painted channels;
  the segmenters never read ground-truth masks (the oracle row does, by definition); the validation
  split enters neither the segmenters' nor the detectors' training.
