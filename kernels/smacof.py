"""SMACOF Guttman-transform kernels (NVIDIA Warp) and their launchers.

Data: a dense dissimilarity matrix ``D (n, n) float32`` resident on the
device, a configuration ``X (n, 3) float32``, optional dense weights
``W (n, n) float32`` and, for weighted problems, the Moore-Penrose inverse
``V+ (n, n) float32`` of the weight Laplacian (computed once on the host).

One pass of the Guttman kernel (:func:`guttman_pass_kernel`) streams ``D`` (and ``W``) once and, for a
block of rows, computes for every row ``i``

* ``(B(X) X)_i = sum_j w_ij delta_ij / d_ij(X) * (x_i - x_j)`` (terms with
  ``d_ij = 0`` dropped, the convention of de Leeuw; scikit-learn replaces a
  zero distance by 1e-5 instead), scaled by ``1/n`` for unit weights so that
  it *is* the Guttman transform ``V+ B(X) X``;
* the row's stress ``sum_j w_ij (delta_ij - d_ij(X))^2`` and
  ``sum_j w_ij d_ij(X)^2`` of the *input* configuration (Stress-1's
  denominator),

without materialising ``B``.  A small single-block kernel reduces the row
sums into the stress history in float64 and applies Pickup's stopping rule
``stress(k-1) / stress(k) - 1 < rtol`` on the device, so a whole SMACOF run is
a sequence of launches with a host synchronisation only every
``check_every`` passes (the kernels of a finished run return at once).

Memory layout and accuracy
--------------------------
A thread block of ``BLOCK`` threads owns ``ROWS`` consecutive rows (on CUDA
``GUTTMAN_CUDA_ROWS`` rows of ``GUTTMAN_CUDA_BLOCK`` threads); thread
``t`` visits columns ``t, t + BLOCK, ...``: the threads of a block read
consecutive columns of each row (coalesced), and each ``x_j`` loaded into
registers serves every row of the block.  Every thread keeps float32 partial sums, the
block combines them by a tree reduction (``wp.tile_sum``), and the per-row
results are summed over rows in float64.  Measured against float64 numpy
(tests/test_smacof.py): relative error of ``B X`` and of the stress below
``1e-5`` for n up to a few thousand, on every backend.

On the CPU Warp resolves the block to one thread, which then walks the whole
row (same code, ``wp.block_dim() == 1``); Kahan compensation keeps that
single long sum accurate.  On CUDA a thread adds only ``n / BLOCK`` terms
(59 at n = 15,000) before the tree reduction, so the sums are plain float32
there, and the pass is compiled with fast math (``FAST_MATH_ON_CUDA``:
approximate sqrt and division).  Each form of the pass is its own build
(:func:`guttman_pass_kernel`: compensation, fast math, rows a block, columns
a trip and the storage of ``D`` are compile-time constants), so a CUDA build
holds only the accumulators it uses.  The earlier single kernel chose the
compensation at run time, so both sets were compiled in: 204 registers a
thread on an NVIDIA H100, one 256-thread block an SM, too few warps to hide
the memory latency; the default build now has 119-122 (bench/diag_gpu_profile.py
lists them).  Measured, 100 iterations at n = 15,000 on an NVIDIA H100 in one
run (bench/results/gpu_h100_2026-12-13_session5.md): 0.067 s for the default
form (4 rows a block, one column a trip), 0.170 s with precise sqrt and
division, 0.077 s for 2 rows x 2 columns, 0.128 s for 4 rows x 2 columns,
0.140 s for 4 x 4; the earlier kernel took 0.127 s there (session 3), and an
NVIDIA H200 gives the same figures within 2%.  ``D`` may be stored as float16
(scaled by its maximum) on Warp devices: half the bytes a pass, 0.064 s
against 0.067 s.

Non-metric SMACOF
-----------------
:class:`NonmetricOperator` sorts the upper-triangle pairs once on the host
(:class:`SortedPairs`: packed ``uint64`` keys, ``numpy.sort``) and then keeps
every update on the device: per tie group the sum of the current distances
(``_group_distances``), a single-thread pool-adjacent-violators pass with the
Stress-1 normalisation (``_pava``; on host devices, in the pairs form, it also
runs the Guttman pass block by block, so an update is two sweeps over the
pairs), then either the Guttman
transform in pair order with float64 accumulators (``_guttman_groups``,
Warp) or a scatter into an ``n x n`` matrix for the Guttman pass (OpenCL,
which has no float atomics).  The PAVA pass is written branch-light: the
block being built is always stored above the stack and kept by a select,
so the only data-dependent branch left is a genuine pool-back.

Kernels do not allocate or validate; :class:`GuttmanOperator`,
:class:`NonmetricOperator` and :func:`isotonic_regression` do.
"""

from __future__ import annotations

import functools
import types

import numpy as np

from .dense import _kahan_add  # compensated summation, generic over the accumulator type
from .device import Device, opencl_context, opencl_has_fp64, opencl_program, resolve_device, warp

wp = warp()
# no gradients are taken through these kernels: skip generating adjoints (halves compile time)
wp.set_module_options({"enable_backward": False})

__all__ = [
    "BLOCK",
    "ISOTONIC_DEFAULT",
    "ROWS",
    "GuttmanOperator",
    "NonmetricOperator",
    "SortedPairs",
    "guttman_step",
    "isotonic_regression",
]

#: threads per block on CUDA (and work-items per work-group in OpenCL)
BLOCK = 256
#: rows of the matrix handled by one block (each x_j read once serves ROWS rows)
ROWS = wp.constant(4)

_vec20 = wp.types.vector(length=20, dtype=wp.float32)


@functools.lru_cache(maxsize=None)
def guttman_pass_kernel(rows: int = 4, unroll: int = 1, compensated: bool = True, fast_math: bool = False,
                        half: bool = False, max_registers: int | None = None):
    """The Guttman pass for one set of compile-time choices (built on first use, then cached).

    Parameters
    ----------
    rows : int
        Rows of the matrix a thread block owns: each ``x_j`` loaded serves
        ``rows`` rows, at ``5 rows`` float32 accumulators a thread.
    unroll : int
        Columns a thread visits per loop trip (their loads are issued
        together: more memory requests in flight per thread).
    compensated : bool
        Kahan-compensated thread sums (the CPU, where one thread walks a
        whole row) or plain float32 (a GPU thread adds only ``n / BLOCK``
        terms before the tree reduction).
    fast_math : bool
        Approximate sqrt and division (CUDA only: on the CPU fast math
        would let the compiler reassociate away the compensation).
    half : bool
        ``D`` stored as float16 (holding ``D / dscale``) instead of float32.
    max_registers : int, optional
        A register cap (``__maxnreg__``) for the CUDA build.

    Every choice is a compile-time constant (``wp.static``), so a build
    carries only the code and the accumulators it uses: the earlier single
    kernel decided compensation at run time with both sets of accumulators
    compiled in (204 registers a thread on an NVIDIA H100, one 256-thread
    block an SM).
    """
    R, U = int(rows), int(unroll)
    if R < 1 or U < 1:
        raise ValueError(f"rows and unroll must be >= 1, got {rows}, {unroll}")
    acc_t = wp.types.vector(length=5 * R, dtype=wp.float32)
    pos_t = wp.types.vector(length=3 * R, dtype=wp.float32)
    idx_t = wp.types.vector(length=R, dtype=wp.int32)
    d_t = wp.float16 if half else wp.float32

    # this module's annotations are strings (``from __future__ import annotations``), which Warp
    # evaluates in the module's globals: the closure's types are set as real annotations below
    def terms(D, dscale, W, weighted, rid, xs, xj, j):
        # the pair terms of column j for the block's rows; row r at [5r, 5r+5):
        # (BX)_x, (BX)_y, (BX)_z, stress, sum d^2
        v = acc_t()
        for r in range(wp.static(R)):
            ir = rid[r]
            # D is float32, or float16 holding D / dscale (half the bytes streamed)
            delta = dscale * float(D[ir, j])
            w = float(1.0)
            if weighted != 0:
                w = W[ir, j]
            dv = wp.vec3(xs[3 * r + 0], xs[3 * r + 1], xs[3 * r + 2]) - xj
            d = wp.length(dv)
            ratio = float(0.0)
            if d > 0.0:
                ratio = w * delta / d
            e = delta - d
            v[5 * r + 0] = ratio * dv[0]
            v[5 * r + 1] = ratio * dv[1]
            v[5 * r + 2] = ratio * dv[2]
            v[5 * r + 3] = w * e * e
            v[5 * r + 4] = w * d * d
        return v

    terms.__annotations__ = {"D": wp.array2d(dtype=d_t), "dscale": float, "W": wp.array2d(dtype=wp.float32),
                             "weighted": int, "rid": idx_t, "xs": pos_t, "xj": wp.vec3, "j": int}
    terms = wp.func(terms)

    def accumulate(s, c, v):
        # a thread's running sums: Kahan-compensated (c carries the lost low-order bits) or plain
        if wp.static(compensated):
            return _kahan_add(s, c, v)
        return s + v, c

    accumulate.__annotations__ = {"s": acc_t, "c": acc_t, "v": acc_t}
    accumulate = wp.func(accumulate)

    def guttman_pass(D, dscale, W, weighted, X_in, scale, state, X_out, rowstat):
        blk, lane = wp.tid()
        if state[0] >= 0:
            # the run has converged: leave both buffers as they are
            return
        n = D.shape[1]
        stride = wp.block_dim()
        i0 = blk * wp.static(R)
        # the rows of this block (clamped; rows past n are computed and discarded)
        rid = idx_t()
        xs = pos_t()
        for r in range(wp.static(R)):
            ir = wp.min(i0 + r, n - 1)
            rid[r] = ir
            xr = X_in[ir]
            xs[3 * r + 0] = xr[0]
            xs[3 * r + 1] = xr[1]
            xs[3 * r + 2] = xr[2]
        s = acc_t()
        c = acc_t()
        j = lane
        # full trips of U columns (straight-line code: their loads go out together), then the rest
        while j + wp.static(U - 1) * stride < n:
            for u in range(wp.static(U)):
                ju = j + u * stride
                s, c = accumulate(s, c, terms(D, dscale, W, weighted, rid, xs, X_in[ju], ju))
            j += wp.static(U) * stride
        while j < n:
            s, c = accumulate(s, c, terms(D, dscale, W, weighted, rid, xs, X_in[j], j))
            j += stride
        if wp.static(compensated):
            s = s - c
        total = wp.tile_sum(wp.tile(s, preserve_type=True))
        if lane == 0:
            tv = wp.tile_extract(total, 0)
            for r in range(wp.static(R)):
                i = i0 + r
                if i < n:
                    X_out[i] = scale * wp.vec3(tv[5 * r + 0], tv[5 * r + 1], tv[5 * r + 2])
                    rowstat[i, 0] = tv[5 * r + 3]
                    rowstat[i, 1] = tv[5 * r + 4]

    guttman_pass.__annotations__ = {
        "D": wp.array2d(dtype=d_t), "dscale": float, "W": wp.array2d(dtype=wp.float32), "weighted": int,
        "X_in": wp.array(dtype=wp.vec3), "scale": float, "state": wp.array(dtype=wp.int32),
        "X_out": wp.array(dtype=wp.vec3), "rowstat": wp.array2d(dtype=wp.float32)}
    opts = {"module": "unique", "module_options": {"fast_math": bool(fast_math)}}
    if max_registers is not None:
        opts["cuda_max_registers"] = int(max_registers)
    return wp.kernel(guttman_pass, **opts)


