"""Randomised metric inputs in the devkit's serialised form, and their conversion to ours.

A case is (gt, pred, ego, racks): gt/pred map sample token -> list of devkit box dicts, ego maps
token -> (x, y, z), racks maps token -> list of (translation, size, rotation). Cases are built to
hit every rule of the metric: empty classes, classes with GT only or predictions only, tied scores,
zero scores, boxes beyond class range, zero-point GT, bikes in racks, barriers turned by pi,
nan GT velocities, missing attributes, distances exactly on a threshold, duplicate GT.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from det3d.eval.boxes import DetectionBoxes, GroundTruth, RackBoxes
from det3d.eval.constants import DETECTION_NAMES

REL_ATTRS = {
    "pedestrian": ["pedestrian.moving", "pedestrian.sitting_lying_down", "pedestrian.standing"],
    "bicycle": ["cycle.with_rider", "cycle.without_rider"], "motorcycle": ["cycle.with_rider", "cycle.without_rider"],
    **{c: ["vehicle.moving", "vehicle.parked", "vehicle.stopped"]
       for c in ("car", "bus", "construction_vehicle", "trailer", "truck")},
    "barrier": [], "traffic_cone": [],
}


def _quat(rng: np.random.Generator, yaw: float) -> list[float]:
    kind = rng.integers(4)
    if kind == 0:  # generic unit quaternion (roll/pitch too)
        q = rng.normal(size=4)
        return (q / np.linalg.norm(q)).tolist()
    if kind == 1:  # not normalised: the devkit (pyquaternion) normalises it
        q = rng.uniform(0.1, 1.0, size=4)
        return q.tolist()
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def _attr(rng: np.random.Generator, name: str, p_missing: float) -> str:
    rel = REL_ATTRS[name]
    if not rel or rng.random() < p_missing:
        return ""
    return str(rng.choice(rel))


def random_case(rng: np.random.Generator) -> tuple[dict, dict, dict, dict]:
    """One randomised case; small (<= 6 samples, <= ~30 boxes per sample) to keep the devkit fast."""
    n_samples = int(rng.integers(1, 7))
    tokens = [f"s{rng.integers(10**9):09d}_{i}" for i in range(n_samples)]
    classes = np.array(DETECTION_NAMES)
    gt_classes = rng.choice(classes, size=int(rng.integers(1, 11)), replace=False)
    pred_classes = rng.choice(classes, size=int(rng.integers(1, 11)), replace=False)
    span = float(rng.choice([3.0, 12.0, 70.0]))  # 70 m puts boxes beyond every class range
    grid = rng.random() < 0.3  # coordinates on a 0.1 m grid: exact-threshold distances and ties
    score_set = None if rng.random() < 0.5 else np.array([0.0, 0.25, 0.5, 0.5, 1.0])
    ego, racks, gt, pred = {}, {}, {}, {}
    for tok in tokens:
        e = np.array([rng.uniform(-2000, 2000), rng.uniform(-2000, 2000), rng.uniform(-1, 1)])
        if grid:
            e = np.round(e, 1)
        ego[tok] = tuple(e.tolist())
        racks[tok] = []
        for _ in range(int(rng.integers(0, 3))):
            c = e + np.array([*rng.uniform(-span / 2, span / 2, size=2), 0.0])
            racks[tok].append((c.tolist(), rng.uniform(1.0, 4.0, size=3).tolist(), _quat(rng, rng.uniform(-4, 4))))

        def centre(name: str) -> np.ndarray:
            if name in ("bicycle", "motorcycle") and racks[tok] and rng.random() < 0.4:
                t, s, _ = racks[tok][int(rng.integers(len(racks[tok])))]
                c = np.array(t) + rng.uniform(-0.6, 0.6, size=3)  # inside or just outside a rack
            else:
                c = e + np.array([*rng.uniform(-span / 2, span / 2, size=2), rng.uniform(-1, 2)])
            return np.round(c, 1) if grid else c

        gts = []
        for _ in range(int(rng.integers(0, 12))):
            name = str(rng.choice(gt_classes))
            yaw = float(rng.uniform(-np.pi, np.pi))
            vel = [float("nan")] * 2 if rng.random() < 0.15 else rng.normal(0, 3, size=2).tolist()
            gts.append({
                "sample_token": tok, "translation": centre(name).tolist(),
                "size": rng.uniform(0.3, 5.0, size=3).tolist(), "rotation": _quat(rng, yaw),
                "velocity": vel, "num_pts": int(rng.choice([0, 1, 5, 30], p=[0.15, 0.25, 0.3, 0.3])),
                "detection_name": name, "detection_score": -1.0, "attribute_name": _attr(rng, name, 0.15),
            })
        if gts and rng.random() < 0.3:  # an exact duplicate: equal distances to both
            gts.append(dict(gts[int(rng.integers(len(gts)))]))
        gt[tok] = gts

        preds = []
        for g in gts:  # detections of GT boxes, noisy, sometimes of another class
            for _ in range(int(rng.integers(0, 3))):
                name = g["detection_name"] if rng.random() < 0.8 else str(rng.choice(pred_classes))
                noise = rng.normal(0, float(rng.choice([0.05, 0.5, 2.0])), size=3)
                t = np.array(g["translation"]) + noise
                rot = g["rotation"]
                if name == "barrier" and rng.random() < 0.5:  # turned by pi: no error for a barrier
                    w, x, y, z = rot
                    rot = [-z, -y, x, w]  # q * (0, 0, 0, 1): a further half turn about z
                preds.append({
                    "sample_token": tok, "translation": (np.round(t, 1) if grid else t).tolist(),
                    "size": (np.array(g["size"]) * rng.uniform(0.7, 1.3, size=3)).tolist(),
                    "rotation": rot if rng.random() < 0.5 else _quat(rng, rng.uniform(-4, 4)),
                    "velocity": rng.normal(0, 3, size=2).tolist(), "detection_name": name,
                    "detection_score": 0.0, "attribute_name": _attr(rng, name, 0.1)})
        for _ in range(int(rng.integers(0, 10))):  # false positives
            name = str(rng.choice(pred_classes))
            preds.append({
                "sample_token": tok, "translation": centre(name).tolist(),
                "size": rng.uniform(0.3, 5.0, size=3).tolist(), "rotation": _quat(rng, rng.uniform(-4, 4)),
                "velocity": rng.normal(0, 3, size=2).tolist(), "detection_name": name,
                "detection_score": 0.0, "attribute_name": _attr(rng, name, 0.1)})
        order = rng.permutation(len(preds))
        preds = [preds[i] for i in order]
        for p in preds:
            p["detection_score"] = float(rng.choice(score_set) if score_set is not None else rng.random())
        pred[tok] = preds
    # Predictions list their samples in another order than the GT: the tie order follows the results.
    pred = {t: pred[t] for t in rng.permutation(tokens)}
    return gt, pred, ego, racks


def ours_from_case(gt: dict, pred: dict, ego: dict, racks: dict) -> tuple[GroundTruth, DetectionBoxes]:
    """Our containers for a case (GT in GT order, predictions in results order)."""
    tokens = list(gt)
    boxes = DetectionBoxes.from_devkit(gt, tokens)
    rows = [(i, r) for i, t in enumerate(tokens) for r in racks.get(t, [])]
    rack_boxes = RackBoxes(tokens, [i for i, _ in rows], [r[0] for _, r in rows], [r[1] for _, r in rows],
                           [r[2] for _, r in rows]) if rows else RackBoxes.empty(tokens)
    gt_ours = GroundTruth(boxes, np.array([ego[t] for t in tokens]).reshape(-1, 3), rack_boxes)
    return gt_ours, DetectionBoxes.from_devkit(pred)


def case_summary_ours(case: tuple[dict, dict, dict, dict]) -> dict[str, Any]:
    from det3d.eval.evaluate import evaluate

    gt_ours, pred_ours = ours_from_case(*case)
    return evaluate(gt_ours, pred_ours).summary()
