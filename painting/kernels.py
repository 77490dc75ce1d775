"""numba kernels of the paint op: projection + bounds + occlusion + gather + camera combine in one pass.

Design (measured in scripts/bench_painting.py, docs/BENCHMARKS.md):
- float32 arithmetic throughout (points are float32; pixel error from float32 matrices stays < 1e-3 px),
  one reciprocal per projection, no temporaries: a point is read once and its PAINTED_DIMS output floats written once.
- Work is split into chunks of ``CHUNK`` points interleaved over the threads (load balance: points behind
  all cameras are cheap). Inside a chunk the loop runs camera-outer so that each camera's score map is
  fetched from the typed list once per chunk and its gathers stay local; a per-thread scratch holds the
  (up to V) score rows of every point of the chunk until the cameras are combined.
- ``error_model='numpy'``: IEEE division (inf/NaN) instead of numba's default zero-division check, whose
  branch and Python-error path blocked vectorisation (measured: 2-3x the instructions).
- Exact IEEE operation order, no ``fastmath`` reassociation or FMA contraction: the benchmark's numpy
  reference reproduces the outputs bit for bit, and results do not depend on the machine's vector width.
- float16 score maps are read in place as uint16 bit patterns and widened exactly by LLVM's half -> float
  conversion (numba has no float16 type; on x86 this is the F16C instruction). The map dtype is a run-time
  flag per camera, so the kernel compiles once (cached on disk) for every input.
- Camera combination is a function of the *set* of score rows, never of camera order: the candidate rows
  are ranked by a total order on values (lower background first, then higher class scores
  lexicographically), and ``mean`` sums in that rank order.
"""
from __future__ import annotations

import os

import numba as nb
import numpy as np
from numba import prange, types
from llvmlite import ir
from numba.extending import intrinsic, overload

from scenes.layout import NUM_SCORE_CHANNELS, RAW_DIMS

# numba's OpenMP threading layer shares libgomp with torch. In a process that paints with a segmenter under
# OMP_NUM_THREADS=1 (the recipe's one process per core), the first paint launch changed how the segmenter's
# torch ops ran afterwards: 2.0-2.6x slower painting beside another busy process, and score maps that
# differ in the last float16 bit from a 1-thread run (docs/BENCHMARKS.md, "numba's OpenMP and torch").
# numba's own workqueue threads touch no OpenMP state. These kernels are its only parallel launches and
# run from one thread at a time (the workqueue layer refuses concurrent launches), so they use it, unless
# the user chose a layer (NUMBA_THREADING_LAYER). Read by numba at the first parallel launch.
if not os.environ.get("NUMBA_THREADING_LAYER"):
    nb.config.THREADING_LAYER = "workqueue"

NS = NUM_SCORE_CHANNELS   # score channels: background + the classes (scenes.layout)
RAW = RAW_DIMS            # raw channels copied through; the scores start at out[:, RAW]
CHUNK = 512        # points per work item
BIG = np.float32(3.0e38)

POLICY_MAX_FOREGROUND, POLICY_MEAN, POLICY_ELEMENTWISE_MAX = 0, 1, 2



@intrinsic
def _half_bits_to_f32(typingctx, h):
    """uint16 float16 bits -> float32, exactly: LLVM's fpext from half (one vcvtph2ps with F16C)."""
    if not (isinstance(h, types.Integer) and h.bitwidth == 16):
        return None

    def codegen(context, builder, signature, args):
        return builder.fpext(builder.bitcast(args[0], ir.HalfType()), ir.FloatType())
    return types.float32(h), codegen


@intrinsic
def _f32_to_half_bits(typingctx, x):
    """float32 -> its float16 bit pattern (uint16), rounded to nearest even: LLVM's fptrunc to half (one
    vcvtps2ph with F16C). numpy's float32 -> float16 cast, which the store used before, takes ~11 ns per
    value on the scores' subnormals (a third of a painted sample's writing)."""
    if not (isinstance(x, types.Float) and x.bitwidth == 32):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(builder.fptrunc(args[0], ir.HalfType()), ir.IntType(16))
    return types.uint16(x), codegen


