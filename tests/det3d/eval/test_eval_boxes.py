"""The box containers: devkit-dict round trip, order-keeping operations, validation."""

from __future__ import annotations

import numpy as np
import pytest

from _eval_cases import random_case
from det3d.eval.boxes import DetectionBoxes, GroundTruth, RackBoxes


def _boxes() -> DetectionBoxes:
    rng = np.random.default_rng(8)
    gt, _, _, _ = random_case(rng)
    while not any(gt.values()):
        gt, _, _, _ = random_case(rng)
    return DetectionBoxes.from_devkit(gt)


def test_devkit_dict_round_trip():
    b = _boxes()
    back = DetectionBoxes.from_devkit(b.to_devkit())
    for f in ("sample_idx", "translation", "size", "rotation", "velocity", "label", "score", "attribute", "num_pts"):
        np.testing.assert_array_equal(getattr(back, f), getattr(b, f), err_msg=f)
    assert back.sample_tokens == b.sample_tokens


def test_to_devkit_ego_translation_is_box_minus_ego():
    b = _boxes()
    ego = np.arange(3 * len(b.sample_tokens), dtype=float).reshape(-1, 3) * 10.5
    content = b.to_devkit(ego)
    rows = [box for boxes in content.values() for box in boxes]
    np.testing.assert_array_equal(np.array([r["ego_translation"] for r in rows]),
                                  b.translation - ego[b.sample_idx])


def test_select_and_reindexed_keep_row_order():
    b = _boxes()
    keep = np.arange(len(b)) % 2 == 0
    s = b.select(keep)
    np.testing.assert_array_equal(s.translation, b.translation[keep])
    r = b.reindexed(tuple(reversed(b.sample_tokens)) + ("extra",))
    assert [r.sample_tokens[i] for i in r.sample_idx] == [b.sample_tokens[i] for i in b.sample_idx]
    np.testing.assert_array_equal(r.score, b.score)
    with pytest.raises(ValueError, match="mask of shape"):
        b.select(np.ones(len(b) + 1, bool))
    with pytest.raises(ValueError, match="not in the target sample list"):
        b.reindexed(b.sample_tokens[1:])


def test_arrays_are_read_only():
    b = _boxes()
    with pytest.raises(ValueError):
        b.translation[0, 0] = 1.0


@pytest.mark.parametrize("field,value,message", [
    ("size", lambda b: -b.size, "size: must be > 0"),
    ("label", lambda b: b.label + 10, "label: must index"),
    ("attribute", lambda b: b.attribute * 0 - 2, "attribute: must index"),
    ("translation", lambda b: b.translation[:, :2], r"translation: expected shape"),
    ("sample_idx", lambda b: b.sample_idx + len(b.sample_tokens), "sample_idx: must index"),
    ("score", lambda b: b.score * np.nan, "score: must be finite"),
])
def test_invalid_boxes_are_refused(field, value, message):
    b = _boxes()
    fields = {f: getattr(b, f) for f in ("sample_idx", "translation", "size", "rotation", "velocity", "label",
                                         "score", "attribute", "num_pts")}
    fields[field] = value(b)
    with pytest.raises(ValueError, match=message):
        DetectionBoxes(b.sample_tokens, **fields)


def test_ground_truth_checks_alignment():
    b = _boxes()
    with pytest.raises(ValueError, match="ego_xyz"):
        GroundTruth(b, np.zeros((len(b.sample_tokens) + 1, 3)), RackBoxes.empty(b.sample_tokens))
    with pytest.raises(ValueError, match="same sample_tokens"):
        GroundTruth(b, np.zeros((len(b.sample_tokens), 3)), RackBoxes.empty(("other",)))
