# The end-to-end test's recipe: the tiny world (2 scenes, 6 keyframes), every stage, minutes on 2 cores.
# Its numbers mean nothing (a few training steps); it proves the chain runs and the report is computed.
name: tiny
seeds: [0]
rows: [raw, boxinst, lwsis, oracle]
data:
  world: configs/world/tiny.yaml
  world_seed: 0
  world_workers: 1
  version: v1.0-synthetic
  train_split: synthetic_train
  val_split: synthetic_val
seg2d:
  variants: [boxinst, lwsis]
  overrides: [train.iterations=4, train.warmup_iters=2, train.checkpoint_interval=2, train.log_interval=2,
              boxinst.warmup_iters=2, pla.warmup_iters=2, gcr.warmup_iters=2]
paint:
  nsweeps: 10
det3d:
  raw: configs/det3d/synthetic_raw.yaml
  painted: configs/det3d/synthetic_painted.yaml
  overrides: [train.epochs=1, train.batch_size=1]
notes: >
  Smoke-test recipe: 4 segmenter iterations and 1 detector epoch on 3 training keyframes. The table shows
  that every stage ran and every number was computed, not how well painting works.