def _pointer_intrinsic(dtype):
    """An intrinsic turning an int64 data address into a typed pointer to ``dtype`` elements."""
    ptr_t = types.CPointer(dtype)

    @intrinsic
    def address_as_pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(ptr_t))
        return ptr_t(address), codegen
    return address_as_pointer


# The maps are passed as data addresses (the caller keeps the arrays alive for the call), with a per-camera
# float16/float32 flag read at run time: numba's typed List costs ~1 s of uncacheable compilation in every
# new process, a tuple of arrays would compile once per camera count, and a dtype-typed argument once per dtype.
_u16_pointer = _pointer_intrinsic(types.uint16)
_f32_pointer = _pointer_intrinsic(types.float32)


def to_f32(x):
    """A map value as float32: a uint16 is a float16 bit pattern. This is the Python meaning; inside numba
    code the overload below compiles the same rule (F16C for the bit patterns)."""
    if isinstance(x, (np.integer, int)):
        return np.uint16(x).view(np.float16).astype(np.float32)
    return np.float32(x)


@overload(to_f32, inline="always")
def _to_f32_overload(x):
    if isinstance(x, types.Integer):   # a float16 bit pattern held as uint16
        return lambda x: _half_bits_to_f32(x)
    return lambda x: np.float32(x)


@nb.njit(inline="always", error_model="numpy")
def _project_chunk(xs, ys, zs, m, mats, v, width, height, min_depth, dz, du, dw, ok):
    """Camera depth, u + 0.5, v + 0.5 and in-view flag of ``m`` points, branch-free so LLVM vectorises it.

    In view: depth > min_depth (NaN-safe: NaN points are never in view) and the pixel
    (floor(v + 0.5), floor(u + 0.5)) inside the image. The operation order here is the contract the
    benchmark's numpy reference reproduces exactly.
    """
    one = np.float32(1.0)
    half = np.float32(0.5)
    zero = np.float32(0.0)
    a0, a1, a2, a3 = mats[v, 0], mats[v, 1], mats[v, 2], mats[v, 3]
    b0, b1, b2, b3 = mats[v, 4], mats[v, 5], mats[v, 6], mats[v, 7]
    c0, c1, c2, c3 = mats[v, 8], mats[v, 9], mats[v, 10], mats[v, 11]
    for il in range(m):
        x, y, z = xs[il], ys[il], zs[il]
        d = c0 * x + c1 * y + c2 * z + c3
        inv = one / d
        uh = (a0 * x + a1 * y + a2 * z + a3) * inv + half
        wh = (b0 * x + b1 * y + b2 * z + b3) * inv + half
        fu = np.floor(uh)
        fw = np.floor(wh)
        dz[il] = d
        du[il] = uh
        dw[il] = wh
        ok[il] = (d > min_depth) & (fu >= zero) & (fu < width) & (fw >= zero) & (fw < height)


@nb.njit(inline="always", error_model="numpy")
def _better(rows, a, b):
    """Row a ranks strictly before row b: lower background, then higher class scores in channel order."""
    if rows[a, 0] != rows[b, 0]:
        return rows[a, 0] < rows[b, 0]
    for c in range(1, NS):
        if rows[a, c] != rows[b, c]:
            return rows[a, c] > rows[b, c]
    return False


@nb.njit(inline="always", error_model="numpy")
def _load_chunk(points, i0, m, xs, ys, zs):
    for il in range(m):
        i = np.uint64(i0 + il)     # unsigned: no negative-index wrap code
        xs[il] = points[i, np.uint64(0)]
        ys[il] = points[i, np.uint64(1)]
        zs[il] = points[i, np.uint64(2)]


