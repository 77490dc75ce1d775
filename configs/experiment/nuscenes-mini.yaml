# Real nuScenes v1.0-mini with the paper's detector settings. Give the dataroot on the command line:
#   scripts/run_experiment.py --config configs/experiment/nuscenes-mini.yaml --out runs/nuscenes-mini \
#       --set data.dataroot=/data/nuscenes
# Mask AP (seg2d evaluation) and the oracle row need 2D instance masks in
# DATAROOT/v1.0-mini/instance_masks.json (nuInsSeg converted to our COCO layout, docs/REAL_NUSCENES.md);
# without them, drop "oracle" from rows. mini is 8 training scenes: its numbers are a smoke test of the
# pipeline on real sensors, not a result. A GPU is strongly advised (--set device=cuda).
name: nuscenes-mini
seeds: [0]
rows: [raw, boxinst, lwsis]
data:
  dataroot: null
  version: v1.0-mini
  train_split: mini_train
  val_split: mini_val
seg2d:
  variants: [boxinst, lwsis]
  # the paper's schedule (10k iterations, batch 16) needs a GPU; on a CPU lower train.iterations
  overrides: [train.iterations=10000, input.scale=0.5, boxinst.warmup_iters=1000,
              pla.warmup_iters=1000, gcr.warmup_iters=1000]
paint:
  nsweeps: 10
det3d:
  raw: configs/det3d/nuscenes_raw.yaml
  painted: configs/det3d/nuscenes_painted.yaml