#: use the fast-math pass on CUDA (set False to run the precise one there; 2.5x slower, H100)
FAST_MATH_ON_CUDA = True
#: register cap of the CUDA pass: None (the compiler's choice)
GUTTMAN_MAX_REGISTERS = None
#: rows a block owns, columns a thread visits per trip and threads a block, for the CUDA pass:
#: 4 / 1 / 256 was the fastest measured (NVIDIA H100, 100 iterations at n = 15k: 0.067 s; 2 rows
#: x 2 columns 0.077 s, 4 x 2 0.128 s, 4 x 4 0.140 s; the H200 within 2%);
#: bench_smacof.py --large --pass-variants times others
GUTTMAN_CUDA_ROWS = 4
GUTTMAN_CUDA_UNROLL = 1
GUTTMAN_CUDA_BLOCK = BLOCK


def _guttman_launch_config(gpu: bool, half: bool):
    """(kernel, rows, threads a block) of the Guttman pass on this device kind (the module flags)."""
    if not gpu:
        return guttman_pass_kernel(int(ROWS), 1, True, False, half), int(ROWS), BLOCK
    k = guttman_pass_kernel(GUTTMAN_CUDA_ROWS, GUTTMAN_CUDA_UNROLL, False, FAST_MATH_ON_CUDA, half,
                            GUTTMAN_MAX_REGISTERS)
    return k, GUTTMAN_CUDA_ROWS, GUTTMAN_CUDA_BLOCK


@wp.kernel
def _matvec3_rows(
    A: wp.array2d(dtype=wp.float32),
    Y: wp.array(dtype=wp.vec3),
    state: wp.array(dtype=wp.int32),
    X_out: wp.array(dtype=wp.vec3),
):
    # X_out = A @ Y for a dense (n, n) A: the V+ product of weighted SMACOF
    blk, lane = wp.tid()
    if state[0] >= 0:
        return
    n = A.shape[1]
    stride = wp.block_dim()
    i0 = blk * ROWS
    r0 = wp.min(i0 + 0, n - 1)
    r1 = wp.min(i0 + 1, n - 1)
    r2 = wp.min(i0 + 2, n - 1)
    r3 = wp.min(i0 + 3, n - 1)
    s = _vec20()
    c = _vec20()
    j = lane
    while j < n:
        yj = Y[j]
        v = _vec20()
        for r in range(ROWS):
            ir = r0
            if r == 1:
                ir = r1
            elif r == 2:
                ir = r2
            elif r == 3:
                ir = r3
            a = A[ir, j]
            v[5 * r + 0] = a * yj[0]
            v[5 * r + 1] = a * yj[1]
            v[5 * r + 2] = a * yj[2]
        s, c = _kahan_add(s, c, v)
        j += stride
    total = wp.tile_sum(wp.tile(s - c, preserve_type=True))
    if lane == 0:
        tv = wp.tile_extract(total, 0)
        for r in range(ROWS):
            i = i0 + r
            if i < n:
                X_out[i] = wp.vec3(tv[5 * r + 0], tv[5 * r + 1], tv[5 * r + 2])


@wp.func
def _criterion(history: wp.array2d(dtype=wp.float64), k: int, stress1: int):
    # raw stress (metric MDS) or Stress-1 = sqrt(stress / sum d^2) (non-metric MDS)
    s = history[k, 0]
    if stress1 != 0:
        q = history[k, 1]
        if q > wp.float64(0.0):
            s = wp.sqrt(s / q)
        else:
            s = wp.float64(0.0)
    return s


@wp.func
def _stopping_rule(history: wp.array2d(dtype=wp.float64), it: int, max_iter: int, rtol: float, stress1: int,
                   state: wp.array(dtype=wp.int32)):
    # Pickup's rule on iterate it: stop when crit(it-1) / crit(it) - 1 < rtol, crit(it) = 0 or it = max_iter
    done = it >= max_iter
    if it >= 1:
        prev = _criterion(history, it - 1, stress1)
        cur = _criterion(history, it, stress1)
        if cur <= wp.float64(0.0):
            done = True
        elif prev / cur - wp.float64(1.0) < wp.float64(rtol):
            done = True
    if done:
        state[0] = it


@wp.kernel
def _reduce_stress(
    rowstat: wp.array2d(dtype=wp.float32),
    it: int,
    max_iter: int,
    rtol: float,
    stress1: int,
    history: wp.array2d(dtype=wp.float64),
    state: wp.array(dtype=wp.int32),
):
    # one block: history[it] = (raw stress, sum_{i<j} w d^2) of pass it's input, then the stopping rule
    _blk, lane = wp.tid()
    if state[0] >= 0:
        return
    n = rowstat.shape[0]
    stride = wp.block_dim()
    acc = wp.vec2d()
    i = lane
    while i < n:
        acc += wp.vec2d(wp.float64(rowstat[i, 0]), wp.float64(rowstat[i, 1]))
        i += stride
    total = wp.tile_sum(wp.tile(acc, preserve_type=True))
    if lane == 0:
        # rows count every pair twice
        tv = wp.tile_extract(total, 0) * wp.float64(0.5)
        history[it, 0] = tv[0]
        history[it, 1] = tv[1]
        _stopping_rule(history, it, max_iter, rtol, stress1, state)



# ----------------------------------------------------------------------------- non-metric kernels
#
# The non-metric data: the m upper-triangle pairs, sorted once by
# dissimilarity, each stored as ``ij = i << 16 | j`` (uint32, i < j < 65536:
# decoding needs no integer division); runs of equal dissimilarities ("tie
# groups", which share one disparity) are given by ``starts (G + 1) int32``:
# group g holds pairs starts[g] .. starts[g + 1] - 1.  ``grouped = 0`` means
# every pair is its own group (starts is not read).  Groups below ``g_first``
# are the pairs with a zero dissimilarity (missing values): their disparity
# stays 0 and the isotonic regression does not see them.  Kernels that walk
# groups take ``n_threads`` and stride by it: one thread on the CPU (where
# Warp runs a launch on one thread anyway and per-thread overhead would
# dominate), many on a GPU (consecutive threads, consecutive groups).


@wp.func
def _group_range(starts: wp.array(dtype=wp.int32), grouped: int, g: int):
    if grouped != 0:
        return starts[g], starts[g + 1]
    return g, g + 1


@wp.func
def _pair_ij(pk: wp.uint32):
    return int(pk >> wp.uint32(16)), int(pk & wp.uint32(0xFFFF))