@nb.njit(fastmath=True, cache=True, error_model="numpy")
def _chunk_box(xs, ys, zs, m, box):
    """box[:] = centre (3) and half-extent (3) of the chunk's axis-aligned bounding box, float64.

    fastmath lets the min/max reductions vectorise (4x faster). It can only mishandle NaN/inf coordinates,
    whose points are never in view; the box then holds a NaN/inf and ``_box_outside`` culls nothing.
    """
    x0 = x1 = xs[0]
    y0 = y1 = ys[0]
    z0 = z1 = zs[0]
    for il in range(1, m):
        x0 = min(x0, xs[il])
        x1 = max(x1, xs[il])
        y0 = min(y0, ys[il])
        y1 = max(y1, ys[il])
        z0 = min(z0, zs[il])
        z1 = max(z1, zs[il])
    box[0] = 0.5 * (np.float64(x0) + np.float64(x1))
    box[1] = 0.5 * (np.float64(y0) + np.float64(y1))
    box[2] = 0.5 * (np.float64(z0) + np.float64(z1))
    box[3] = 0.5 * (np.float64(x1) - np.float64(x0))
    box[4] = 0.5 * (np.float64(y1) - np.float64(y0))
    box[5] = 0.5 * (np.float64(z1) - np.float64(z0))


@nb.njit(inline="always", error_model="numpy")
def _box_outside(planes, v, box):
    """True when the box lies wholly outside one of camera v's 5 frustum half-spaces (planes[v, k] . p > 0
    inside), with a margin far above float32 rounding, so culling never changes a result."""
    if not np.isfinite(box[0] + box[1] + box[2] + box[3] + box[4] + box[5]):
        return False
    for k in range(5):
        a, b, c, e = planes[v, k, 0], planes[v, k, 1], planes[v, k, 2], planes[v, k, 3]
        best = a * box[0] + b * box[1] + c * box[2] + e + abs(a) * box[3] + abs(b) * box[4] + abs(c) * box[5]
        scale = abs(a) * (abs(box[0]) + box[3]) + abs(b) * (abs(box[1]) + box[4]) + abs(c) * (abs(box[2]) + box[5]) + abs(e)
        if best < -1e-4 * scale - 1e-6:
            return True
    return False


