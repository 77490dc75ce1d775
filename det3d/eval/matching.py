"""Greedy matching of predictions to GT, and the 101-point curves it yields (devkit ``accumulate``).

Per class, predictions are visited by descending score; each takes the nearest untaken GT of its
sample and class (xy centre distance, first GT on equal distance) and is a true positive when that
distance is strictly below the threshold; otherwise it is a false positive and takes nothing.
The devkit orders predictions with ``sorted((score, index))[::-1]``: ties in score go to the
prediction that comes *later* in the results (higher index), which we reproduce.

The greedy pass is sequential, so it runs in one numba kernel over all classes and thresholds at
once: each candidate distance is computed once and tested against every threshold's taken-set.
Everything after it is vectorised numpy on the same arrays, in the devkit's arithmetic.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numba import njit

from det3d.eval.boxes import DetectionBoxes
from det3d.eval.constants import (
    DEFAULT_ORIENTATION_PERIOD, DETECTION_ID, DETECTION_NAMES, N_RECALL_POINTS, NO_ATTRIBUTE, ORIENTATION_PERIOD,
)
from det3d.eval.geometry import angle_diff, quaternion_yaw
from det3d.eval.metrics import MetricData, cummean
from det3d.eval.xy_norm import blas_mode, sq_norm2, xy_norm


@njit(cache=True)
def _greedy_match(order, pred_key, pred_xy, gt_start, gt_stop, gt_xy, dist_ths, mode):
    """Greedy nearest-untaken matching for every threshold in one pass.

    order: (P,) prediction rows in visiting order; pred_key: (P,) group (class * S + sample) of each
    row; GT rows of group k are gt_start[k]:gt_stop[k] of gt_xy (K groups), in annotation order.
    -> match (T, P): GT row matched by the r-th visited prediction, -1 if it is a false positive;
       dist (T, P): its centre distance (inf if none).
    """
    n_th, n_pred = dist_ths.shape[0], order.shape[0]
    match = np.full((n_th, n_pred), -1, np.int64)
    dist = np.full((n_th, n_pred), np.inf)
    taken = np.zeros((n_th, gt_xy.shape[0]), np.bool_)
    best_d = np.empty(n_th)
    best_g = np.empty(n_th, np.int64)
    for r in range(n_pred):
        p = order[r]
        k = pred_key[p]
        best_d[:] = np.inf
        best_g[:] = -1
        for g in range(gt_start[k], gt_stop[k]):
            d = np.sqrt(sq_norm2(pred_xy[p, 0] - gt_xy[g, 0], pred_xy[p, 1] - gt_xy[g, 1], mode))
            for t in range(n_th):
                # Strict '<' keeps the first GT on equal distance, as the devkit's scan does.
                if not taken[t, g] and d < best_d[t]:
                    best_d[t] = d
                    best_g[t] = g
        for t in range(n_th):
            if best_d[t] < dist_ths[t]:
                taken[t, best_g[t]] = True
                match[t, r] = best_g[t]
                dist[t, r] = best_d[t]
    return match, dist


def visiting_order(pred: DetectionBoxes) -> np.ndarray:
    """Prediction rows grouped by class, each class by descending score, ties by descending row.

    This equals, within every class, the devkit's ``sorted((score, i))[::-1]`` over that class's
    predictions in ``EvalBoxes.all`` order (== our row order).  -> (P,)
    """
    rows = np.arange(len(pred))
    # lexsort: last key is primary. -0.0 and 0.0 compare equal, as in Python's sort.
    return np.lexsort((-rows, -pred.score, pred.label))


def _interp_errors(err: np.ndarray, match_conf: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """Cumulative mean of a per-match error, resampled at the curve's confidences. -> (101,)"""
    tmp = cummean(err)
    # np.interp needs increasing abscissae: confidences descend, so run it on reversed arrays.
    return np.interp(conf[::-1], match_conf[::-1], tmp[::-1])[::-1]


