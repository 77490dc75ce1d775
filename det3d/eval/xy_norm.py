"""The L2 norm of 2-vectors, rounded exactly as the devkit's ``np.linalg.norm`` rounds it.

Why this exists: the devkit measures every centre distance and velocity error with
``np.linalg.norm`` of a 2-element array, which numpy computes as ``sqrt(x.dot(x))``. For float64
``x.dot(x)`` runs numpy's ``DOUBLE_dot``, i.e. BLAS ddot, and OpenBLAS's ddot on FMA hardware
evaluates ``fma(x1, x1, x0 * x0)``: that differs in the last bit from ``x0 * x0 + x1 * x1`` for
about 1 in 12 vectors, and a last bit decides a match when a distance lies on a threshold.

numpy's ``vecdot`` (numpy >= 2) and ``matmul`` of a (1, 2) row by a (2, 1) column call that very
``DOUBLE_dot`` for each row of a stack (numpy's matmul.c.src), so they give ``x.dot(x)`` bit for bit,
whatever BLAS and rounding this machine has, without a compiled kernel. (An earlier version probed
the rounding and re-implemented it in numba; loading numba's compiler for it was most of the
metric's cold start.)
"""

from __future__ import annotations

import numpy as np


def sq_norms_matmul(d: np.ndarray) -> np.ndarray:
    """(N, 2) contiguous float64 -> (N,): one DOUBLE_dot per row through matmul (numpy 1.26 has no vecdot)."""
    return np.matmul(d[:, None, :], d[:, :, None]).reshape(-1)


def sq_norms_vecdot(d: np.ndarray) -> np.ndarray:
    """(N, 2) contiguous float64 -> (N,): the same DOUBLE_dot per row, about twice as fast as matmul."""
    return np.vecdot(d, d)


_SQ_NORMS = sq_norms_vecdot if hasattr(np, "vecdot") else sq_norms_matmul


def sq_norms(d: np.ndarray) -> np.ndarray:
    """Squared norms of 2-vectors, each bit-equal to ``v.dot(v)`` of the row on its own.

    d: (N, 2) float  ->  (N,) float64
    """
    # Contiguous rows: numpy's dot then hands BLAS a unit stride, as it does for a lone vector.
    return _SQ_NORMS(np.ascontiguousarray(d, dtype=np.float64))


def xy_norm(d: np.ndarray) -> np.ndarray:
    """Row norms of 2-vectors, bit-equal to ``np.linalg.norm`` of each row on its own; nan propagates.

    d: (N, 2) float  ->  (N,) float64
    """
    d = np.asarray(d)
    if d.ndim != 2 or d.shape[1] != 2:
        raise ValueError(f"xy_norm: expected an (N, 2) array, got shape {d.shape}")
    return np.sqrt(sq_norms(d))