@nb.njit(cache=True, error_model="numpy")
def _gather_chunk(points, i0, m, mats, planes, bounds, mscale, mshape, mstride, map_addr, map_len, map_half, min_depth,
                  use_occ, zbuf, zoff, zgw, ccol, crow, coff, roff, occ_scale, abs_tol, win_addr, xs, ys, zs, dz, du,
                  dw, ok, box, rows, rsum, cnt, sbits, obits, gbits, bad, out):
    """Stage 1 of a chunk: the raw channels, and for every camera the raw score row (and its sum) of every
    point it sees. A point's first row goes straight into its output row (the common one-camera case then
    needs no copy); further rows go to the scratch ``rows``."""
    zero = np.float32(0.0)
    nv = mats.shape[0]
    cnt[:m] = 0
    sbits[:m] = 0
    obits[:m] = 0
    gbits[:m] = 0
    for il in range(m):
        i = np.uint64(i0 + il)
        for c in range(RAW):
            out[i, np.uint64(c)] = points[i, np.uint64(c)]
    _load_chunk(points, i0, m, xs, ys, zs)
    _chunk_box(xs, ys, zs, m, box)
    for v in range(mats.shape[0]):
        if _box_outside(planes, v, box):
            continue
        half = map_half[v]
        m16 = nb.carray(_u16_pointer(map_addr[v]), (map_len[v] if half else 0,))
        m32 = nb.carray(_f32_pointer(map_addr[v]), (0 if half else map_len[v],))
        sx, sy = mscale[v, 0], mscale[v, 1]
        mh, mw = mshape[v, 0], mshape[v, 1]
        sc, sr, scol = mstride[v, 0], mstride[v, 1], mstride[v, 2]
        # the camera's depth window (C-contiguous float32 [2, mh, mw]: near, far), or none (address 0)
        has_win = win_addr[v] != 0
        win = nb.carray(_f32_pointer(win_addr[v]), (2 * mh * mw if has_win else 0,))
        _project_chunk(xs, ys, zs, m, mats, v, bounds[v, 0], bounds[v, 1], min_depth, dz, du, dw, ok)
        for il in range(m):
            if not ok[il]:
                continue
            d = dz[il]
            if use_occ:
                cc = ccol[np.uint64(coff[v] + np.int64(np.floor(du[il])))]
                cr = crow[np.uint64(roff[v] + np.int64(np.floor(dw[il])))]
                zc = zbuf[np.uint64(zoff[v] + cr * zgw[v] + cc)]
                if d > zc * occ_scale + abs_tol:
                    obits[il] |= 1 << v
                    continue
            mc = min(np.int64(np.floor(du[il] * sx)), mw - 1)
            mr = min(np.int64(np.floor(dw[il] * sy)), mh - 1)
            if has_win:
                w = np.uint64(mr * mw + mc)
                if not (d >= win[w] and d <= win[w + np.uint64(mh * mw)]):
                    gbits[il] |= 1 << v
                    continue
            base = mr * sr + mc * scol
            k = cnt[il]
            # Row k of this point: its output row for the first camera, else scratch row il * nv + k - 1.
            # Four spelled-out loops: binding either array to one name, or passing it to an inlined helper,
            # costs an atomic incref/decref per point; unsigned indices skip numba's negative-index wrap.
            s = zero
            neg = False
            if k == 0:
                r = np.uint64(i0 + il)
                if half:
                    for c in range(NS):
                        val = to_f32(m16[np.uint64(base + c * sc)])
                        neg |= val < zero
                        out[r, np.uint64(RAW + c)] = val
                        s += val
                else:
                    for c in range(NS):
                        val = m32[np.uint64(base + c * sc)]
                        neg |= val < zero
                        out[r, np.uint64(RAW + c)] = val
                        s += val
            else:
                r = np.uint64(il * nv + k - 1)
                if half:
                    for c in range(NS):
                        val = to_f32(m16[np.uint64(base + c * sc)])
                        neg |= val < zero
                        rows[r, np.uint64(c)] = val
                        s += val
                else:
                    for c in range(NS):
                        val = m32[np.uint64(base + c * sc)]
                        neg |= val < zero
                        rows[r, np.uint64(c)] = val
                        s += val
            if neg or not (s > zero and s <= BIG):   # NaN/inf make s fail too; a k == 0 row is zeroed later
                bad[v] = 1
                continue
            rsum[il, k] = s
            cnt[il] = k + 1
            sbits[il] |= 1 << v


