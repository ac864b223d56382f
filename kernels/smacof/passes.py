"""The Guttman pass of SMACOF (Warp): a factory of compile-time forms, and the on-device stress.

One pass (:func:`guttman_pass_kernel`) streams the dissimilarities ``D`` (and
the weights ``W``) once and, for a block of rows, computes for every row ``i``

* ``(B(X) X)_i = sum_j w_ij delta_ij / d_ij(X) * (x_i - x_j)`` (terms with
  ``d_ij = 0`` dropped, de Leeuw's convention), scaled by ``1/n`` for unit
  weights so that it *is* the Guttman transform ``V+ B(X) X`` (Borg &
  Groenen, "Modern Multidimensional Scaling", 2nd ed., Springer 2005, ch. 8);
* the row's stress ``sum_j w_ij (delta_ij - d_ij(X))^2`` and
  ``sum_j w_ij d_ij(X)^2`` of the *input* configuration (Stress-1's
  denominator),

without materialising ``B``. A thread block owns ``rows`` consecutive rows;
thread ``t`` visits columns ``t, t + threads, ...`` (coalesced reads of each
row), and each ``x_j`` loaded into registers serves every row of the block.
Threads keep float32 partial sums -- Kahan-compensated where one thread walks
a whole row (the Warp CPU) -- the block combines them by a tree reduction
(``wp.tile_sum``), and the per-row results are summed over rows in float64 by
:func:`reduce_stress_kernel`, which also applies Pickup's stopping rule
``crit(k-1) / crit(k) - 1 < rtol`` on the device (``crit`` the raw stress, or
Stress-1 for non-metric MDS), so a whole run is a sequence of launches with a
host read only every ``check_every`` passes. Measured against float64 numpy
(tests/test_smacof.py): relative error of ``B X`` and of the stress below
``1e-5`` for ``n`` up to a few thousand, on every backend and in every form.

Weighted problems need ``V+``, the pseudo-inverse of the weight Laplacian:
:func:`matvec_pass_kernel` streams it once per update (``X = V+ Y``).
"""

from __future__ import annotations

from ..variants import cached_builder, kernel_variant
from .._reduce import kahan_add
from ..device import Device, warp
from .tuning import GUTTMAN_ROWS, GUTTMAN_THREADS, SmacofTuning

__all__ = ["guttman_pass_kernel", "matvec_pass_kernel", "launch_config", "reduce_stress_kernel",
           "criterion", "stopping_rule"]

wp = warp()
# no gradients are taken through these kernels: skip generating adjoints (halves compile time)
wp.set_module_options({"enable_backward": False})


@cached_builder
def _guttman_pass(rows: int, unroll: int, compensated: bool):
    """The precise build of the Guttman pass for one set of compile-time constants."""
    R, U = int(rows), int(unroll)
    if R < 1 or U < 1:
        raise ValueError(f"rows and unroll must be >= 1, got {rows}, {unroll}")
    acc_t = wp.types.vector(length=5 * R, dtype=wp.float32)
    pos_t = wp.types.vector(length=3 * R, dtype=wp.float32)
    idx_t = wp.types.vector(length=R, dtype=wp.int32)

    # this module's annotations are strings (``from __future__ import annotations``), which Warp
    # evaluates in the module's globals: the closure's types are set as real annotations below
    def terms(D, W, weighted, rid, xs, xj, j):
        # the pair terms of column j for the block's rows; row r at [5r, 5r+5):
        # (BX)_x, (BX)_y, (BX)_z, stress, sum d^2
        v = acc_t()
        for r in range(wp.static(R)):
            ir = rid[r]
            delta = D[ir, j]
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

    terms.__annotations__ = {"D": wp.array2d(dtype=wp.float32), "W": wp.array2d(dtype=wp.float32),
                             "weighted": int, "rid": idx_t, "xs": pos_t, "xj": wp.vec3, "j": int}
    terms = wp.func(terms)

    def accumulate(s, c, v):
        # a thread's running sums: Kahan-compensated (c carries the lost low-order bits) or plain
        if wp.static(compensated):
            return kahan_add(s, c, v)
        return s + v, c

    accumulate.__annotations__ = {"s": acc_t, "c": acc_t, "v": acc_t}
    accumulate = wp.func(accumulate)

    def guttman_pass(D, W, weighted, row0, X_in, scale, state, X_out, rowstat):
        blk, lane = wp.tid()
        if state[0] >= 0:
            # the run has converged: leave both buffers as they are
            return
        # D holds the rows [row0, row0 + D.shape[0]) of the matrix (all of it when row0 = 0 and
        # D is square): a row tile; X_in, X_out and rowstat are indexed by the global row
        n = D.shape[1]
        last = row0 + D.shape[0] - 1
        stride = wp.block_dim()
        i0 = row0 + blk * wp.static(R)
        # the rows of this block (clamped; rows past the tile are computed and discarded); rid holds
        # the row within the tile
        rid = idx_t()
        xs = pos_t()
        for r in range(wp.static(R)):
            ir = wp.min(i0 + r, last)
            rid[r] = ir - row0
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
                s, c = accumulate(s, c, terms(D, W, weighted, rid, xs, X_in[ju], ju))
            j += wp.static(U) * stride
        while j < n:
            s, c = accumulate(s, c, terms(D, W, weighted, rid, xs, X_in[j], j))
            j += stride
        if wp.static(compensated):
            s = s - c
        total = wp.tile_sum(wp.tile(s, preserve_type=True))
        if lane == 0:
            tv = wp.tile_extract(total, 0)
            for r in range(wp.static(R)):
                i = i0 + r
                if i <= last:
                    X_out[i] = scale * wp.vec3(tv[5 * r + 0], tv[5 * r + 1], tv[5 * r + 2])
                    rowstat[i, 0] = tv[5 * r + 3]
                    rowstat[i, 1] = tv[5 * r + 4]

    guttman_pass.__annotations__ = {
        "D": wp.array2d(dtype=wp.float32), "W": wp.array2d(dtype=wp.float32), "weighted": int, "row0": int,
        "X_in": wp.array(dtype=wp.vec3), "scale": float, "state": wp.array(dtype=wp.int32),
        "X_out": wp.array(dtype=wp.vec3), "rowstat": wp.array2d(dtype=wp.float32)}
    return wp.kernel(guttman_pass, module="unique")


