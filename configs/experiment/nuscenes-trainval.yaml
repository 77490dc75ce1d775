# Real nuScenes v1.0-trainval, the paper's setting (Table 3): 700 training scenes, 150 validation scenes.
#   scripts/run_experiment.py --config configs/experiment/nuscenes-trainval.yaml --out runs/trainval \
#       --set data.dataroot=/data/nuscenes --set device=cuda
# Needs a GPU (CenterPoint trains 20 epochs; painting 34k samples runs the segmenter on 200k images) and
# DATAROOT/v1.0-trainval/instance_masks.json for mask AP and the oracle row (docs/REAL_NUSCENES.md).
# Painting and the stages are resumable; paint shards can run as a cluster job array
# (scripts/paint_dataset.py --shard i/n into the same store) before the recipe picks the stores up.
name: nuscenes-trainval
seeds: [0]
rows: [raw, boxinst, lwsis]
device: cuda
data:
  dataroot: null
  version: v1.0-trainval
  train_split: train
  val_split: val
seg2d:
  variants: [boxinst, lwsis]
  overrides: [train.iterations=10000, train.batch_size=16, train.lr=0.01, input.scale=1.0,
              boxinst.warmup_iters=1000, pla.warmup_iters=1000, gcr.warmup_iters=1000]
paint:
  nsweeps: 10
  workers: 4
det3d:
  raw: configs/det3d/nuscenes_raw.yaml
  painted: configs/det3d/nuscenes_painted.yaml