@nb.njit(cache=True, error_model="numpy")
def _combine_chunk(i0, m, nv, policy, rows, rsum, cnt, sbits, obits, gbits, acc, order, out, seen, occluded, gated):
    """Stage 2 of a chunk: renormalise each point's rows and combine them by the policy into its output row."""
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for il in range(m):
        i = np.uint64(i0 + il)      # unsigned: no negative-index wrap code in the common paths
        seen[i] = sbits[il]
        occluded[i] = obits[il]
        gated[i] = gbits[il]
        k = cnt[il]
        if k == 0:
            for c in range(NS):
                out[i, np.uint64(RAW + c)] = zero
            continue
        inv = one / rsum[il, 0]
        if k == 1:                  # the common case: one camera, its row renormalised in place
            for c in range(NS):
                out[i, np.uint64(RAW + c)] = out[i, np.uint64(RAW + c)] * inv
            continue
        # several cameras: gather all k normalised rows in the scratch (the first camera's last; the
        # policies depend on the set of rows only, not on their order)
        r0 = il * nv
        for c in range(NS):
            rows[r0 + k - 1, c] = out[i, RAW + c] * inv
        for j in range(1, k):
            inv = one / rsum[il, j]
            for c in range(NS):
                rows[r0 + j - 1, c] = rows[r0 + j - 1, c] * inv
        if policy == POLICY_MAX_FOREGROUND:
            best = r0
            for j in range(r0 + 1, r0 + k):
                if _better(rows, j, best):
                    best = j
            for c in range(NS):
                out[i, RAW + c] = rows[best, c]
        elif policy == POLICY_MEAN:
            for j in range(k):                     # insertion sort by rank: order-independent sum
                order[j] = r0 + j
                q = j
                while q > 0 and _better(rows, order[q], order[q - 1]):
                    order[q], order[q - 1] = order[q - 1], order[q]
                    q -= 1
            for c in range(NS):
                acc[c] = rows[order[0], c]
            for j in range(1, k):
                for c in range(NS):
                    acc[c] += rows[order[j], c]
            kf = np.float32(k)
            for c in range(NS):
                out[i, RAW + c] = acc[c] / kf
        else:                                      # elementwise max, renormalised
            s = zero
            for c in range(NS):
                mx = rows[r0, c]
                for j in range(r0 + 1, r0 + k):
                    mx = max(mx, rows[j, c])
                acc[c] = mx
                s += mx
            inv = one / s
            for c in range(NS):
                out[i, RAW + c] = acc[c] * inv


@nb.njit(parallel=True, cache=True, error_model="numpy")
def paint_kernel(points, mats, planes, bounds, mscale, mshape, mstride, map_addr, map_len, map_half, min_depth,
                 policy, use_occ, zbuf, zoff, zgw, ccol, crow, coff, roff, rel_tol, abs_tol, win_addr, nthreads, out,
                 seen, occluded, gated, bad):
    """Paint ``points`` [N, RAW] into ``out`` [N, RAW + NS] (see ``painting.paint.paint``).

    mats [V, 12] the top three rows of each lidar2img; planes [V, 5, 4] float64 frustum half-spaces (chunks
    wholly outside one are skipped for that camera: most chunk/camera pairs); bounds [V, 2] image (W, H);
    mscale [V, 2] map pixels per image pixel (sx, sy); mshape [V, 2] map (h, w); mstride [V, 3] element
    strides (channel, row, col) into camera v's flat map buffer of ``map_len[v]`` elements at address
    ``map_addr[v]``, float16 (bits) where ``map_half[v]`` else float32; zbuf the dilated z-buffers
    (flat, camera v at zoff[v], width zgw[v]; pixel -> cell tables as in ``zbuffer_kernel``); win_addr [V]
    the address of camera v's C-contiguous float32 [2, h, w] depth window (near, far per map pixel), 0 for
    none. seen / occluded / gated [N] get bit v set when camera v paints / is refused by the occlusion
    filter / by its depth window (a depth outside [near, far], NaN included); bad[v] is set when camera v's
    map holds a pixel that is negative, not finite or sums to <= 0 (that pixel is skipped). This parallel shell
    only hands out chunks: the work is in two plain functions, which keeps numba's (slow) parallel compilation
    small.
    """
    n = points.shape[0]
    nv = max(mats.shape[0], 1)
    occ_scale = np.float32(1.0) + rel_tol
    nchunks = (n + CHUNK - 1) // CHUNK
    nthreads = min(nthreads, max(nchunks, 1))   # an argument: get_num_threads() would block caching
    for t in prange(nthreads):
        rows = np.empty((CHUNK * nv, NS), np.float32)
        rsum = np.empty((CHUNK, nv), np.float32)
        cnt = np.empty(CHUNK, np.int64)
        sbits = np.empty(CHUNK, np.int64)
        obits = np.empty(CHUNK, np.int64)
        gbits = np.empty(CHUNK, np.int64)
        xs = np.empty(CHUNK, np.float32)
        ys = np.empty(CHUNK, np.float32)
        zs = np.empty(CHUNK, np.float32)
        dz = np.empty(CHUNK, np.float32)
        du = np.empty(CHUNK, np.float32)
        dw = np.empty(CHUNK, np.float32)
        ok = np.empty(CHUNK, np.bool_)
        acc = np.empty(NS, np.float32)
        order = np.empty(nv, np.int64)
        box = np.empty(6, np.float64)
        for ch in range(t, nchunks, nthreads):
            i0 = ch * CHUNK
            m = min(n, i0 + CHUNK) - i0
            _gather_chunk(points, i0, m, mats, planes, bounds, mscale, mshape, mstride, map_addr, map_len, map_half,
                          min_depth, use_occ, zbuf, zoff, zgw, ccol, crow, coff, roff, occ_scale, abs_tol, win_addr,
                          xs, ys, zs, dz, du, dw, ok, box, rows, rsum, cnt, sbits, obits, gbits, bad, out)
            _combine_chunk(i0, m, nv, policy, rows, rsum, cnt, sbits, obits, gbits, acc, order, out, seen, occluded,
                           gated)


