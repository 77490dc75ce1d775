"""Greedy matching of predictions to GT, and the 101-point curves it yields (devkit ``accumulate``).

Per class, predictions are visited by descending score; each takes the nearest untaken GT of its
sample and class (xy centre distance, first GT on equal distance) and is a true positive when that
distance is strictly below the threshold; otherwise it is a false positive and takes nothing.
The devkit orders predictions with ``sorted((score, index))[::-1]``: ties in score go to the
prediction that comes *later* in the results (higher index), which we reproduce.

The greedy pass is sequential only where predictions compete for a GT, i.e. within a (class,
sample) group. So it runs in rounds, vectorised over all groups and thresholds (one taken-set per
threshold): round r decides the r-th contested prediction of every group, and round 0 also every
prediction that no other one competes with. Only pairs closer than the largest threshold enter:
a farther GT can never be accepted, and dropping it cannot change which nearer GT is the nearest.
The pass is numpy, not numba, on purpose: in a process that has not run numba yet, numba's
one-time set-up (its typing and lowering registries, and the scipy.linalg it imports to find a
BLAS) was ~0.9 s of the first ``evaluate()`` (docs/BENCHMARKS.md, "Metric cold start").
Everything after it is vectorised numpy on the same arrays, in the devkit's arithmetic.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from det3d.eval.boxes import DetectionBoxes
from det3d.eval.constants import (
    DEFAULT_ORIENTATION_PERIOD, DETECTION_ID, DETECTION_NAMES, N_RECALL_POINTS, NO_ATTRIBUTE, ORIENTATION_PERIOD,
)
from det3d.eval.geometry import angle_diff, quaternion_yaw
from det3d.eval.metrics import MetricData, cummean
from det3d.eval.xy_norm import xy_norm


def _rank_in_run(keys: np.ndarray) -> np.ndarray:
    """How many earlier elements share each element's key: 0, 1, 2, ... per key.  (N,) -> (N,)"""
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    rank = np.empty(keys.size, np.int64)
    rank[order] = np.arange(keys.size) - np.repeat(starts, np.diff(np.r_[starts, keys.size]))
    return rank


