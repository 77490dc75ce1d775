"""COCO mask AP on hand-built cases, and the ablation table from metrics files."""
from __future__ import annotations

import json

import numpy as np
import pytest

from scenes.errors import DataError
from seg2d.ablation import ablation_table, markdown_table, write_table
from seg2d.coco_eval import METRICS, CocoAccumulator, encode_masks


def _square(h, w, x, y, size):
    m = np.zeros((h, w), bool)
    m[y : y + size, x : x + size] = True
    return m


def _case(shift: int):
    """Two images: a car (20 x 20 = 400 px, COCO "small") and a bus (60 x 60, "medium"), both predicted
    exactly except the car, which is shifted right by ``shift`` pixels."""
    acc = CocoAccumulator()
    h, w = 120, 160
    a = acc.add_image(w, h)
    b = acc.add_image(w, h)
    car, bus = _square(h, w, 10, 10, 20), _square(h, w, 50, 40, 60)
    acc.add_gt(a, encode_masks(car[None])[0], 0)
    acc.add_gt(b, encode_masks(bus[None])[0], 2)
    acc.add_predictions(a, encode_masks(_square(h, w, 10 + shift, 10, 20)[None]), [0], [0.9])
    acc.add_predictions(b, encode_masks(bus[None]), [2], [0.8])
    return acc.evaluate()


def test_perfect_predictions_score_100():
    m = _case(0)
    assert all(m[k] == pytest.approx(100.0) for k in ("AP", "AP50", "AP75"))
    assert m["per_class"]["car"] == pytest.approx(100.0) and m["per_class"]["bus"] == pytest.approx(100.0)
    assert m["per_class"]["pedestrian"] is None  # no ground truth: not part of the mean
    assert m["APs"] == pytest.approx(100.0) and m["APm"] == pytest.approx(100.0) and m["APl"] is None


def test_a_shifted_mask_loses_exactly_the_iou_thresholds_it_misses():
    # Shift 4 of a 20 px square: IoU = 16 * 20 / (2 * 400 - 320) = 2/3, a match at IoU 0.50 ... 0.65 only,
    # so the car scores AP 4/10 = 40 and the mean over the two classes (bus perfect) is 70.
    m = _case(4)
    assert m["per_class"]["car"] == pytest.approx(40.0)
    assert m["AP"] == pytest.approx(70.0)
    assert m["AP50"] == pytest.approx(100.0) and m["AP75"] == pytest.approx(50.0)
    # per class at one threshold: the car matches at 0.50 but not at 0.75; the bus at both
    assert m["per_class_AP50"]["car"] == pytest.approx(100.0) and m["per_class_AP75"]["car"] == pytest.approx(0.0)
    assert m["per_class_AP50"]["bus"] == pytest.approx(100.0) and m["per_class_AP75"]["bus"] == pytest.approx(100.0)
    assert m["per_class_AP50"]["pedestrian"] is None and m["per_class_AP75"]["pedestrian"] is None
    # Shifted past IoU 0.5: the car is a false positive and a miss.
    assert _case(10)["per_class"]["car"] == pytest.approx(0.0)


def test_a_confident_false_positive_lowers_precision():
    acc = CocoAccumulator()
    im = acc.add_image(64, 64)
    gt = _square(64, 64, 4, 4, 20)
    acc.add_gt(im, encode_masks(gt[None])[0], 5)
    acc.add_predictions(im, encode_masks(np.stack([_square(64, 64, 40, 40, 20), gt])), [5, 5], [0.9, 0.5])
    m = acc.evaluate()
    # The true positive comes second: precision 1/2 at every recall -> AP 50.
    assert m["AP"] == pytest.approx(50.0, abs=0.01)
    empty = CocoAccumulator()
    empty.add_gt(empty.add_image(8, 8), encode_masks(_square(8, 8, 1, 1, 3)[None])[0], 1)
    assert empty.evaluate()["AP"] == 0.0
    assert empty.evaluate()["per_class_AP50"]["truck"] == 0.0 and empty.evaluate()["per_class_AP75"]["car"] is None


def _metrics(path, variant, seed, ap):
    path.mkdir(parents=True)
    m = {"variant": variant, "seed": seed, **{k: ap + i for i, k in enumerate(METRICS)}, "per_class": {"car": ap}}
    (path / "metrics.json").write_text(json.dumps(m))
    return path


def test_ablation_table_means_and_stds_over_seeds(tmp_path):
    runs = [_metrics(tmp_path / "b0", "boxinst", 0, 10.0), _metrics(tmp_path / "b1", "boxinst", 1, 12.0),
            _metrics(tmp_path / "l0", "lwsis", 0, 14.0), _metrics(tmp_path / "l1", "lwsis", 1, 15.0),
            _metrics(tmp_path / "p0", "boxinst_pla", 0, 13.0)]
    table = ablation_table(runs)
    rows = {r["variant"]: r for r in table["rows"]}
    assert [r["variant"] for r in table["rows"]] == ["boxinst", "boxinst_pla", "lwsis"]  # the paper's order
    assert rows["boxinst"]["AP"]["mean"] == pytest.approx(11.0)
    assert rows["boxinst"]["AP"]["std"] == pytest.approx(np.std([10.0, 12.0], ddof=1))
    assert rows["lwsis"]["delta_AP"] == pytest.approx(3.5) and rows["boxinst_pla"]["AP"]["std"] == 0.0
    md = markdown_table(table)
    assert "| + all (LWSIS) | ✓ | ✓ | ✓ | 14.50 ± 0.71 |" in md and "+3.50" in md
    pla_row = next(line for line in md.splitlines() if line.startswith("| + PLA |"))
    assert "±" not in pla_row, "a one-seed row shows its value, not a std it never measured"
    out = write_table(runs, tmp_path / "table")
    assert json.loads((tmp_path / "table" / "ablation.json").read_text())["rows"][0]["label"] == "BoxInst"
    assert out["rows"][2]["seeds"] == [0, 1]
    with pytest.raises(DataError, match="twice"):
        ablation_table([*runs, _metrics(tmp_path / "dup", "lwsis", 1, 1.0)])
