"""The L2 norm of 2-vectors, rounded exactly as the devkit's ``np.linalg.norm`` rounds it.

Why this exists: the devkit measures every centre distance and velocity error with
``np.linalg.norm`` of a 2-element array, which numpy computes as ``sqrt(x.dot(x))`` through BLAS.
OpenBLAS's ddot on FMA hardware evaluates ``fma(x1, x1, x0 * x0)``, which differs in the last bit
from ``x0 * x0 + x1 * x1`` for about 1 in 12 vectors. A last-bit difference decides a match when a
distance lies on a threshold (e.g. an offset of (0.3, 0.4) against 0.5 m), so we evaluate the same
expression. Which expression the local BLAS uses is probed once, on vectors that tell them apart.
"""

from __future__ import annotations

import functools

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# How the sum of squares of a 2-vector (a, b) is rounded.
PLAIN = 0  # a*a + b*b, each product rounded
FMA_HI = 1  # fma(b, b, a*a): what OpenBLAS's ddot does on FMA machines
FMA_LO = 2  # fma(a, a, b*b)

# Vectors on which the three roundings give pairwise different results (found by search):
# the first separates FMA_HI from the others, the second FMA_LO from the others.
_PROBES = ((0.006150766787412871, 1.4937276875423495), (-9.208675188958662, -1.1754556553734063))


@intrinsic
def _fma(typingctx, a, b, c):
    """Fused multiply-add a*b + c with one rounding (LLVM's llvm.fma, software fallback if needed)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        dbl = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [dbl], ir.FunctionType(dbl, [dbl, dbl, dbl]))
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True, inline="always")
def sq_norm2(a: float, b: float, mode: int) -> float:
    """Squared norm of (a, b) rounded according to ``mode``."""
    if mode == FMA_HI:
        return _fma(b, b, a * a)
    if mode == FMA_LO:
        return _fma(a, a, b * b)
    return a * a + b * b


@njit(cache=True)
def _norm_rows(d: np.ndarray, mode: int) -> np.ndarray:
    """d: (N, 2) -> (N,) norms; nan propagates like numpy's."""
    out = np.empty(d.shape[0])
    for i in range(d.shape[0]):
        out[i] = np.sqrt(sq_norm2(d[i, 0], d[i, 1], mode))
    return out


@njit(cache=True)
def _sq_one(a: float, b: float, mode: int) -> float:
    return sq_norm2(a, b, mode)


@functools.cache
def blas_mode() -> int:
    """The rounding numpy's 2-element float64 dot uses in this process (probed once)."""
    candidates = [PLAIN, FMA_HI, FMA_LO]
    for a, b in _PROBES:
        v = np.array([a, b])
        ref = float(v.dot(v))
        candidates = [m for m in candidates if float(_sq_one(a, b, m)) == ref]
    # No candidate fits only with an exotic BLAS; plain rounding is then the closest reading.
    return candidates[0] if candidates else PLAIN


def xy_norm(d: np.ndarray) -> np.ndarray:
    """Row norms of 2-vectors, bit-equal to ``np.linalg.norm`` of each row on its own.

    d: (N, 2) float  ->  (N,) float64
    """
    d = np.ascontiguousarray(d, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 2:
        raise ValueError(f"xy_norm: expected an (N, 2) array, got shape {d.shape}")
    return _norm_rows(d, blas_mode())
