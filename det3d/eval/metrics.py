"""Curves to numbers: AP, TP errors, mAP, the mean TP errors and NDS.

``MetricData`` is one (class, distance threshold) curve sampled at 101 recall points, as the
devkit's ``DetectionMetricData``. The reductions below use the devkit's exact numpy calls (same
slicing, same ``np.mean``/``np.nanmean`` over the same sequences), so every value is bit-equal to
the devkit's for the same curves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from det3d.eval.config import DetectionEvalConfig
from det3d.eval.constants import N_RECALL_POINTS, TP_METRIC_EXCLUSIONS, TP_METRICS


@dataclass(frozen=True, eq=False)
class MetricData:
    """One class at one matching threshold; every array is (101,), indexed by recall 0..1."""

    recall: np.ndarray
    precision: np.ndarray
    confidence: np.ndarray  # descending; 0 beyond the highest recall reached
    trans_err: np.ndarray
    vel_err: np.ndarray
    scale_err: np.ndarray
    orient_err: np.ndarray
    attr_err: np.ndarray

    def __post_init__(self) -> None:
        for name in ("recall", "precision", "confidence") + TP_METRICS:
            if np.shape(getattr(self, name)) != (N_RECALL_POINTS,):
                raise ValueError(f"MetricData.{name}: expected shape ({N_RECALL_POINTS},)")

    @classmethod
    def no_predictions(cls) -> "MetricData":
        """The curve of a class without any match (or without GT): zero precision, unit errors."""
        ones = np.ones(N_RECALL_POINTS)
        return cls(np.linspace(0, 1, N_RECALL_POINTS), np.zeros(N_RECALL_POINTS), np.zeros(N_RECALL_POINTS),
                   ones, ones.copy(), ones.copy(), ones.copy(), ones.copy())

    @property
    def max_recall_ind(self) -> int:
        """Index of the highest recall reached: the last point with non-zero confidence (0 if none)."""
        nz = np.flatnonzero(self.confidence)
        return int(nz[-1]) if nz.size else 0

    @property
    def max_recall(self) -> float:
        return float(self.recall[self.max_recall_ind])

    def serialize(self) -> dict[str, list[float]]:
        """The devkit's ``DetectionMetricData.serialize()`` (one entry of metrics_details.json)."""
        return {k: getattr(self, k).tolist() for k in ("recall", "precision", "confidence") + TP_METRICS}


def cummean(x: np.ndarray) -> np.ndarray:
    """Running mean ignoring nans; all-nan input gives ones (error 1 at every operating point).

    Leading nans give 0 until the first number, as in the devkit.  x: (M,)  ->  (M,)
    """
    nan = np.isnan(x)
    if nan.all():
        return np.ones(len(x))
    sums = np.nancumsum(x.astype(float))
    counts = np.cumsum(~nan)
    return np.divide(sums, counts, out=np.zeros_like(sums), where=counts != 0)


def _first_ind(min_recall: float) -> int:
    # Python's round, as the devkit; +1 excludes the point at min_recall itself.
    return round(100 * min_recall) + 1


def calc_ap(md: MetricData, min_recall: float, min_precision: float) -> float:
    """Area under the precision curve above min_recall and min_precision, normalised to [0, 1]."""
    if not 0 <= min_precision < 1:
        raise ValueError(f"calc_ap: min_precision must lie in [0, 1), got {min_precision}")
    if not 0 <= min_recall <= 1:
        raise ValueError(f"calc_ap: min_recall must lie in [0, 1], got {min_recall}")
    prec = md.precision[_first_ind(min_recall):] - min_precision
    prec[prec < 0] = 0
    return float(np.mean(prec)) / (1.0 - min_precision)


def calc_tp(md: MetricData, min_recall: float, metric_name: str) -> float:
    """Mean of a TP error curve from just above min_recall up to the highest recall reached.

    1.0 when the highest recall does not exceed min_recall (also the value for no match at all).
    """
    first, last = _first_ind(min_recall), md.max_recall_ind
    if last < first:
        return 1.0
    return float(np.mean(getattr(md, metric_name)[first:last + 1]))