@wp.func
def _group_dsum(ij: wp.array(dtype=wp.uint32), lo: int, hi: int, X: wp.array(dtype=wp.vec3)):
    # sum of d_ij(X) over pairs lo .. hi-1
    i, j = _pair_ij(ij[lo])
    s = wp.length(X[i] - X[j])
    p = lo + 1
    while p < hi:
        i2, j2 = _pair_ij(ij[p])
        s += wp.length(X[i2] - X[j2])
        p += 1
    return s


@wp.func
def _guttman_group(ij: wp.array(dtype=wp.uint32), lo: int, hi: int, X: wp.array(dtype=wp.vec3), v: float,
                   acc: wp.array(dtype=wp.vec3d)):
    # pairs lo .. hi-1 with disparity v: add v / d_ij (x_i - x_j) to row i, its negative to row j
    # (float64 accumulators; atomics on a GPU, plain adds on the CPU); return their stress terms
    e = wp.float64(0.0)
    q = wp.float64(0.0)
    for p in range(lo, hi):
        i, j = _pair_ij(ij[p])
        dv = X[i] - X[j]
        d = wp.length(dv)
        if d > 0.0:
            c = wp.vec3d(dv * (v / d))
            wp.atomic_add(acc, i, c)
            wp.atomic_sub(acc, j, c)
        diff = wp.float64(v - d)
        e += diff * diff
        q += wp.float64(d) * wp.float64(d)
    return e, q


@wp.kernel
def _group_distances(
    ij: wp.array(dtype=wp.uint32),
    starts: wp.array(dtype=wp.int32),
    grouped: int,
    g_first: int,
    n_threads: int,
    X: wp.array(dtype=wp.vec3),
    state: wp.array(dtype=wp.int32),
    gsum: wp.array(dtype=wp.float32),
):
    # gsum[g] = sum over the pairs of group g of d_ij(X)
    g = wp.tid()
    if state[0] >= 0:
        return
    G = gsum.shape[0]
    while g < G:
        if g >= g_first:
            lo, hi = _group_range(starts, grouped, g)
            gsum[g] = _group_dsum(ij, lo, hi, X)
        g += n_threads


@wp.kernel
def _group_sums(
    y: wp.array(dtype=wp.float32),
    w: wp.array(dtype=wp.float32),
    weighted: int,
    starts: wp.array(dtype=wp.int32),
    grouped: int,
    gsum: wp.array(dtype=wp.float32),
    gw: wp.array(dtype=wp.float32),
):
    # gsum[g] = sum w_p y_p and gw[g] = sum w_p over group g (the standalone isotonic regression)
    g = wp.tid()
    lo, hi = _group_range(starts, grouped, g)
    s = float(0.0)
    sw = float(0.0)
    for p in range(lo, hi):
        wv = float(1.0)
        if weighted != 0:
            wv = w[p]
        s += wv * y[p]
        sw += wv
    gsum[g] = s
    gw[g] = sw


@wp.func
def _group_weight(gw: wp.array(dtype=wp.float32), weighted: int, lo: int, hi: int, g: int):
    # a group's weight: the given one, else its number of pairs
    if weighted != 0:
        return wp.float64(gw[g])
    return wp.float64(hi - lo)


@wp.func
def _group_point(gsum: wp.array(dtype=wp.float32), gw: wp.array(dtype=wp.float32), weighted: int,
                 starts: wp.array(dtype=wp.int32), grouped: int, g: int):
    # group g as a PAVA point: (weighted sum, weight)
    lo, hi = _group_range(starts, grouped, g)
    return wp.float64(gsum[g]), _group_weight(gw, weighted, lo, hi, g)


@wp.kernel
def _pava(
    gsum: wp.array(dtype=wp.float32),
    gw: wp.array(dtype=wp.float32),
    weighted: int,
    starts: wp.array(dtype=wp.int32),
    grouped: int,
    g_first: int,
    target_ss: float,
    ij: wp.array(dtype=wp.uint32),
    X: wp.array(dtype=wp.vec3),
    mode: int,
    state: wp.array(dtype=wp.int32),
    blk: wp.array(dtype=wp.vec3d),
    info: wp.array(dtype=wp.float64),
    gfit: wp.array(dtype=wp.float32),
    acc: wp.array(dtype=wp.vec3d),
    stats: wp.array(dtype=wp.float64),
):
    # Pool-adjacent-violators on the groups g_first .. G-1 (one thread; launch with dim 1).
    # Group g enters as the point (gsum[g] / weight, weight).  Finished blocks sit on a stack
    # (blk[t] = (weighted sum, weight, one past the block's last group) in float64: one 24-byte
    # record a block, so that a push touches one cache line); the block being built stays in
    # registers.  The fit is non-decreasing in group order.
    # mode 0: only the blocks and info = (number of blocks, scale) (GPUs: _pava_expand follows);
    # mode 1: also write gfit; mode 2: instead run the Guttman pass over the pairs block by block
    # into acc / stats (the CPU pairs form: no gfit round trip).
    if state[0] >= 0:
        return
    G = gfit.shape[0]
    top = int(-1)
    cs = wp.float64(0.0)
    cw = wp.float64(0.0)
    if G > g_first:
        cs, cw = _group_point(gsum, gw, weighted, starts, grouped, g_first)
    g = int(g_first) + 1
    while g < G:
        s, ws = _group_point(gsum, gw, weighted, starts, grouped, g)
        # Branch-light PAVA: the current block is always written to the slot above the stack and
        # kept (top + 1) only when the new point lies above its mean; otherwise the point is pooled
        # into it.  The pool-back loop then usually exits at once in both cases (its first test is
        # `push` itself after a push), so the one data-dependent branch left is a real pool-back.
        push = cs * ws < s * cw
        blk[top + 1] = wp.vec3d(cs, cw, wp.float64(g))
        top = wp.where(push, top + 1, top)
        cs = wp.where(push, s, cs + s)
        cw = wp.where(push, ws, cw + ws)
        while top >= 0:
            bt = blk[top]
            if bt[0] * cw < cs * bt[1]:
                break
            cs += bt[0]
            cw += bt[1]
            top -= 1
        g += 1
    if G > g_first:
        top += 1
        blk[top] = wp.vec3d(cs, cw, wp.float64(G))
    # normalisation: scale so that the sum over pairs of dhat^2 is target_ss (0: no scaling)
    ss = wp.float64(0.0)
    prev = int(g_first)
    for b in range(top + 1):
        rec = blk[b]
        v = rec[0] / rec[1]
        e = int(rec[2])
        lo0, _hi0 = _group_range(starts, grouped, prev)
        _lo1, hi1 = _group_range(starts, grouped, e - 1)
        ss += wp.float64(hi1 - lo0) * v * v
        prev = e
    scale = wp.float64(1.0)
    if target_ss > 0.0 and ss > wp.float64(0.0):
        scale = wp.sqrt(wp.float64(target_ss) / ss)
    info[0] = wp.float64(top + 1)
    info[1] = scale
    if mode != 0:
        q = int(g_first)
        se = wp.float64(0.0)
        sq = wp.float64(0.0)
        if mode == 2 and g_first > 0:
            # the missing pairs: disparity 0, no Guttman term, but d^2 in both stress sums (scikit-learn)
            _lm, hm = _group_range(starts, grouped, g_first - 1)
            de0, dq0 = _guttman_group(ij, 0, hm, X, float(0.0), acc)
            se += de0
            sq += dq0
        for b in range(top + 1):
            rec2 = blk[b]
            vf = wp.float32(scale * rec2[0] / rec2[1])
            e2 = int(rec2[2])
            if mode == 1:
                while q < e2:
                    gfit[q] = vf
                    q += 1
            else:
                lo2, _h2 = _group_range(starts, grouped, q)
                _l3, hi3 = _group_range(starts, grouped, e2 - 1)
                de, dq = _guttman_group(ij, lo2, hi3, X, vf, acc)
                se += de
                sq += dq
                q = e2
        if mode == 2:
            stats[0] += se
            stats[1] += sq


@wp.kernel
def _pava_expand(
    blk: wp.array(dtype=wp.vec3d),
    info: wp.array(dtype=wp.float64),
    g_first: int,
    state: wp.array(dtype=wp.int32),
    gfit: wp.array(dtype=wp.float32),
):
    # gfit[g] = scaled mean of the block holding g (one thread a group, binary search on block ends)
    g = wp.tid()
    if state[0] >= 0 or g < g_first:
        return
    nb = int(info[0])
    lo = int(0)
    hi = nb - 1
    while lo < hi:
        mid = (lo + hi) / 2
        if int(blk[mid][2]) <= g:
            lo = mid + 1
        else:
            hi = mid
    rec = blk[lo]
    gfit[g] = wp.float32(info[1] * rec[0] / rec[1])


@wp.kernel
def _ungroup(
    starts: wp.array(dtype=wp.int32),
    grouped: int,
    gfit: wp.array(dtype=wp.float32),
    out: wp.array(dtype=wp.float32),
):
    # out[p] = gfit[group of p]
    g = wp.tid()
    lo, hi = _group_range(starts, grouped, g)
    v = gfit[g]
    for p in range(lo, hi):
        out[p] = v


