"""Non-metric SMACOF kernels (Warp): tie groups, pool-adjacent violators, the pair-order Guttman pass.

The non-metric data: the m upper-triangle pairs, sorted once by
dissimilarity, each stored as ``ij = i << 16 | j`` (uint32, i < j < 65536:
decoding needs no integer division); runs of equal dissimilarities ("tie
groups", which share one disparity) are given by ``starts (G + 1) int32``:
group g holds pairs starts[g] .. starts[g + 1] - 1.  ``grouped = 0`` means
every pair is its own group (starts is not read).  Groups below ``g_first``
are the pairs with a zero dissimilarity (missing values): their disparity
stays 0 and the isotonic regression does not see them.  Kernels that walk
groups take ``n_threads`` and stride by it: one thread on the CPU (where
Warp runs a launch on one thread anyway and per-thread overhead would
dominate), many on a GPU (consecutive threads, consecutive groups).

The isotonic regression is the pool-adjacent-violators algorithm (Ayer et
al. 1955; Kruskal, "Nonmetric multidimensional scaling: a numerical method",
Psychometrika 1964) with Kruskal's secondary approach to ties (a tie group
gets one disparity, the fit of its mean); see
:class:`~canonforms.kernels.smacof.NonmetricOperator` for the update.
"""

from __future__ import annotations

from ..device import warp
from .passes import stopping_rule

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["group_distances_kernel", "group_sums_kernel", "pava_kernel", "pava_expand_kernel", "ungroup_kernel",
           "scatter_groups_kernel", "guttman_groups_kernel", "finish_update_kernel", "record_stress_kernel"]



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
def group_distances_kernel(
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
def group_sums_kernel(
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
def pava_kernel(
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
def pava_expand_kernel(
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
def ungroup_kernel(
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
def scatter_groups_kernel(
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
def guttman_groups_kernel(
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
def finish_update_kernel(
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
def record_stress_kernel(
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
    stopping_rule(history, it, max_iter, rtol, stress1, state)