def near_pairs(v_key: np.ndarray, v_xy: np.ndarray, gt_key: np.ndarray, gt_xy: np.ndarray,
               reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(visit, GT) pairs of the same group whose centre distance is below ``reach``, and that distance.

    Candidates come from a window |dx| <= reach around each GT, found by searchsorted on a
    (group, x) composite, so the work follows the real neighbours, not group size squared. The
    distance is the devkit's (``np.linalg.norm`` of gt - pred, bit for bit).
    v_key, v_xy: (V,), (V, 2); gt_key, gt_xy: (G,), (G, 2)  ->  visit, GT row, distance, each (Q,),
    one entry per (visit, GT) pair, in no particular order.
    """
    x = np.concatenate([gt_xy[:, 0], v_xy[:, 0]])
    x0 = x.min() if x.size else 0.0
    # Groups sit one span apart, so a window never reaches into the next group. Each composite is
    # off by at most ~2 ulp of the largest one (top), so a window that is 1e-14 * top wider than
    # reach misses no neighbour (1e-5 m on nuScenes-sized inputs); the exact test below decides.
    span = (x.max() - x0 if x.size else 0.0) + 2 * reach + 1.0
    top = span * (max(gt_key.max(initial=0), v_key.max(initial=0)) + 1)
    margin = reach + 1e-6 + 1e-14 * top
    c_v = v_key * span + (v_xy[:, 0] - x0)
    by_c = np.argsort(c_v)
    c_sorted = c_v[by_c]
    # Each GT looks up its window of visits: there are fewer GT than predictions to search with.
    c_gt = gt_key * span + (gt_xy[:, 0] - x0)
    lo = np.searchsorted(c_sorted, c_gt - margin, "left")
    n = np.searchsorted(c_sorted, c_gt + margin, "right") - lo  # (G,) candidate visits per GT
    pg = np.repeat(np.arange(gt_key.size), n)
    pv = by_c[np.arange(pg.size) - np.repeat(np.cumsum(n) - n - lo, n)]
    dist = xy_norm(gt_xy.take(pg, axis=0) - v_xy.take(pv, axis=0))  # take: several times faster than [pg]
    keep = (dist < reach) & (gt_key[pg] == v_key[pv])
    return pv[keep], pg[keep], dist[keep]


def _rounds(v_key: np.ndarray, pv: np.ndarray, pg: np.ndarray, n_gt: int) -> np.ndarray:
    """The round of each near pair's visit, so that no two visits of a round share a near GT.

    A GT near a single visit cannot be fought over: a visit whose near GT are all such is
    decided in round 0 whatever the order. The others ("contested") go one per group and round,
    in visiting order, so every earlier visit of a group has taken its GT before a later one looks.
    -> (Q,) round of each pair
    """
    cand, pair_cand = np.unique(pv, return_inverse=True)  # visits with a near pair, in visiting order
    contested = np.zeros(cand.size, np.bool_)
    contested[pair_cand[np.bincount(pg, minlength=n_gt)[pg] > 1]] = True
    rank = np.zeros(cand.size, np.int64)
    rank[contested] = _rank_in_run(v_key[cand[contested]])
    return rank[pair_cand]


def _greedy_match(v_key: np.ndarray, pv: np.ndarray, pg: np.ndarray, pd: np.ndarray, n_gt: int,
                  dist_ths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy nearest-untaken matching for every threshold, in rounds (see ``_rounds``).

    v_key: (V,) group of each visit, visits in visiting order; pv, pg, pd: the near pairs of
    ``near_pairs`` (GT are rows of the filtered GT).
    -> match (T, V): GT row taken by each visit, -1 for a false positive; dist (T, V): its distance (inf if none).
    """
    n_th, n_visits = dist_ths.shape[0], v_key.shape[0]
    match = np.full((n_th, n_visits), -1, np.int64)
    dist = np.full((n_th, n_visits), np.inf)
    if pv.size == 0:
        return match, dist
    pair_round = _rounds(v_key, pv, pg, n_gt)
    # By round, then visit, then GT row: the devkit's scan order, which decides ties in distance.
    o = np.lexsort((pg, pv, pair_round))
    pv, pg, pd, pair_round = pv[o], pg[o], pd[o], pair_round[o]
    seg = np.flatnonzero(np.r_[True, pv[1:] != pv[:-1]])  # first pair of each visit
    seg_len = np.diff(np.r_[seg, pv.size])
    bounds = np.searchsorted(pair_round[seg], np.arange(pair_round[-1] + 2))  # visits of each round
    taken = np.zeros((n_th, n_gt), np.bool_)
    for s0, s1 in zip(bounds[:-1], bounds[1:]):  # every round holds a visit; a loop over rounds, not boxes
        _round(seg[s0:s1], seg_len[s0:s1], pv, pg, pd, taken, dist_ths, match, dist)
    return match, dist


def _round(seg: np.ndarray, seg_len: np.ndarray, pv: np.ndarray, pg: np.ndarray, pd: np.ndarray,
           taken: np.ndarray, dist_ths: np.ndarray, match: np.ndarray, dist: np.ndarray) -> None:
    """One round: each visit takes its nearest untaken GT (first on ties) if closer than the threshold."""
    a, b = seg[0], seg[-1] + seg_len[-1]
    starts = seg - a
    g = pg[a:b]
    d = np.where(taken[:, g], np.inf, pd[a:b])  # (T, n)
    best = np.minimum.reduceat(d, starts, axis=1)  # (T, m): nearest untaken per visit
    at_best = d == np.repeat(best, seg_len, axis=1)
    first = np.minimum.reduceat(np.where(at_best, np.arange(b - a), b - a), starts, axis=1)
    t, s = np.nonzero(best < dist_ths[:, None])  # strict '<', as the devkit's is_match
    picked = g[first[t, s]]
    taken[t, picked] = True
    visit = pv[a + starts[s]]
    match[t, visit] = picked
    dist[t, visit] = best[t, s]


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
    order = visiting_order(pred)
    ths = np.asarray(dist_ths, dtype=np.float64)
    v_key = (pred.label * n_samples + pred.sample_idx)[order]
    pairs = near_pairs(v_key, pred.translation[order, :2], gt.label * n_samples + gt.sample_idx,
                       gt.translation[:, :2], float(ths.max()))
    match, dist = _greedy_match(v_key, *pairs, len(gt), ths)  # (T, P) GT rows, by visit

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