def _curve(is_tp: np.ndarray, conf: np.ndarray, npos: int, errors: dict[str, np.ndarray]) -> MetricData:
    """The 101-point curve of one class and threshold from its visit-ordered TP flags.

    is_tp, conf: (M,) over the class's predictions in visiting order; errors: (K,) per match.
    """
    tp = np.cumsum(is_tp.astype(np.int64)).astype(float)
    fp = np.cumsum((~is_tp).astype(np.int64)).astype(float)
    prec = tp / (fp + tp)
    rec = tp / float(npos)
    rec_interp = np.linspace(0, 1, N_RECALL_POINTS)
    prec_i = np.interp(rec_interp, rec, prec, right=0)
    conf_i = np.interp(rec_interp, rec, conf, right=0)
    match_conf = conf[is_tp]
    resampled = {k: _interp_errors(v, match_conf, conf_i) for k, v in errors.items()}
    return MetricData(rec_interp, prec_i, conf_i, **resampled)


def _match_errors(gt: DetectionBoxes, pred: DetectionBoxes, g: np.ndarray, p: np.ndarray,
                  trans: np.ndarray, period: float) -> dict[str, np.ndarray]:
    """TP errors of matched pairs (gt row g[i], pred row p[i]), each (K,), in the devkit's arithmetic."""
    vel = xy_norm(pred.velocity[p] - gt.velocity[g])  # nan when either velocity is unknown
    sa, sr = gt.size[g], pred.size[p]
    inter = np.prod(np.minimum(sa, sr), axis=1)
    iou = inter / (np.prod(sa, axis=1) + np.prod(sr, axis=1) - inter)
    orient = np.abs(angle_diff(quaternion_yaw(gt.rotation[g]), quaternion_yaw(pred.rotation[p]), period))
    gt_attr = gt.attribute[g]
    acc = np.where(gt_attr == NO_ATTRIBUTE, np.nan, (gt_attr == pred.attribute[p]).astype(float))
    return {"trans_err": trans, "vel_err": vel, "scale_err": 1 - iou, "orient_err": orient, "attr_err": 1 - acc}


def accumulate(gt: DetectionBoxes, pred: DetectionBoxes, class_names: Sequence[str],
               dist_ths: Sequence[float]) -> dict[tuple[str, float], MetricData]:
    """Curves for every (class, threshold), as the devkit's ``accumulate`` gives them.

    gt and pred must be filtered already and share their sample index space.
    """
    if gt.sample_tokens != pred.sample_tokens:
        raise ValueError("accumulate: gt and pred must share sample_tokens (use DetectionBoxes.reindexed)")
    n_samples = len(gt.sample_tokens)
    n_groups = len(DETECTION_NAMES) * n_samples
    # GT grouped by (class, sample); a stable sort keeps annotation order inside a group.
    gt_key = gt.label * n_samples + gt.sample_idx
    gt_order = np.argsort(gt_key, kind="stable")
    bounds = np.searchsorted(gt_key[gt_order], np.arange(n_groups + 1))
    order = visiting_order(pred)
    ths = np.asarray(dist_ths, dtype=np.float64)
    match_sorted, dist = _greedy_match(order, pred.label * n_samples + pred.sample_idx,
                                       np.ascontiguousarray(pred.translation[:, :2]), bounds[:-1], bounds[1:],
                                       np.ascontiguousarray(gt.translation[gt_order, :2]), ths, blas_mode())
    # Back from positions in the grouped GT to GT rows.
    match = np.full_like(match_sorted, -1)  # (T, P)
    hit = match_sorted >= 0
    match[hit] = gt_order[match_sorted[hit]]

    label_of_visit = pred.label[order]
    npos_all = np.bincount(gt.label, minlength=len(DETECTION_NAMES))  # (10,) GT count per class
    out: dict[tuple[str, float], MetricData] = {}
    for name in class_names:
        c = DETECTION_ID[name]
        seg = np.flatnonzero(label_of_visit == c)  # this class's visits, contiguous and in order
        npos = int(npos_all[c])
        period = ORIENTATION_PERIOD.get(name, DEFAULT_ORIENTATION_PERIOD)
        for t, th in enumerate(dist_ths):
            m = match[t, seg]
            is_tp = m >= 0
            if npos == 0 or not is_tp.any():
                out[(name, float(th))] = MetricData.no_predictions()
                continue
            p_rows = order[seg][is_tp]
            errors = _match_errors(gt, pred, m[is_tp], p_rows, dist[t, seg][is_tp], period)
            out[(name, float(th))] = _curve(is_tp, pred.score[order[seg]], npos, errors)
    return out
