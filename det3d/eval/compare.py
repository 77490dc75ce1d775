"""Compare our metrics summary with the official devkit's, value by value: the check behind
``scripts/eval_det3d.py --devkit`` and the devkit-agreement tests."""
from __future__ import annotations

from typing import Any

__all__ = ["summary_differences"]

IGNORED = {"eval_time", "meta"}


def summary_differences(ours: Any, theirs: Any, path: str = "", tol: float = 1e-9) -> list[str]:
    """Where our metrics summary and the devkit's differ by more than ``tol``, one line per value (nan equals
    nan; ``eval_time`` and ``meta`` are ignored: they describe the run, not the metric)."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        # thresholds are float keys in memory and strings once through JSON: compare them as strings
        ours, theirs = {str(k): v for k, v in ours.items()}, {str(k): v for k, v in theirs.items()}
        out = []
        for k in sorted(set(ours) | set(theirs), key=str):
            if k in IGNORED:
                continue
            if k not in ours or k not in theirs:
                out.append(f"{path}{k}: present on one side only")
            else:
                out += summary_differences(ours[k], theirs[k], f"{path}{k}.", tol)
        return out
    try:
        a, b = float(ours), float(theirs)
    except (TypeError, ValueError):
        return [] if ours == theirs else [f"{path[:-1]}: {ours!r} != {theirs!r}"]
    if a != a and b != b:
        return []
    return [] if abs(a - b) <= tol else [f"{path[:-1]}: ours {a!r}, devkit {b!r}"]
