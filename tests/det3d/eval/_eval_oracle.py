"""Test oracle: the nuScenes devkit's own detection pipeline, driven without a NuScenes database.

``FakeNusc`` answers the few ``nusc.get`` lookups that ``add_center_dist`` and ``filter_eval_boxes``
make (sample, sample_data, ego_pose, sample_annotation). ``devkit_summary`` then runs the devkit's
``DetectionEval.evaluate`` on the filtered boxes, exactly as ``DetectionEval.__init__`` prepares them.
Only tests import this module; the devkit is never a runtime dependency.
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping, Sequence

import numpy as np
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.data_classes import EvalBoxes
from nuscenes.eval.common.loaders import add_center_dist, filter_eval_boxes
from nuscenes.eval.detection.data_classes import DetectionBox
from nuscenes.eval.detection.evaluate import DetectionEval


class FakeNusc:
    """The tables ``add_center_dist`` and ``filter_eval_boxes`` read, built from plain dicts.

    ego: token -> (x, y, z); racks: token -> list of (translation, size, rotation).
    """

    def __init__(self, ego: Mapping[str, Sequence[float]], racks: Mapping[str, Sequence[tuple]]):
        self.tables: dict[str, dict[str, dict[str, Any]]] = {
            "sample": {}, "sample_data": {}, "ego_pose": {}, "sample_annotation": {}}
        for tok, xyz in ego.items():
            anns = []
            for j, (t, s, r) in enumerate(racks.get(tok, ())):
                ann = f"{tok}-rack{j}"
                self.tables["sample_annotation"][ann] = {
                    "token": ann, "category_name": "static_object.bicycle_rack",
                    "translation": list(t), "size": list(s), "rotation": list(r)}
                anns.append(ann)
            # A non-rack annotation, so that the category test is exercised.
            other = f"{tok}-other"
            self.tables["sample_annotation"][other] = {
                "token": other, "category_name": "vehicle.car", "translation": [0.0, 0.0, 0.0],
                "size": [1.0, 1.0, 1.0], "rotation": [1.0, 0.0, 0.0, 0.0]}
            anns.append(other)
            self.tables["sample"][tok] = {"token": tok, "anns": anns, "data": {"LIDAR_TOP": f"{tok}-sd"}}
            self.tables["sample_data"][f"{tok}-sd"] = {"ego_pose_token": f"{tok}-ep"}
            self.tables["ego_pose"][f"{tok}-ep"] = {"translation": list(xyz)}

    def get(self, table: str, token: str) -> dict[str, Any]:
        return self.tables[table][token]


def to_eval_boxes(content: Mapping[str, Sequence[Mapping[str, Any]]]) -> EvalBoxes:
    """Devkit EvalBoxes from serialised box dicts; every key becomes a sample, empty or not."""
    eb = EvalBoxes()
    for tok, boxes in content.items():
        eb.add_boxes(tok, [DetectionBox.deserialize(dict(b)) for b in boxes])
    return eb


def devkit_filter(nusc: FakeNusc, boxes: EvalBoxes, class_range: Mapping[str, float]) -> EvalBoxes:
    """add_center_dist + filter_eval_boxes. The devkit raises on a set without any box (it cannot
    tell the box type then); filtering nothing is a no-op, so we skip the call in that case."""
    boxes = add_center_dist(nusc, boxes)
    if not boxes.all:
        return boxes
    return filter_eval_boxes(nusc, boxes, class_range)


def devkit_summary(gt_content, pred_content, ego, racks, cfg=None) -> dict[str, Any]:
    """The devkit's metrics summary (as metrics_summary.json would hold it) for these inputs."""
    cfg = cfg or config_factory("detection_cvpr_2019")
    nusc = FakeNusc(ego, racks)
    ev = object.__new__(DetectionEval)  # skip __init__: it wants a results file and a real DB
    ev.cfg, ev.verbose = cfg, False
    ev.gt_boxes = devkit_filter(nusc, to_eval_boxes(gt_content), cfg.class_range)
    ev.pred_boxes = devkit_filter(nusc, to_eval_boxes(pred_content), cfg.class_range)
    metrics, _ = ev.evaluate()
    summary = json.loads(json.dumps(metrics.serialize()))
    summary["meta"] = {}  # DetectionEval.main adds the results file's meta block here
    return summary


def assert_summaries_equal(ours: Mapping[str, Any], theirs: Mapping[str, Any], tol: float = 1e-9,
                           path: str = "") -> None:
    """Same keys, same structure, numbers equal to ``tol`` (nan equals nan). eval_time and meta skipped."""
    assert set(ours) == set(theirs) or path, f"{path or 'summary'}: keys differ: {sorted(ours)} vs {sorted(theirs)}"
    for key in theirs:
        if not path and key in ("eval_time", "meta"):
            continue
        a, b, p = ours[key], theirs[key], f"{path}.{key}" if path else key
        if isinstance(b, Mapping):
            assert isinstance(a, Mapping) and list(a) == list(b), f"{p}: keys {list(a)} vs {list(b)}"
            assert_summaries_equal(a, b, tol, p)
        elif isinstance(b, (int, float)) and not isinstance(b, bool):
            a, b = float(a), float(b)
            assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol, f"{p}: ours {a!r} vs devkit {b!r}"
        else:
            assert a == b, f"{p}: ours {a!r} vs devkit {b!r}"


def devkit_metric_data(md) -> dict[str, np.ndarray]:
    """A devkit DetectionMetricData as arrays, for curve-level comparisons."""
    return {k: np.asarray(v) for k, v in md.serialize().items()}