@nb.njit(parallel=True, cache=True, error_model="numpy")
def zbuffer_kernel(points, mats, planes, bounds, min_depth, zoff, zgw, ccol, crow, coff, roff, nthreads, zbuf):
    """Per-camera minimum depth over the points in each z-buffer cell, into ``zbuf`` [T, cells] (one buffer
    per thread, merged by ``min_filter_kernel``). Chunk-outer like ``paint_kernel``: each chunk is loaded
    and boxed once, culled per camera. ``ccol[coff[v] + col]`` / ``crow[roff[v] + row]`` map camera v's
    pixel column / row to its cell column / row (tables: no integer division per point)."""
    n = points.shape[0]
    nchunks = (n + CHUNK - 1) // CHUNK
    nthreads = min(nthreads, max(nchunks, 1))
    for t in prange(nthreads):
        xs = np.empty(CHUNK, np.float32)
        ys = np.empty(CHUNK, np.float32)
        zs = np.empty(CHUNK, np.float32)
        dz = np.empty(CHUNK, np.float32)
        du = np.empty(CHUNK, np.float32)
        dw = np.empty(CHUNK, np.float32)
        ok = np.empty(CHUNK, np.bool_)
        box = np.empty(6, np.float64)
        for ch in range(t, nchunks, nthreads):
            i0 = ch * CHUNK
            m = min(n, i0 + CHUNK) - i0
            _load_chunk(points, i0, m, xs, ys, zs)
            _chunk_box(xs, ys, zs, m, box)
            for v in range(mats.shape[0]):
                if _box_outside(planes, v, box):
                    continue
                _project_chunk(xs, ys, zs, m, mats, v, bounds[v, 0], bounds[v, 1], min_depth, dz, du, dw, ok)
                o, gw, co, ro = zoff[v], zgw[v], coff[v], roff[v]
                for il in range(m):
                    if ok[il]:
                        d = dz[il]
                        cc = ccol[np.uint64(co + np.int64(np.floor(du[il])))]
                        cr = crow[np.uint64(ro + np.int64(np.floor(dw[il])))]
                        j = np.uint64(o + cr * gw + cc)
                        if d < zbuf[t, j]:
                            zbuf[t, j] = d


@nb.njit(cache=True, error_model="numpy")
def min_filter_kernel(zbuf, zoff, zgw, zgh, rx, ry, out):
    """Merge the per-thread buffers (min), then a separable (2 rx + 1) x (2 ry + 1) min filter of every
    camera's z-buffer (edges clamp). Cheap (tens of thousands of cells): not worth a parallel compile."""
    nt = zbuf.shape[0]
    for v in range(zoff.shape[0]):
        o, gw, gh = zoff[v], zgw[v], zgh[v]
        merged = np.empty(gw * gh, np.float32)
        for j in range(gw * gh):
            mn = zbuf[0, o + j]
            for t in range(1, nt):
                mn = min(mn, zbuf[t, o + j])
            merged[j] = mn
        tmp = np.empty(gw * gh, np.float32)
        for r in range(gh):
            for c in range(gw):
                mn = BIG
                for d in range(max(0, c - rx), min(gw, c + rx + 1)):
                    mn = min(mn, merged[r * gw + d])
                tmp[r * gw + c] = mn
        for r in range(gh):
            for c in range(gw):
                mn = BIG
                for d in range(max(0, r - ry), min(gh, r + ry + 1)):
                    mn = min(mn, tmp[d * gw + c])
                out[o + r * gw + c] = mn