@wp.kernel
def _scatter_groups(
    ij: wp.array(dtype=wp.uint32),
    starts: wp.array(dtype=wp.int32),
    grouped: int,
    n: int,
    n_threads: int,
    gfit: wp.array(dtype=wp.float32),
    state: wp.array(dtype=wp.int32),
    M: wp.array(dtype=wp.float32),
):
    # M[i, j] = M[j, i] = gfit[group of (i, j)] in the flat (n * n) dissimilarity matrix
    g = wp.tid()
    if state[0] >= 0:
        return
    G = gfit.shape[0]
    while g < G:
        lo, hi = _group_range(starts, grouped, g)
        v = gfit[g]
        for p in range(lo, hi):
            i, j = _pair_ij(ij[p])
            M[i * n + j] = v
            M[j * n + i] = v
        g += n_threads


@wp.kernel
def _guttman_groups(
    ij: wp.array(dtype=wp.uint32),
    starts: wp.array(dtype=wp.int32),
    grouped: int,
    n_threads: int,
    X: wp.array(dtype=wp.vec3),
    gfit: wp.array(dtype=wp.float32),
    state: wp.array(dtype=wp.int32),
    acc: wp.array(dtype=wp.vec3d),
    stats: wp.array(dtype=wp.float64),
):
    # B(X) X in pair order (see _guttman_group) and the stress sums; thread t visits groups
    # t, t + n_threads, ...; the block's stress partials are combined by a tile reduction
    blk, lane = wp.tid()
    if state[0] >= 0:
        return
    G = gfit.shape[0]
    g = blk * wp.block_dim() + lane
    e = wp.float64(0.0)
    q = wp.float64(0.0)
    while g < G:
        lo, hi = _group_range(starts, grouped, g)
        de, dq = _guttman_group(ij, lo, hi, X, gfit[g], acc)
        e += de
        q += dq
        g += n_threads
    total = wp.tile_sum(wp.tile(wp.vec2d(e, q), preserve_type=True))
    if lane == 0:
        tv = wp.tile_extract(total, 0)
        wp.atomic_add(stats, 0, tv[0])
        wp.atomic_add(stats, 1, tv[1])


@wp.kernel
def _finish_update(
    acc: wp.array(dtype=wp.vec3d),
    scale: float,
    state: wp.array(dtype=wp.int32),
    X_out: wp.array(dtype=wp.vec3),
):
    # X_out = scale * B(X) X, and clear the accumulator for the next pass
    i = wp.tid()
    if state[0] >= 0:
        return
    X_out[i] = wp.vec3(acc[i] * wp.float64(scale))
    acc[i] = wp.vec3d()


@wp.kernel
def _record_stress(
    stats: wp.array(dtype=wp.float64),
    it: int,
    max_iter: int,
    rtol: float,
    stress1: int,
    history: wp.array2d(dtype=wp.float64),
    state: wp.array(dtype=wp.int32),
):
    # one thread: history[it] = (raw stress, sum d^2) of pass it's input, clear the sums, stopping rule
    if state[0] >= 0:
        return
    history[it, 0] = stats[0]
    history[it, 1] = stats[1]
    stats[0] = wp.float64(0.0)
    stats[1] = wp.float64(0.0)
    _stopping_rule(history, it, max_iter, rtol, stress1, state)


# ----------------------------------------------------------------------------- launchers


def _check_square(name, A, n=None):
    A = np.asarray(A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"{name} must be a square (n, n) matrix, got shape {A.shape}")
    if n is not None and A.shape[0] != n:
        raise ValueError(f"{name} must be ({n}, {n}), got shape {A.shape}")
    if A.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be real, got dtype {A.dtype}")
    A32 = np.ascontiguousarray(A, dtype=np.float32)
    if not np.all(np.isfinite(A32)):
        raise ValueError(f"{name} contains NaN/inf (or values beyond float32 range)")
    return A32


def _check_config(X, n):
    X = np.asarray(X)
    if X.ndim != 2 or X.shape != (n, 3):
        raise ValueError(f"configuration X must be ({n}, 3), got shape {X.shape}")
    X32 = np.ascontiguousarray(X, dtype=np.float32)
    if not np.all(np.isfinite(X32)):
        raise ValueError("configuration X contains NaN/inf")
    return X32