@dataclass(frozen=True, eq=False)
class DetectionMetrics:
    """Per-class APs and TP errors, and the summary numbers derived from them like the devkit's."""

    cfg: DetectionEvalConfig
    label_aps: Mapping[str, Mapping[float, float]]  # class -> dist_th -> AP
    label_tp_errors: Mapping[str, Mapping[str, float]]  # class -> TP metric -> error (nan if excluded)
    eval_time: float | None = None
    metric_data: Mapping[tuple[str, float], MetricData] = field(default_factory=dict)

    @property
    def mean_dist_aps(self) -> dict[str, float]:
        """AP per class, averaged over the distance thresholds."""
        return {c: np.mean(list(d.values())) for c, d in self.label_aps.items()}

    @property
    def mean_ap(self) -> float:
        return float(np.mean(list(self.mean_dist_aps.values())))

    @property
    def tp_errors(self) -> dict[str, float]:
        """Mean of each TP error over the classes, ignoring the excluded (nan) entries."""
        return {m: float(np.nanmean([self.label_tp_errors[c][m] for c in self.cfg.class_names]))
                for m in TP_METRICS}

    @property
    def tp_scores(self) -> dict[str, float]:
        """1 - error, bounded below by 0 (velocity and translation errors are unbounded)."""
        return {m: max(0.0, 1.0 - e) for m, e in self.tp_errors.items()}

    @property
    def nd_score(self) -> float:
        """NDS = (w * mAP + sum of the TP scores) / (w + number of TP metrics), w = mean_ap_weight."""
        scores = self.tp_scores
        total = float(self.cfg.mean_ap_weight * self.mean_ap + np.sum(list(scores.values())))
        return total / float(self.cfg.mean_ap_weight + len(scores))

    def summary(self, meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The content of the devkit's metrics_summary.json, keys and structure alike.

        Per-threshold keys are strings ("0.5", "1.0", ...) as json.dump writes the devkit's float
        keys; excluded TP errors stay nan (json writes NaN). ``meta`` is the results file's block.
        """
        return {
            "label_aps": {c: {str(th): ap for th, ap in d.items()} for c, d in self.label_aps.items()},
            "mean_dist_aps": self.mean_dist_aps,
            "mean_ap": self.mean_ap,
            "label_tp_errors": {c: dict(d) for c, d in self.label_tp_errors.items()},
            "tp_errors": self.tp_errors,
            "tp_scores": self.tp_scores,
            "nd_score": self.nd_score,
            "eval_time": self.eval_time,
            "cfg": self.cfg.serialize(),
            "meta": dict(meta) if meta is not None else {},
        }

    def details(self) -> dict[str, dict[str, list[float]]]:
        """The content of the devkit's metrics_details.json: "class:dist_th" -> curve."""
        return {f"{c}:{th}": md.serialize() for (c, th), md in self.metric_data.items()}


def compute_metrics(metric_data: Mapping[tuple[str, float], MetricData], cfg: DetectionEvalConfig,
                    eval_time: float | None = None) -> DetectionMetrics:
    """APs at every threshold and TP errors at ``cfg.dist_th_tp``, for every class of ``cfg``."""
    label_aps: dict[str, dict[float, float]] = {}
    label_tp: dict[str, dict[str, float]] = {}
    for c in cfg.class_names:
        label_aps[c] = {th: calc_ap(metric_data[(c, th)], cfg.min_recall, cfg.min_precision)
                        for th in cfg.dist_ths}
        md_tp = metric_data[(c, cfg.dist_th_tp)]
        skipped = TP_METRIC_EXCLUSIONS.get(c, ())
        label_tp[c] = {m: (np.nan if m in skipped else calc_tp(md_tp, cfg.min_recall, m)) for m in TP_METRICS}
    return DetectionMetrics(cfg, label_aps, label_tp, eval_time, dict(metric_data))