@nb.njit(cache=True, error_model="numpy")
def decode_half_kernel(bits):
    """uint16 float16 bit patterns -> float32 with the kernels' decoder (tested against numpy)."""
    out = np.empty(bits.shape[0], np.float32)
    for i in range(bits.shape[0]):
        out[i] = to_f32(bits[i])
    return out


@nb.njit(cache=True, nogil=True, error_model="numpy")
def encode_store_kernel(painted, words):
    """C-contiguous float32 [N, RAW + NS] painted points -> a painted store's records as little-endian 16-bit words.

    ``words`` [N, RAW * 2 + NS] uint16 receives each raw float32 as two words (low first), bit for bit, then
    each score rounded to float16 (nearest even). The inverse of :func:`decode_store_kernel`'s copy; equal to
    numpy's structured-field encode for every non-NaN value (``painting.reference.reference_encode``; a NaN
    score stays a NaN).
    """
    bits = painted.view(np.uint32)
    for i in range(painted.shape[0]):
        for k in range(RAW):
            b = bits[i, k]
            words[i, 2 * k] = np.uint16(b & np.uint32(0xFFFF))
            words[i, 2 * k + 1] = np.uint16(b >> np.uint32(16))
        for k in range(NS):
            words[i, 2 * RAW + k] = _f32_to_half_bits(painted[i, RAW + k])


# numpy's float32 sum of a row of NS values, in numpy's own order (pairwise_sum, numpy/_core/src/umath/
# loops_utils.h.src): under 8 values left to right; 8 to 128 values as eight strided partial sums joined
# as a tree, then the tail left to right. The store's decoder renormalised with ``scores.sum(axis=1)``
# before, and the kernel keeps those sums bit for bit (the detectors read them).
assert NS <= 128, "the pairwise order below holds for rows of at most 128 values"


@nb.njit(inline="always")
def _numpy_row_sum(a):
    n = a.shape[0]
    if n < 8:
        res = np.float32(0.0)
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@nb.njit(cache=True, nogil=True, error_model="numpy")
def decode_store_kernel(words, out_bits, out):
    """A painted store's records -> float32 [N, RAW + NS] points, scores renormalised, in one pass.

    ``words`` [N, RAW * 2 + NS] uint16 is the record array viewed as little-endian 16-bit words: each raw
    float32 is two words (low first), copied bit for bit into ``out_bits`` (uint32); each score is a float16
    widened exactly and divided by the row's sum where that is > 0, into ``out`` (float32). ``out_bits`` and
    ``out`` view one buffer; the kernel writes disjoint columns of it. 10x the numpy decode (structured
    field copies, a float16 cast and a masked divide: 50 against 5 ms per 280k-point sample).
    """
    n = words.shape[0]
    sc = np.empty(NS, np.float32)
    for i in range(n):
        for k in range(RAW):
            out_bits[i, k] = np.uint32(words[i, 2 * k]) | (np.uint32(words[i, 2 * k + 1]) << np.uint32(16))
        for k in range(NS):
            sc[k] = _half_bits_to_f32(words[i, 2 * RAW + k])
        total = _numpy_row_sum(sc)
        if total > 0:
            for k in range(NS):
                out[i, RAW + k] = sc[k] / total
        else:
            for k in range(NS):
                out[i, RAW + k] = sc[k]
