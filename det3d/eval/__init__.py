"""The nuScenes detection metric (devkit 1.2.0, detection_cvpr_2019), vectorised, devkit-free.

    from det3d.eval import evaluate, GroundTruth, DetectionBoxes, read_results
    metrics = evaluate(gt, preds)          # -> DetectionMetrics
    metrics.summary(meta)                  # metrics_summary.json content
"""

from det3d.eval.boxes import DetectionBoxes, GroundTruth, RackBoxes
from det3d.eval.config import CVPR_2019, ConfigError, DetectionEvalConfig
from det3d.eval.evaluate import evaluate, evaluate_results_file, format_summary
from det3d.eval.metrics import DetectionMetrics, MetricData
from det3d.eval.results_json import ResultsFormatError, make_meta, read_results, write_results

__all__ = [
    "CVPR_2019", "ConfigError", "DetectionBoxes", "DetectionEvalConfig", "DetectionMetrics", "GroundTruth",
    "MetricData", "RackBoxes", "ResultsFormatError", "evaluate", "evaluate_results_file", "format_summary",
    "make_meta", "read_results", "write_results",
]
