"""End to end on the tiny world: train two variants briefly, evaluate on val, gather the ablation table."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from scenes.masks import MaskIndex, masks_path
from seg2d.data import DataSource
from seg2d.evaluate import evaluate, split_images
from seg2d.train import train

from helpers_seg2d import tiny_train_config

REPO = Path(__file__).resolve().parents[2]
VERSION = "v1.0-synthetic"


def test_train_evaluate_and_tabulate_on_the_tiny_world(seg2d_tiny_world, seg2d_label_cache, tmp_path):
    # score_thresh 0 keeps max_detections predictions per image, so the mask encoding path really runs.
    extra = ("train.iterations=3", "fcos.score_thresh=0.0", "fcos.max_detections=10")
    runs = []
    for variant in ("boxinst", "lwsis"):
        run = tmp_path / variant
        final = train(tiny_train_config(variant, extra), DataSource(seg2d_tiny_world, VERSION, "synthetic_train"), run,
                      cache_dir=seg2d_label_cache, progress=False)
        summary = json.loads((run / "train_summary.json").read_text())
        assert summary["iterations"] == 3 and summary["train_images"] == 18
        runs.append(run)
    val = DataSource(seg2d_tiny_world, VERSION, "synthetic_val")
    m = evaluate(final, val, tmp_path / "lwsis" / "eval", progress=False, vis_images=2)
    frames = split_images(val, tiny_train_config().data.cameras)
    gt = MaskIndex(masks_path(seg2d_tiny_world, VERSION))
    assert m["num_images"] == len(frames) == 18
    assert m["num_gt"] == sum(len(gt.for_image(cam.token)) for _, cam in frames) > 50
    assert m["num_dets"] == 18 * 10
    assert all(0.0 <= m[k] <= 100.0 for k in ("AP", "AP50", "AP75") if m[k] is not None)
    assert set(m["per_class"]) == {"car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian",
                                   "motorcycle", "bicycle", "traffic_cone", "barrier"}
    picture = cv2.imread(m["figure"])
    assert picture.shape[1] == 2 * 640 and picture.shape[0] == 2 * 360 and picture.std() > 10
    # The scripts: evaluate the other run from the command line, then gather both into the table.
    script = REPO / "scripts" / "eval_seg2d.py"
    res = subprocess.run([sys.executable, str(script), "--ckpt", str(runs[0] / "model_final.pt"), "--data",
                          str(seg2d_tiny_world), "--split", "synthetic_val", "--out", str(runs[0] / "eval"),
                          "--quiet", "--every", "3", "--vis", "0"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads((runs[0] / "eval" / "metrics.json").read_text())["num_images"] == 6
    res = subprocess.run([sys.executable, str(script), "--table", *map(str, runs), "--out", str(tmp_path / "table")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.splitlines()[2].startswith("| BoxInst |") and "+ all (LWSIS)" in res.stdout
    rows = json.loads((tmp_path / "table" / "ablation.json").read_text())["rows"]
    assert [r["variant"] for r in rows] == ["boxinst", "lwsis"]
    assert np.isclose(rows[1]["AP"]["mean"], m["AP"])


def test_an_image_without_detections_gives_empty_instances_and_background_scores():
    from helpers_seg2d import tiny_model

    from seg2d.inference import SegmenterScoreSource

    model = tiny_model("boxinst", ("fcos.score_thresh=1.0",))  # nothing can pass
    source = SegmenterScoreSource(model, input_scale=0.5)
    image = np.random.default_rng(0).integers(0, 255, (90, 160, 3), dtype=np.uint8)
    inst = source.instances([image])[0]
    assert inst.masks.shape == (0, 90, 160) and len(inst.scores) == 0
    maps = source.score_maps([image])[0]
    assert maps.shape == (11, 90, 160) and np.allclose(maps[0], 1.0)