def guttman_pass_kernel(rows: int = GUTTMAN_ROWS, unroll: int = 1, compensated: bool = True,
                        fast_math: bool = False):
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
        whole row) or plain float32 (a GPU thread adds only ``n / threads``
        terms before the tree reduction).
    fast_math : bool
        Approximate sqrt and division (CUDA only: on the CPU fast math
        would let the compiler reassociate away the compensation).

    Every choice is a compile-time constant (``wp.static``), so a build
    carries only the code and the accumulators it uses (registers decide
    how many blocks an SM holds, and with it how much memory latency is
    hidden).

    Returns
    -------
    warp.Kernel
        ``(D, W, weighted, row0, X_in, scale, state, X_out, rowstat)``,
        launched tiled with ``ceil(D.shape[0] / rows)`` blocks: ``D`` is the
        whole matrix (``row0 = 0``) or a row tile holding rows
        ``row0 .. row0 + D.shape[0] - 1`` (unit weights only; ``W`` is
        indexed by the row within ``D``).
    """
    return kernel_variant(_guttman_pass(int(rows), int(unroll), bool(compensated)), fast_math=bool(fast_math))


@cached_builder
def matvec_pass_kernel(rows: int = GUTTMAN_ROWS):
    """``X_out = A @ Y`` for a dense ``(n, n)`` float32 ``A`` and ``Y (n,) vec3``: the ``V+``
    product of weighted SMACOF. Same layout as the Guttman pass (a block owns ``rows`` rows,
    compensated float32 thread sums, tree reduction); skips its work once ``state[0] >= 0``."""
    R = int(rows)
    if R < 1:
        raise ValueError(f"rows must be >= 1, got {rows}")
    acc_t = wp.types.vector(length=3 * R, dtype=wp.float32)

    def matvec_pass(A, Y, state, X_out):
        blk, lane = wp.tid()
        if state[0] >= 0:
            return
        n = A.shape[1]
        stride = wp.block_dim()
        i0 = blk * wp.static(R)
        s = acc_t()
        c = acc_t()
        j = lane
        while j < n:
            yj = Y[j]
            v = acc_t()
            for r in range(wp.static(R)):
                a = A[wp.min(i0 + r, n - 1), j]
                v[3 * r + 0] = a * yj[0]
                v[3 * r + 1] = a * yj[1]
                v[3 * r + 2] = a * yj[2]
            s, c = kahan_add(s, c, v)
            j += stride
        total = wp.tile_sum(wp.tile(s - c, preserve_type=True))
        if lane == 0:
            tv = wp.tile_extract(total, 0)
            for r in range(wp.static(R)):
                i = i0 + r
                if i < n:
                    X_out[i] = wp.vec3(tv[3 * r + 0], tv[3 * r + 1], tv[3 * r + 2])

    matvec_pass.__annotations__ = {"A": wp.array2d(dtype=wp.float32), "Y": wp.array(dtype=wp.vec3),
                                   "state": wp.array(dtype=wp.int32), "X_out": wp.array(dtype=wp.vec3)}
    return wp.kernel(matvec_pass, module="unique")


def launch_config(dev: Device, tuning: SmacofTuning):
    """``(kernel, rows, threads a block)`` of the Guttman pass on ``dev``: the compensated precise
    pass on the Warp CPU, the tuning's form on CUDA."""
    if not dev.is_cuda:
        return guttman_pass_kernel(GUTTMAN_ROWS, 1, True, False), GUTTMAN_ROWS, GUTTMAN_THREADS
    k = guttman_pass_kernel(tuning.cuda_rows, tuning.cuda_unroll, False, tuning.fast_math)
    return k, int(tuning.cuda_rows), int(tuning.cuda_threads)


@wp.func
def criterion(history: wp.array2d(dtype=wp.float64), k: int, stress1: int):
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
def stopping_rule(history: wp.array2d(dtype=wp.float64), it: int, max_iter: int, rtol: float, stress1: int,
                   state: wp.array(dtype=wp.int32)):
    # Pickup's rule on iterate it: stop when crit(it-1) / crit(it) - 1 < rtol, crit(it) = 0 or it = max_iter
    done = it >= max_iter
    if it >= 1:
        prev = criterion(history, it - 1, stress1)
        cur = criterion(history, it, stress1)
        if cur <= wp.float64(0.0):
            done = True
        elif prev / cur - wp.float64(1.0) < wp.float64(rtol):
            done = True
    if done:
        state[0] = it


@wp.kernel
def reduce_stress_kernel(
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
        stopping_rule(history, it, max_iter, rtol, stress1, state)