class _WarpImpl:
    def __init__(self, dev: Device, n: int):
        self.d = dev.warp_name
        self.n = n
        self.nblk = (n + ROWS - 1) // ROWS

    def matrix(self, A32):
        return wp.array(A32, dtype=wp.float32, device=self.d)

    def empty_matrix(self):
        return wp.zeros((self.n, self.n), dtype=wp.float32, device=self.d)

    def config(self, X32=None):
        if X32 is None:
            return wp.zeros(self.n, dtype=wp.vec3, device=self.d)
        return wp.array(X32, dtype=wp.vec3, device=self.d)

    def scratch(self, n_hist):
        self.rowstat = wp.zeros((self.n, 2), dtype=wp.float32, device=self.d)
        self.history = wp.zeros((n_hist, 2), dtype=wp.float64, device=self.d)
        self.state = wp.array(np.array([-1], np.int32), dtype=wp.int32, device=self.d)
        self.dummy_w = wp.zeros((1, 1), dtype=wp.float32, device=self.d)

    def reset_state(self):
        self.state.fill_(-1)

    def step(self, D, W, X_in, scale, X_out, dscale=1.0):
        kern, rows, threads = _guttman_launch_config(self.d.startswith("cuda"), D.dtype == wp.float16)
        wp.launch_tiled(
            kern,
            dim=[(self.n + rows - 1) // rows],
            inputs=[D, float(dscale), W if W is not None else self.dummy_w, int(W is not None), X_in, float(scale),
                    self.state, X_out, self.rowstat],
            block_dim=threads,
            device=self.d,
        )

    def matvec(self, A, Y, X_out):
        wp.launch_tiled(_matvec3_rows, dim=[self.nblk], inputs=[A, Y, self.state, X_out],
                        block_dim=BLOCK, device=self.d)

    def reduce(self, it, max_iter, rtol, stress1=False):
        wp.launch_tiled(_reduce_stress, dim=[1],
                        inputs=[self.rowstat, int(it), int(max_iter), float(rtol), int(stress1), self.history,
                                self.state],
                        block_dim=BLOCK, device=self.d)

    def read_state(self) -> int:
        return int(self.state.numpy()[0])

    def read_history(self, m):
        return self.history.numpy()[:m].copy()

    def read_config(self, X):
        return X.numpy().astype(np.float64)

    # ----------------------------------------------------------------- non-metric (sorted pairs)

    def _threads(self, G):
        # group-walking kernels: one thread on the CPU, one a group (capped) on a GPU
        return 1 if self.d == "cpu" else max(1, min(int(G), 1 << 20))

    def nm_setup(self, pairs: "SortedPairs"):
        d = self.d
        G = pairs.n_groups
        self.nm = pairs
        self.ij = wp.array(pairs.ij, dtype=wp.uint32, device=d)
        self.starts = self.i32(pairs.starts if pairs.starts is not None else np.zeros(1, np.int32))
        self.gsum = wp.zeros(G, dtype=wp.float32, device=d)
        self.gfit = wp.zeros(G, dtype=wp.float32, device=d)
        self.gfit0 = self.f32(pairs.initial_disparities())
        self.nm_scratch(G)
        self.acc = wp.zeros(self.n, dtype=wp.vec3d, device=d)
        self.stats = wp.zeros(2, dtype=wp.float64, device=d)
        blocks = (G + BLOCK - 1) // BLOCK
        self.nm_blocks = 1 if d == "cpu" else max(1, min(blocks, 4096))

    def nm_scratch(self, G):
        d = self.d
        self.blk = wp.zeros(G, dtype=wp.vec3d, device=d)
        self.info = wp.zeros(2, dtype=wp.float64, device=d)
        self.dummy_f = wp.zeros(1, dtype=wp.float32, device=d)
        self.dummy_u = wp.zeros(1, dtype=wp.uint32, device=d)
        self.dummy_x = wp.zeros(1, dtype=wp.vec3, device=d)
        self.dummy_acc = wp.zeros(1, dtype=wp.vec3d, device=d)
        self.dummy_stats = wp.zeros(2, dtype=wp.float64, device=d)

    def _grp(self):
        return self.starts, int(self.nm.starts is not None)

    def nm_gather(self, X):
        st, grouped = self._grp()
        G = self.nm.n_groups
        wp.launch(_group_distances, dim=self._threads(G),
                  inputs=[self.ij, st, grouped, self.nm.g_first, self._threads(G), X, self.state, self.gsum],
                  device=self.d)

    def nm_pava(self, target_ss, *, X=None, mode=1, gsum=None, gw=None, gfit=None):
        """PAVA over the group sums (mode 0: blocks only + parallel expansion; 1: write gfit; 2: Guttman, needs X)."""
        st, grouped = self._grp()
        gsum = self.gsum if gsum is None else gsum
        gfit = self.gfit if gfit is None else gfit
        uses_x = X is not None
        wp.launch(_pava, dim=1,
                  inputs=[gsum, self.dummy_f if gw is None else gw, int(gw is not None), st, grouped,
                          self.nm.g_first, float(target_ss), self.ij if uses_x else self.dummy_u,
                          X if uses_x else self.dummy_x, int(mode), self.state, self.blk,
                          self.info, gfit, self.acc if mode == 2 else self.dummy_acc,
                          self.stats if mode == 2 else self.dummy_stats],
                  device=self.d)
        if mode == 0:
            wp.launch(_pava_expand, dim=self.nm.n_groups,
                      inputs=[self.blk, self.info, self.nm.g_first, self.state, gfit],
                      device=self.d)

    def nm_reset_pairs(self):
        self.acc.zero_()
        self.stats.zero_()

    def nm_guttman(self, X_in, gfit):
        st, grouped = self._grp()
        threads = self.nm_blocks * (1 if self.d == "cpu" else BLOCK)
        wp.launch_tiled(_guttman_groups, dim=[self.nm_blocks],
                        inputs=[self.ij, st, grouped, threads, X_in, gfit, self.state, self.acc, self.stats],
                        block_dim=BLOCK, device=self.d)

    def nm_finish(self, X_out, it, max_iter, rtol):
        wp.launch(_finish_update, dim=self.n, inputs=[self.acc, 1.0 / self.n, self.state, X_out], device=self.d)
        wp.launch(_record_stress, dim=1,
                  inputs=[self.stats, int(it), int(max_iter), float(rtol), 1, self.history, self.state],
                  device=self.d)

    def nm_scatter(self, gfit, M):
        st, grouped = self._grp()
        G = self.nm.n_groups
        wp.launch(_scatter_groups, dim=self._threads(G),
                  inputs=[self.ij, st, grouped, self.n, self._threads(G), gfit, self.state, M.flatten()],
                  device=self.d)

    def f32(self, a):
        return wp.array(np.ascontiguousarray(a, np.float32), dtype=wp.float32, device=self.d)

    def i32(self, a):
        return wp.array(np.ascontiguousarray(a, np.int32), dtype=wp.int32, device=self.d)

    def empty_f32(self, m):
        return wp.zeros(max(int(m), 1), dtype=wp.float32, device=self.d)

    def group_sums(self, y, w, starts, grouped, G, gsum, gw):
        wp.launch(_group_sums, dim=G, inputs=[y, self.dummy_f if w is None else w, int(w is not None), starts,
                                              grouped, gsum, gw], device=self.d)

    def ungroup(self, starts, grouped, G, gfit, out):
        wp.launch(_ungroup, dim=G, inputs=[starts, grouped, gfit, out], device=self.d)

    def assign_f32(self, dst, host):
        dst.assign(wp.array(np.ascontiguousarray(host, np.float32), dtype=wp.float32, device="cpu"))

    def copy(self, dst, src):
        wp.copy(dst, src)

    def host_f32(self, a):
        return a.numpy()

    def sync(self):
        wp.synchronize_device(self.d)


@functools.lru_cache(maxsize=None)
def _cl_kernels(index: int, fp64: bool) -> dict:
    # one Kernel object per name and device: pyopencl makes a new one on every attribute access
    import pyopencl as cl

    prg = opencl_program(index, "smacof.cl", ROWS=int(ROWS), ACC_FP64=int(fp64))
    names = ("guttman_rows", "matvec3_rows", "reduce_stress", "group_distances", "group_sums", "pava",
             "pava_expand", "ungroup", "scatter_groups")
    return {name: cl.Kernel(prg, name) for name in names}


class _OpenCLImpl:
    def __init__(self, dev: Device, n: int):
        import pyopencl as cl

        self.cl = cl
        self.ctx, self.queue, self.dev = opencl_context(dev.index)
        self.fp64 = opencl_has_fp64(dev.index)
        self.n = n
        self.nblk = (n + ROWS - 1) // ROWS
        # PoCL and GPUs both accept 64..256; stay within the device's limit
        # (the tree reductions need a power of two)
        self.wg = 1 << (int(min(BLOCK, self.dev.max_work_group_size)).bit_length() - 1)
        self._k = _cl_kernels(dev.index, self.fp64)

    def _buf(self, host=None, nbytes=None):
        mf = self.cl.mem_flags
        if host is not None:
            return self.cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(host))
        return self.cl.Buffer(self.ctx, mf.READ_WRITE, size=max(int(nbytes), 4))

    def matrix(self, A32):
        return self._buf(A32)

    def empty_matrix(self):
        return self._buf(np.zeros((self.n, self.n), np.float32))

    def config(self, X32=None):
        if X32 is None:
            return self._buf(nbytes=self.n * 12)
        return self._buf(X32)

    def scratch(self, n_hist):
        self.rowstat = self._buf(nbytes=self.n * 8)
        acc = np.float64 if self.fp64 else np.float32
        self.acc_dtype = acc
        self.history = self._buf(np.zeros((n_hist, 2), acc))
        self.state = self._buf(np.array([-1], np.int32))
        self.dummy_w = self._buf(np.zeros(1, np.float32))

    def reset_state(self):
        self.cl.enqueue_copy(self.queue, self.state, np.array([-1], np.int32))

    def step(self, D, W, X_in, scale, X_out, dscale=1.0):
        self._k["guttman_rows"](
            self.queue, (self.nblk * self.wg,), (self.wg,),
            D, W if W is not None else self.dummy_w, np.int32(W is not None), np.int32(self.n),
            X_in, np.float32(scale), self.state, X_out, self.rowstat,
        )

    def matvec(self, A, Y, X_out):
        self._k["matvec3_rows"](self.queue, (self.nblk * self.wg,), (self.wg,),
                                A, Y, np.int32(self.n), self.state, X_out)

    def reduce(self, it, max_iter, rtol, stress1=False):
        self._k["reduce_stress"](self.queue, (self.wg,), (self.wg,), self.rowstat, np.int32(self.n),
                                 np.int32(it), np.int32(max_iter), self.acc_dtype(rtol), np.int32(stress1),
                                 self.history, self.state)

    def read_state(self) -> int:
        out = np.empty(1, np.int32)
        self.cl.enqueue_copy(self.queue, out, self.state)
        return int(out[0])

    def read_history(self, m):
        out = np.empty((max(m, 1), 2), self.acc_dtype)
        self.cl.enqueue_copy(self.queue, out, self.history)  # copies the buffer's head
        return out[:m].astype(np.float64)

    def read_config(self, X):
        out = np.empty((self.n, 3), np.float32)
        self.cl.enqueue_copy(self.queue, out, X)
        return out.astype(np.float64)

    # ----------------------------------------------------------------- non-metric (sorted pairs)

    def _threads(self, G):
        # PoCL spreads work-items over the cores: parallel launches on CPU devices too
        return max(1, min(int(G), 1 << 20))

    def nm_setup(self, pairs: "SortedPairs"):
        G = pairs.n_groups
        self.nm = pairs
        self.ij = self._buf(pairs.ij)
        self.starts = self._buf(pairs.starts if pairs.starts is not None else np.zeros(1, np.int32))
        self.gsum = self._buf(nbytes=4 * G)
        self.gfit = self._buf(np.zeros(G, np.float32))
        self.gfit0 = self._buf(pairs.initial_disparities())
        self.nm_scratch(G)

    def nm_scratch(self, G):
        acc = 8 if self.fp64 else 4
        if not self.fp64 and G >= 2**24:
            # block ends are stored in the accumulator type: float holds integers exactly below 2^24
            raise ValueError(f"{G} tie groups need an OpenCL device with cl_khr_fp64 (float keeps < 2^24)")
        self.blk = self._buf(nbytes=3 * acc * G)
        self.info = self._buf(nbytes=2 * acc)
        self.dummy_f = self._buf(np.zeros(1, np.float32))

    def _grp(self):
        return self.starts, np.int32(self.nm.starts is not None)

    def nm_gather(self, X):
        st, grouped = self._grp()
        G = self.nm.n_groups
        self._k["group_distances"](self.queue, (self._threads(G),), None, self.ij, st, grouped,
                                   np.int32(self.nm.g_first), np.int32(G), np.int32(self._threads(G)),
                                   X, self.state, self.gsum)

    def nm_pava(self, target_ss, *, mode=1, gsum=None, gw=None, gfit=None):
        st, grouped = self._grp()
        gsum = self.gsum if gsum is None else gsum
        gfit = self.gfit if gfit is None else gfit
        G = np.int32(self.nm.n_groups)
        self._k["pava"](self.queue, (1,), (1,), gsum, self.dummy_f if gw is None else gw, np.int32(gw is not None),
                        st, grouped, np.int32(self.nm.g_first), G, self.acc_dtype(target_ss), np.int32(mode),
                        self.state, self.blk, self.info, gfit)
        if mode == 0:
            self._k["pava_expand"](self.queue, (self.nm.n_groups,), None, self.blk, self.info,
                                   np.int32(self.nm.g_first), G, self.state, gfit)

    def nm_scatter(self, gfit, M):
        st, grouped = self._grp()
        G = self.nm.n_groups
        self._k["scatter_groups"](self.queue, (self._threads(G),), None, self.ij, st, grouped, np.int32(G),
                                  np.int32(self.n), np.int32(self._threads(G)), gfit, self.state, M)

    def f32(self, a):
        return self._buf(np.ascontiguousarray(a, np.float32))

    def i32(self, a):
        return self._buf(np.ascontiguousarray(a, np.int32))

    def empty_f32(self, m):
        return self._buf(nbytes=4 * max(int(m), 1))

    def group_sums(self, y, w, starts, grouped, G, gsum, gw):
        self._k["group_sums"](self.queue, (G,), None, y, self.dummy_f if w is None else w, np.int32(w is not None),
                              starts, np.int32(grouped), gsum, gw)

    def ungroup(self, starts, grouped, G, gfit, out):
        self._k["ungroup"](self.queue, (G,), None, starts, np.int32(grouped), gfit, out)

    def assign_f32(self, dst, host):
        self.cl.enqueue_copy(self.queue, dst, np.ascontiguousarray(host, np.float32))

    def copy(self, dst, src):
        self.cl.enqueue_copy(self.queue, dst, src)

    def host_f32(self, a):
        out = np.empty(a.size // 4, np.float32)
        self.cl.enqueue_copy(self.queue, out, a)
        return out

    def sync(self):
        self.queue.finish()


class GuttmanOperator:
    """A dense SMACOF problem resident on a device: precompute once, iterate many times.

    Parameters
    ----------
    D : (n, n) array_like
        Symmetric dissimilarities (copied to the device as float32).
    weights : (n, n) array_like, optional
        Symmetric non-negative weights; None means unit weights.
    device : None or str
        ``"cpu"`` / ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``.
    max_iter : int
        Largest number of Guttman updates a :meth:`run` may take (sizes the
        on-device stress history).
    storage : {"float32", "float16"}
        How ``D`` is kept on the device.  ``"float16"`` (Warp devices only;
        meant for CUDA, where an update streams the matrix once and is
        bandwidth-bound) stores ``D / max(D)`` in half precision and halves
        the bytes read per update; every dissimilarity then carries a
        relative rounding error up to 2^-11 = 4.9e-4 (absolute 3e-8 max(D)
        below 6e-5 max(D)); the errors average out along a row: measured in
        tests/test_smacof.py, one update within 2.5e-5 (relative to the
        largest coordinate) and its stress within 6e-6 of float64 at
        n = 255 (float32 storage: 1e-7 and 4e-9).  Sums stay float32
        (compensated) whatever the storage.

    Notes
    -----
    With weights, the Guttman transform needs ``V+``, the Moore-Penrose
    inverse of the weight Laplacian ``V = diag(W 1) - W``.  It is computed
    here once, on the host in float64 (``numpy.linalg.pinv`` with
    ``hermitian=True``: O(n^3) time, an n x n float32 copy on the device), and
    each update is then two streaming passes, ``Y = B(X) X`` and ``X = V+ Y``.
    """

    def __init__(self, D, *, weights=None, device=None, max_iter: int = 300, storage: str = "float32"):
        self.device = resolve_device(device, like=D)
        D32 = _check_square("dissimilarities D", D)
        self.n = n = D32.shape[0]
        if n < 2:
            raise ValueError(f"SMACOF needs at least 2 points, got n = {n}")
        if max_iter < 0:
            raise ValueError(f"max_iter must be >= 0, got {max_iter}")
        if storage not in ("float32", "float16"):
            raise ValueError(f"storage must be 'float32' or 'float16', got {storage!r}")
        if storage == "float16" and not self.device.is_warp:
            raise ValueError("storage='float16' is implemented for Warp devices (cpu, cuda) only")
        self.max_iter = int(max_iter)
        self.storage = storage
        impl_cls = _WarpImpl if self.device.is_warp else _OpenCLImpl
        self._impl = impl_cls(self.device, n)
        self._impl.scratch(self.max_iter + 2)
        self._dscale = 1.0
        if storage == "float16":
            # scaled into [0, 1]: float16's range ends at 65504 and its precision is relative
            self._dscale = float(D32.max()) or 1.0
            self._D = wp.array((D32 / np.float32(self._dscale)).astype(np.float16), dtype=wp.float16,
                               device=self._impl.d)
        else:
            self._D = self._impl.matrix(D32)
        self._W = self._Vp = None
        if weights is not None:
            W32 = _check_square("weights", weights, n)
            if np.any(W32 < 0):
                raise ValueError("weights must be non-negative")
            W64 = np.asarray(weights, dtype=np.float64)
            V = -W64.copy()
            np.fill_diagonal(V, 0.0)
            np.fill_diagonal(V, -V.sum(axis=1))
            Vp = np.linalg.pinv(V, hermitian=True)
            self._W = self._impl.matrix(W32)
            self._Vp = self._impl.matrix(np.ascontiguousarray(Vp, dtype=np.float32))
        self._bufs = [self._impl.config(), self._impl.config()]
        self._Y = self._impl.config() if weights is not None else None
        self._pairs = None

    @property
    def weighted(self) -> bool:
        return self._W is not None

    def _pass(self, src, dst, it, max_iter, rtol):
        im = self._impl
        if self._W is None:
            im.step(self._D, None, src, 1.0 / self.n, dst, self._dscale)
        else:
            im.step(self._D, self._W, src, 1.0, self._Y, self._dscale)
            im.matvec(self._Vp, self._Y, dst)
        im.reduce(it, max_iter, rtol)

    def step(self, X):
        """One Guttman update of ``X (n, 3)``.

        Returns
        -------
        X_new : (n, 3) float64
        stress : float
            Raw stress ``sum_{i<j} w_ij (delta_ij - d_ij(X))^2`` of the *input* X.
        sum_sq : float
            ``sum_{i<j} w_ij d_ij(X)^2`` of the input (Stress-1 is ``sqrt(stress / sum_sq)``).
        """
        X32 = _check_config(X, self.n)
        im = self._impl
        im.reset_state()
        src = im.config(X32)
        dst = im.config()
        # a max_iter beyond 0 keeps the stopping rule from firing on this single pass
        self._pass(src, dst, 0, self.max_iter + 1, 0.0)
        im.sync()
        h = im.read_history(1)[0]
        return im.read_config(dst), float(h[0]), float(h[1])

    def run(self, X0, *, max_iter=None, rtol: float = 1e-3, check_every: int = 10):
        """Iterate Guttman updates from ``X0`` on the device until Pickup's rule stops them.

        Pass ``k`` reads ``X_k``, writes ``X_{k+1}`` and records the stress of
        ``X_k``; the run stops at the first ``k >= 1`` with
        ``stress(k-1) / stress(k) - 1 < rtol`` (or ``stress(k) = 0``) or at
        ``k = max_iter``, and returns ``X_k``: ``max_iter`` updates cost
        ``max_iter + 1`` passes, the last one only measuring the stress.

        Returns
        -------
        X : (n, 3) float64
        history : (k + 1, 2) float64
            Per iterate ``X_0 .. X_k``: raw stress and ``sum_{i<j} w_ij d_ij^2``.
        n_iter : int
            ``k``, the number of updates applied.
        """
        return _run_passes(self, X0, max_iter, rtol, check_every, self._impl.reset_state)


def _run_passes(op, X0, max_iter, rtol, check_every, reset):
    """The device-resident iteration loop shared by the metric and non-metric operators.

    ``op`` provides ``n``, ``max_iter``, ``_impl``, ``_bufs`` (two configuration
    buffers) and ``_pass(src, dst, k, max_iter, rtol)``; the host reads the
    stopping state only every ``check_every`` passes.
    """
    max_iter = op.max_iter if max_iter is None else int(max_iter)
    if not 0 <= max_iter <= op.max_iter:
        raise ValueError(f"max_iter must be in [0, {op.max_iter}], got {max_iter}")
    if check_every < 1:
        raise ValueError(f"check_every must be >= 1, got {check_every}")
    X32 = _check_config(X0, op.n)
    im = op._impl
    reset()
    op._bufs[0] = im.config(X32)
    k = 0
    state = -1
    while state < 0:
        for _ in range(check_every):
            if k > max_iter:
                break
            op._pass(op._bufs[k % 2], op._bufs[(k + 1) % 2], k, max_iter, rtol)
            k += 1
        state = im.read_state()
    hist = im.read_history(state + 1)
    return im.read_config(op._bufs[state % 2]), hist, state


def guttman_step(D, X, *, weights=None, device=None):
    """One Guttman update ``X <- V+ B(X) X`` and the stress of ``X``, on ``device``.

    Parameters
    ----------
    D : (n, n) array_like
        Symmetric dissimilarities.
    X : (n, 3) array_like
        Current configuration.
    weights : (n, n) array_like, optional
        Symmetric non-negative weights (unit weights if None).
    device : None or str

    Returns
    -------
    X_new : (n, 3) float64
    stress : float
        Raw stress of the input ``X`` (``sum_{i<j}``).
    sum_sq : float
        ``sum_{i<j} w_ij d_ij(X)^2`` of the input.
    """
    return GuttmanOperator(D, weights=weights, device=device, max_iter=1).step(X)


# ----------------------------------------------------------------------------- non-metric SMACOF


class SortedPairs:
    """The upper-triangle pairs of a dissimilarity matrix sorted once by dissimilarity (host arrays).

    Built with compact dtypes: each pair is packed into one ``uint64`` key
    (the float32 bit pattern of the dissimilarity above ``i << 16 | j``;
    non-negative floats order like their bit patterns) and the keys are
    sorted in place with ``numpy.sort``: no ``int64`` index arrays, no
    ``argsort`` and no gather (12.5 M pairs at n = 5,000 in about 0.8 s
    here, against 12 s for ``triu_indices`` + ``argsort``).  Ties in the *float32* dissimilarity form
    one group (pairs whose float64 values agree to float32 precision, 6e-8
    relative, count as tied).

    Attributes
    ----------
    n : int
    ij : (m, ) uint32
        ``i << 16 | j`` (``i < j``) of every pair, sorted by dissimilarity
        (ties by ``(i, j)``); the zero dissimilarities (missing values) come first.
    starts : (G + 1, ) int32 or None
        Group ``g`` holds ``ij[starts[g]:starts[g + 1]]``; None when every
        pair is its own group (no ties, no zeros).
    g_first : int
        1 when group 0 holds the zero dissimilarities (their disparity stays 0), else 0.
    group_delta : (G, ) float32
        The dissimilarity of each group.
    """

    def __init__(self, D32: np.ndarray):
        n = D32.shape[0]
        if n > 65536:
            raise ValueError(f"non-metric SMACOF packs a pair into 32 bits (i << 16 | j): n must be <= 65536, got {n}")
        m = n * (n - 1) // 2
        key = np.empty(m, np.uint64)
        off = 0
        for i in range(n - 1):
            # + 0.0 turns -0.0 into +0.0, so that bit patterns order like the values
            row = D32[i, i + 1:] + np.float32(0.0)
            L = row.size
            key[off:off + L] = row.view(np.uint32).astype(np.uint64) << np.uint64(32)
            key[off:off + L] |= np.uint64(i << 16) | np.arange(i + 1, n, dtype=np.uint64)
            off += L
        key.sort()
        self.n = n
        self.n_all_pairs = m
        self.ij = (key & np.uint64(0xFFFFFFFF)).astype(np.uint32)
        bits = (key >> np.uint64(32)).astype(np.uint32)
        del key
        n_zero = int(np.searchsorted(bits, np.uint32(1)))
        if n_zero == m:
            raise ValueError("non-metric SMACOF needs at least one non-zero dissimilarity")
        brk = np.flatnonzero(bits[1:] != bits[:-1]) + 1  # first pair of every group but the first
        if brk.size == m - 1:
            self.starts = None  # no ties and no zeros: one pair a group
            self.g_first = 0
            self.group_delta = bits.view(np.float32)
        else:
            self.starts = np.concatenate([[0], brk, [m]]).astype(np.int32)
            self.g_first = int(n_zero > 0)
            self.group_delta = bits[self.starts[:-1]].view(np.float32)

    @property
    def n_pairs(self) -> int:
        return int(self.ij.size)

    @property
    def n_groups(self) -> int:
        return int(self.group_delta.size)

    def counts(self) -> np.ndarray:
        """``(G,) int64`` pairs per group."""
        if self.starts is None:
            return np.ones(self.n_groups, np.int64)
        return np.diff(self.starts).astype(np.int64)

    def pair_indices(self):
        """``(I, J)``, ``(m,) int64`` each: the pairs in sorted order."""
        return (self.ij >> 16).astype(np.int64), (self.ij & 0xFFFF).astype(np.int64)

    def normalise(self, gfit: np.ndarray) -> np.ndarray:
        """Scale per-group disparities so that ``sum over pairs of dhat^2 = n (n - 1) / 2`` (scikit-learn)."""
        g = np.asarray(gfit, np.float64)
        ss = float(np.dot(self.counts()[self.g_first:], g[self.g_first:] ** 2))
        out = g * np.sqrt(self.n_all_pairs / ss) if ss > 0 else g.copy()
        out[: self.g_first] = 0.0
        return out

    def initial_disparities(self) -> np.ndarray:
        """``(G,) float32``: the normalised dissimilarities (the first update's disparities)."""
        return self.normalise(self.group_delta).astype(np.float32)

    def host_isotonic(self, gsum: np.ndarray) -> np.ndarray:
        """Normalised per-group isotonic fit of the group distance sums, with scipy (the host path)."""
        from scipy.optimize import isotonic_regression as _scipy_iso

        c = self.counts()[self.g_first:].astype(np.float64)
        y = np.asarray(gsum, np.float64)[self.g_first:] / c
        fit = np.zeros(self.n_groups)
        fit[self.g_first:] = _scipy_iso(y, weights=c).x
        return self.normalise(fit)


#: where the isotonic regression runs, per kind of device (see NonmetricOperator); on an H200 the
#: host (scipy) pass made an update 7x faster than the single-thread device PAVA (75 vs 576 ms at
#: n = 2k, 1.2 vs 6.4 s at 10k; bench/results/bench_smacof_cuda0_h200.md)
ISOTONIC_DEFAULT = {"cpu": "device", "opencl": "device", "cuda": "host"}


class NonmetricOperator:
    """Kruskal's non-metric SMACOF resident on a device: sort once, then iterate without the host.

    Parameters
    ----------
    D : (n, n) array_like
        Symmetric non-negative dissimilarities, ``n <= 65536`` (only the
        upper triangle is read; zero off-diagonal entries are missing values,
        as in scikit-learn: disparity 0, no constraint).
    device : None or str
    max_iter : int
        Largest number of updates a :meth:`run` may take.
    form : {"pairs", "matrix"}, optional
        ``"pairs"`` (Warp only, the default on Warp devices): the Guttman
        transform runs over the sorted pair list itself -- each pair adds
        ``dhat / d (x_i - x_j)`` to rows ``i`` and ``j`` (float64
        accumulators; atomics on CUDA) -- so no ``n x n`` matrix is kept.
        On an H200 it gave the matrix form's Stress-1 to 1e-9 relative and
        scikit-learn's to 1e-4 at equal update counts (n = 400-10,000), two
        runs alike, in the same time (75 / 527 / 1233 ms an update at
        n = 2k / 5k / 10k with host isotonic regression; matrix 78 / 558 / 1199).
        ``"matrix"`` (the default on OpenCL, which has no float atomics):
        the disparities are scattered into an ``n x n`` float32 matrix that
        the dense Guttman kernel streams.
    isotonic : {"device", "host"}, optional
        Where the pool-adjacent-violators pass runs: a single-thread device
        kernel, or scipy on the host after copying the ``G`` group sums
        there and back (a host synchronisation every update).  Default
        :data:`ISOTONIC_DEFAULT`: on the device for the CPU and OpenCL, on the
        host for CUDA (one GPU thread walking ~10^6 groups is latency-bound;
        ``bench/bench_smacof.py --device cuda`` times both).
    pairs : SortedPairs, optional
        The sorted pairs of this ``D`` if already built (the sort is the setup's cost).

    Notes
    -----
    One update from ``X_k`` (``k >= 1``; the first update uses the
    normalised dissimilarities themselves, as scikit-learn does):

    1. ``_group_distances``: per tie group, the sum of ``d_ij(X_k)`` over its
       pairs (reading ``X`` only; one thread a group).
    2. ``_pava``: weighted pool-adjacent-violators over the groups in
       dissimilarity order (group weight = its pair count, so a tie group
       gets one disparity: the fit of its mean, scikit-learn's secondary
       approach), float64 block sums, then the Stress-1 normalisation
       ``sum_{i<j} dhat^2 = n (n - 1) / 2`` from the block list.
    3. Pairs form: ``_guttman_groups`` + ``_finish_update``; matrix form:
       ``_scatter_groups`` (both ``(i, j)`` and ``(j, i)``) + the dense
       Guttman kernel.
    4. The stress of ``X_k`` against these disparities and the stopping rule
       on Stress-1, recorded on the device (``check_every`` passes between
       host reads of the flag, as in :meth:`GuttmanOperator.run`).

    On host devices (Warp CPU, PoCL) the PAVA thread also writes the fit
    out and, in the pairs form, runs step 3 itself, block by block (no
    per-group disparity array): an update is then two sweeps over the pairs.  Stress and Stress-1 follow
    scikit-learn: sums over *all* pairs, missing ones contributing
    ``d_ij^2``.
    """

    def __init__(self, D, *, device=None, max_iter: int = 300, form: str | None = None,
                 isotonic: str | None = None, pairs: SortedPairs | None = None):
        self.device = resolve_device(device, like=D)
        D32 = _check_square("dissimilarities D", D)
        self.n = n = D32.shape[0]
        if n < 2:
            raise ValueError(f"SMACOF needs at least 2 points, got n = {n}")
        if D32.min() < 0:
            raise ValueError("dissimilarities must be non-negative")
        if max_iter < 0:
            raise ValueError(f"max_iter must be >= 0, got {max_iter}")
        self.max_iter = int(max_iter)
        if form is None:
            # Warp: the pair list (no n x n disparity matrix; same results and speed as the
            # matrix form on an H200, bench/results/bench_smacof_cuda0_h200.md).  An earlier note
            # of a CUDA defect here was the bench comparing 2 of our updates with 20 of
            # scikit-learn's; bench/diag_nonmetric.py at equal counts showed every variant right.
            form = "pairs" if self.device.is_warp else "matrix"
        if form not in ("pairs", "matrix"):
            raise ValueError(f"form must be 'pairs' or 'matrix', got {form!r}")
        if form == "pairs" and not self.device.is_warp:
            raise ValueError("form='pairs' needs float atomics: Warp devices only (use form='matrix' on OpenCL)")
        kind = "opencl" if self.device.is_opencl else ("cpu" if self.device.is_cpu else "cuda")
        isotonic = ISOTONIC_DEFAULT[kind] if isotonic is None else isotonic
        if isotonic not in ("device", "host"):
            raise ValueError(f"isotonic must be 'device' or 'host', got {isotonic!r}")
        self.form, self.isotonic = form, isotonic
        if pairs is not None and (not isinstance(pairs, SortedPairs) or pairs.n != n):
            raise ValueError(f"pairs must be the SortedPairs of this ({n}, {n}) matrix")
        self.pairs = SortedPairs(D32) if pairs is None else pairs
        impl_cls = _WarpImpl if self.device.is_warp else _OpenCLImpl
        self._impl = im = impl_cls(self.device, n)
        im.scratch(self.max_iter + 2)
        im.nm_setup(self.pairs)
        # host devices write the fit out (or run the pairs-form Guttman pass) in the PAVA thread itself;
        # GPUs use the parallel block-search expansion and Guttman kernels
        self._host_device = self.device.is_cpu
        self._M = None if form == "pairs" else im.empty_matrix()  # zero (missing) pairs stay 0 there
        self._bufs = [im.config(), im.config()]

    def _fit(self, X, first: bool):
        """The disparities of X (or, first, the normalised dissimilarities) in a device buffer (returned)."""
        im = self._impl
        if first:
            return im.gfit0
        if self.isotonic == "host":
            im.nm_gather(X)
            im.sync()
            if im.read_state() < 0:
                im.assign_f32(im.gfit, self.pairs.host_isotonic(im.host_f32(im.gsum)))
        else:
            im.nm_gather(X)
            im.nm_pava(self.pairs.n_all_pairs, mode=1 if self._host_device else 0)
        return im.gfit

    def _pass(self, src, dst, k, max_iter, rtol):
        im = self._impl
        if self.form == "pairs":
            if k > 0 and self.isotonic == "device" and self._host_device:
                # PAVA, then the Guttman pass block by block in the same thread (mode 2)
                im.nm_gather(src)
                im.nm_pava(self.pairs.n_all_pairs, X=src, mode=2)
            else:
                im.nm_guttman(src, self._fit(src, k == 0))
            im.nm_finish(dst, k, max_iter, rtol)
        else:
            im.nm_scatter(self._fit(src, k == 0), self._M)
            im.step(self._M, None, src, 1.0 / self.n, dst)
            im.reduce(k, max_iter, rtol, stress1=True)

    def _reset(self):
        im = self._impl
        im.reset_state()
        if self.form == "pairs":
            im.nm_reset_pairs()

    def run(self, X0, *, max_iter=None, rtol: float = 1e-3, check_every: int = 10):
        """Non-metric SMACOF from ``X0 (n, 3)``; same contract as :meth:`GuttmanOperator.run`.

        The stopping rule is applied to Stress-1.  Returns ``X (n, 3)
        float64``, ``history (k + 1, 2)`` (raw stress and ``sum_{i<j} d^2``
        per iterate, both against the disparities fitted to that iterate) and
        ``k``.
        """
        return _run_passes(self, X0, max_iter, rtol, check_every, self._reset)

    def step(self, X, *, first: bool = False):
        """One update from ``X (n, 3)``: disparities fitted to X (or, ``first``, the dissimilarities), then Guttman.

        Returns ``X_new (n, 3) float64``, the raw stress of X and ``sum_{i<j} d_ij(X)^2``.
        """
        X32 = _check_config(X, self.n)
        im = self._impl
        self._reset()
        src, dst = im.config(X32), im.config()
        self._pass(src, dst, 0 if first else 1, self.max_iter + 1, 0.0)
        im.sync()
        h = im.read_history(2)[0 if first else 1]
        return im.read_config(dst), float(h[0]), float(h[1])

    def group_distance_sums(self, X) -> np.ndarray:
        """``(G,) float32``: per tie group the sum of ``d_ij(X)`` (the gather kernel; groups < g_first are 0)."""
        im = self._impl
        self._reset()
        im.assign_f32(im.gsum, np.zeros(self.pairs.n_groups, np.float32))
        im.nm_gather(im.config(_check_config(X, self.n)))
        im.sync()
        return im.host_f32(im.gsum)[: self.pairs.n_groups].copy()

    def disparities(self, X) -> np.ndarray:
        """``(G,) float64``: the normalised disparity of each tie group fitted to ``X`` (isotonic + scaling)."""
        im = self._impl
        self._reset()
        gfit = self._fit(im.config(_check_config(X, self.n)), False)
        im.sync()
        return im.host_f32(gfit)[: self.pairs.n_groups].astype(np.float64)

    def disparity_matrix(self, X) -> np.ndarray:
        """``(n, n) float32``: the disparities fitted to ``X`` scattered into a symmetric matrix (scatter kernel)."""
        im = self._impl
        self._reset()
        gfit = self._fit(im.config(_check_config(X, self.n)), False)
        M = im.empty_matrix()
        im.nm_scatter(gfit, M)
        im.sync()
        return im.host_f32(M).reshape(self.n, self.n) if not self.device.is_warp else M.numpy()


def isotonic_regression(y, *, weights=None, tie_starts=None, device=None) -> np.ndarray:
    """Weighted isotonic (non-decreasing) least-squares regression on ``device`` (the PAVA kernel).

    Parameters
    ----------
    y : (m,) array_like
        Values in the order the fit must be non-decreasing in (stored as float32).
    weights : (m,) array_like, optional
        Positive weights (unit if None).
    tie_starts : (G + 1,) int array, optional
        Tie groups ``[tie_starts[g], tie_starts[g + 1])`` (``tie_starts[0] = 0``,
        ``tie_starts[-1] = m``, increasing): each group gets one fitted value, the
        fit of its weighted mean with its total weight.
    device : None or str

    Returns
    -------
    fit : (m,) float64
        Equal to ``scipy.optimize.isotonic_regression`` (of the group means,
        repeated) up to float32 rounding of the inputs and the output.

    Notes
    -----
    One device thread runs the pool-adjacent-violators pass (float64 block
    sums); group sums and the write-out are parallel kernels.
    """
    y = np.asarray(y)
    if y.ndim != 1 or y.size == 0 or y.dtype.kind not in "fiu":
        raise ValueError(f"y must be a non-empty 1-D real array, got shape {y.shape} dtype {y.dtype}")
    m = y.size
    y32 = np.ascontiguousarray(y, np.float32)
    if not np.all(np.isfinite(y32)):
        raise ValueError("y contains NaN/inf")
    w32 = None
    if weights is not None:
        w32 = np.ascontiguousarray(weights, np.float32)
        if w32.shape != (m,):
            raise ValueError(f"weights must be ({m},), got shape {w32.shape}")
        if not np.all(np.isfinite(w32)) or np.any(w32 <= 0):
            raise ValueError("weights must be finite and positive")
    if tie_starts is not None:
        st = np.asarray(tie_starts)
        if st.ndim != 1 or st.size < 2 or st.dtype.kind not in "iu" or st[0] != 0 or st[-1] != m \
                or np.any(np.diff(st) <= 0):
            raise ValueError(f"tie_starts must be increasing ints from 0 to {m}, got {st!r}")
        st = st.astype(np.int32)
    dev = resolve_device(device, like=y)
    im = (_WarpImpl if dev.is_warp else _OpenCLImpl)(dev, 1)
    im.scratch(1)
    G = m if tie_starts is None else st.size - 1

    # the fields of SortedPairs that the PAVA launcher reads
    im.nm = types.SimpleNamespace(n_groups=G, g_first=0, starts=None if tie_starts is None else st)
    grouped = int(tie_starts is not None)
    im.starts = im.i32(st if grouped else np.zeros(1, np.int32))
    im.nm_scratch(G)
    yd = im.f32(y32)
    wd = None if w32 is None else im.f32(w32)
    gsum, gw, gfit, out = im.empty_f32(G), im.empty_f32(G), im.empty_f32(G), im.empty_f32(m)
    im.group_sums(yd, wd, im.starts, grouped, G, gsum, gw)
    # the kernel's weight of a group: its total weight, or its size when unweighted
    im.nm_pava(0.0, mode=1 if dev.is_cpu else 0, gsum=gsum, gw=gw if w32 is not None else None, gfit=gfit)
    im.ungroup(im.starts, grouped, G, gfit, out)
    im.sync()
    return im.host_f32(out)[:m].astype(np.float64)
