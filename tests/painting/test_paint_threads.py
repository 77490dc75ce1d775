"""A paint launch must not change how torch runs afterwards in the same process (a segmenter painting a
split: forward, paint, forward, ...). numba's OpenMP layer shares libgomp with torch, and under
OMP_NUM_THREADS=1 the trained benchmark segmenter's next forward after a paint ran 4x slower and gave other
score maps (docs/BENCHMARKS.md); painting.kernels therefore runs its kernels on numba's workqueue threads.
This untrained model's maps do not show the change under the OpenMP layer, so the layer itself is checked
beside them."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests_common import REPO

FORWARD_PAINT_FORWARD = """
import json, sys
import numpy as np
import torch
from seg2d.checkpoint import save_segmenter
from seg2d.config_io import load_config
from seg2d.inference import SegmenterScoreSource
from seg2d.model import build_model
from painting.paint import paint_detailed
from painting.views import CameraView
import numba
torch.manual_seed(0)
cfg = load_config(sys.argv[2])          # the ImageNet Lite0 trunk, channels_last: as the benchmark paints
save_segmenter(sys.argv[1], build_model(cfg), cfg)
seg = SegmenterScoreSource.from_checkpoint(sys.argv[1], batch_size=6)
images = [np.random.default_rng(i).integers(0, 256, (180, 320, 3), dtype=np.uint8) for i in range(6)]
before = seg.score_maps(images)
f, w, h = 50.0, 64, 48
lidar2img = np.array([[f, 0, w / 2, 0], [0, f, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]])   # camera = LiDAR frame
pts = np.zeros((20000, 5), np.float32)
pts[:, :2] = np.random.default_rng(0).uniform(-1, 1, (20000, 2))
pts[:, 2] = 5.0
painted = paint_detailed(pts, [CameraView("CAM", lidar2img, w, h, np.full((11, h, w), 1 / 11, np.float32))]).painted
after = seg.score_maps(images)
print(json.dumps({"layer": numba.threading_layer(), "seen": int((painted[:, 5:].sum(1) > 0).sum()),
                  "same": all(np.array_equal(a, b) for a, b in zip(before, after))}))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="with one core numba runs one thread: nothing to share")
def test_a_paint_launch_leaves_the_segmenters_next_forward_unchanged(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS")}
    env.update(OMP_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run([sys.executable, "-c", FORWARD_PAINT_FORWARD, str(tmp_path / "seg.pt"),
                          str(REPO / "configs" / "seg2d" / "lwsis.yaml")], capture_output=True,
                         text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["seen"] > 10000, got                     # the paint kernel ran
    assert got["layer"] == "workqueue" and got["same"], got
