"""Clock matching of per-view word histograms (CM-BOF's shape distance): all pairs, or query vs set.

Data: ``H (N, V, K)`` holds, for each of ``N`` shapes, one bag-of-words
histogram over a ``K``-word codebook for each of its ``V`` views (66 in
CM-BOF); ``perms (P, V)`` lists the view correspondences to try (the 24
rotations of the octahedron, or its 48 symmetries).  The distance is

``D[a, b] = min_p sum_v dist(H[a, v], H[b, perms[p, v]])``

with the view distance ``dist(h1, h2) = 1 - sum_k min(h1_k, h2_k) /
max(sum h1, sum h2)``; an empty view (all zeros) matches only an empty view:
``dist = 0`` when both are empty and ``1`` when exactly one is (which the
formula gives by itself, since the intersection is then 0).

Algorithm (one device)
----------------------
The views that ``perms`` ever pairs fall into blocks: the connected
components of the graph with an edge ``v -- perms[p, v]`` (for a symmetry
group these are its orbits; for the octahedron's 66 views and 24 rotations,
sizes 6, 12, 24, 24).  Only pairs inside a block are needed, so for each
block of ``s`` views a gather kernel makes a k-major copy ``X^T (K, N s)`` of
the block's histograms (and their sums) on the device, and the main kernel
forms the ``(N s) x (N s)`` "min-sum product" ``sum_k min(X[r, k], X[c, k])``
exactly like a matrix product (one thread per 4 x 4 output tile, ``vec4``
rows of ``X^T``, thread blocks of 16 x 16 threads covering 64 x 64 outputs,
supertile rows grouped by 8 for L2 reuse), turns each entry into a view
distance in the epilogue and stores it per shape pair.  Only the upper triangle ``a <= b`` of
shape pairs is formed: ``dist`` is symmetric, so the same entries give
``D[a, b]`` and ``D[b, a]`` (the two may differ when ``perms`` is not closed
under inverses).  A second kernel sums the ``V`` view distances of each
permutation and takes the minimum.  Work is ``N^2 / 2 * K * sum_b s_b^2``
min-adds, ``sum_b s_b^2 = 1332`` for CM-BOF instead of ``66^2 = 4356``.
Rows of shapes are processed in chunks of ``block`` shapes so the per-pair
buffer stays bounded.

Query vs set (``clock_match(H, perms, H_b=B)``): the same three kernels with
a k-major copy per set, ``H``'s as the rows and ``B``'s as the columns of
each block's min-sum product, and no triangle: every one of the ``Na * Nb``
pairs is formed and only ``D[a, b]`` (the ``q_ab`` sums) is read off it.
Work is ``Na * Nb * K * sum_b s_b^2``, against ``(Na + Nb)^2 / 2`` pairs for
the all-pairs kernel on the stacked sets, whose block ``[:Na, Na:]`` it
reproduces bit for bit (the same float32 intersections in the same order).

Precision: histograms are float32 on the device and intersections accumulate
in float32 (exact for integer counts below 2^24), each view distance is a
float32 (within 2 ulp of the exact value for word counts); the sums over views
are float64 (float32 on an OpenCL device without fp64).  Agreement with the
float64 :func:`clock_match_reference` is about 1e-7 relative.
"""

from __future__ import annotations

import numpy as np

from .device import Device, opencl_context, opencl_has_fp64, opencl_program, resolve_device, warp

__all__ = ["clock_match", "clock_match_reference", "view_distance_matrix", "view_blocks"]

wp = warp()
# forward-only kernels: no adjoints to generate, half the compile time
wp.set_module_options({"enable_backward": False})

#: thread-block side in 4 x 4 output tiles (16 x 16 threads = 64 x 64 outputs)
_TILE = 16
#: supertile rows grouped together so concurrent blocks share columns in L2
_GROUP = 8
#: default budget for the per-chunk pair buffer, in float32 entries (512 MiB)
_PAIR_BUFFER = 1 << 27


# ----------------------------------------------------------------------------- Warp kernels

@wp.func
def _view_dist(inter: float, sa: float, sb: float):
    m = wp.max(sa, sb)
    if m <= 0.0:
        return 0.0  # both views empty
    # clamp: rounding can make the intersection exceed the smaller sum by an ulp
    return wp.clamp(1.0 - inter / m, 0.0, 1.0)


@wp.func
def _block_row(r: int, s: int, n_shapes: int, views: wp.array(dtype=wp.int32)):
    # (shape, view, 1) of block row r, or (0, views[0], 0) for a padding row
    a = r // s
    if a >= n_shapes:
        return wp.vec3i(0, views[0], 0)
    return wp.vec3i(a, views[r - a * s], 1)


@wp.kernel
def _gather_kernel(
    H: wp.array3d(dtype=float),  # (N, V, K)
    views: wp.array(dtype=wp.int32),  # (s,) the block's views
    XT: wp.array2d(dtype=wp.vec4),  # (K, C4): column a * s + i is H[a, views[i], :], then zeros
    sums: wp.array(dtype=float),  # (4 * C4,) the same columns' histogram sums
):
    # k-major copy of one view block, made on the device so the host never transposes
    # the (N, V, K) histograms; one thread per group of 4 columns
    g = wp.tid()
    s = views.shape[0]
    n = H.shape[0]
    q0 = _block_row(4 * g, s, n, views)
    q1 = _block_row(4 * g + 1, s, n, views)
    q2 = _block_row(4 * g + 2, s, n, views)
    q3 = _block_row(4 * g + 3, s, n, views)
    m = wp.vec4(float(q0[2]), float(q1[2]), float(q2[2]), float(q3[2]))
    acc0 = wp.float64(0.0)
    acc1 = wp.float64(0.0)
    acc2 = wp.float64(0.0)
    acc3 = wp.float64(0.0)
    for k in range(H.shape[2]):
        x = wp.cw_mul(wp.vec4(H[q0[0], q0[1], k], H[q1[0], q1[1], k], H[q2[0], q2[1], k], H[q3[0], q3[1], k]), m)
        XT[k, g] = x
        acc0 += wp.float64(x[0])
        acc1 += wp.float64(x[1])
        acc2 += wp.float64(x[2])
        acc3 += wp.float64(x[3])
    sums[4 * g] = float(acc0)
    sums[4 * g + 1] = float(acc1)
    sums[4 * g + 2] = float(acc2)
    sums[4 * g + 3] = float(acc3)


@wp.kernel
def _minsum_kernel(
    XTr: wp.array2d(dtype=wp.vec4),  # (K, C4r): row set's block histograms, k-major, 4 columns a vec4
    sums_r: wp.array(dtype=float),  # (4 * C4r,) their histogram sums
    XTc: wp.array2d(dtype=wp.vec4),  # (K, C4c): column set's (the same arrays in the one-set case)
    sums_c: wp.array(dtype=float),  # (4 * C4c,)
    s: int,  # views in this block
    n_cols: int,  # shapes of the column set
    tri: int,  # 1: one set, form only the pairs a <= b; 0: two sets, every pair
    a0: int,  # first (row) shape of the row chunk
    a1: int,  # one past its last shape
    rg0: int,  # first row group (4 rows) of the chunk
    n_rg: int,
    cg0: int,  # first column group needed (one set: columns of shapes < a0 are never needed)
    n_cg: int,
    qoff: int,  # offset of this block's (v, u) pairs in the pair axis
    Q: int,
    out: wp.array3d(dtype=float),  # (a1 - a0, n_cols, Q) view distances per shape pair
):
    tid = wp.tid()
    # swizzle: 16 x 16 threads per supertile, supertile rows grouped by _GROUP
    st = tid // 256
    within = tid - st * 256
    lr = within // 16
    lc = within - lr * 16
    SR = (n_rg + 15) // 16
    SC = (n_cg + 15) // 16
    per_group = 8 * SC
    group = st // per_group
    first = group * 8
    gsize = wp.min(8, SR - first)
    if gsize <= 0:
        return
    rem = st - group * per_group
    sr = first + rem % gsize
    sc = rem // gsize
    rgl = sr * 16 + lr
    cgl = sc * 16 + lc
    if rgl >= n_rg or cgl >= n_cg:
        return
    rg = rg0 + rgl
    cg = cg0 + cgl
    if tri != 0:
        # skip tiles wholly below the diagonal of shape pairs (b < a for every entry)
        row_first = wp.max(rg * 4, a0 * s)
        col_last = wp.min(cg * 4 + 3, n_cols * s - 1)
        if col_last // s < row_first // s:
            return

    acc0 = wp.vec4(0.0)
    acc1 = wp.vec4(0.0)
    acc2 = wp.vec4(0.0)
    acc3 = wp.vec4(0.0)
    K = XTr.shape[0]
    for k in range(K):
        ra = XTr[k, rg]
        cb = XTc[k, cg]
        acc0 += wp.min(wp.vec4(ra[0]), cb)
        acc1 += wp.min(wp.vec4(ra[1]), cb)
        acc2 += wp.min(wp.vec4(ra[2]), cb)
        acc3 += wp.min(wp.vec4(ra[3]), cb)

    for i in range(4):
        row = rg * 4 + i
        if row >= a0 * s and row < a1 * s:
            acc = acc0
            if i == 1:
                acc = acc1
            elif i == 2:
                acc = acc2
            elif i == 3:
                acc = acc3
            a = row // s
            vp = row - a * s
            sa = sums_r[row]
            for j in range(4):
                col = cg * 4 + j
                if col < n_cols * s:
                    b = col // s
                    if tri == 0 or b >= a:
                        up = col - b * s
                        out[a - a0, b, qoff + vp * s + up] = _view_dist(acc[j], sa, sums_c[col])


@wp.kernel
def _reduce_kernel(
    dist: wp.array3d(dtype=float),  # (a1 - a0, n_cols, Q)
    q_ab: wp.array2d(dtype=wp.int32),  # (P, V): pair index of (v, perms[p, v])
    q_ba: wp.array2d(dtype=wp.int32),  # (P, V): pair index of (perms[p, v], v)
    a0: int,
    tri: int,  # 1: one set, pairs a <= b give D[a, b] and D[b, a]; 0: two sets, D[a, b] only
    D: wp.array2d(dtype=wp.float64),  # (n_rows, n_cols)
):
    al, b = wp.tid()
    a = a0 + al
    if tri != 0 and b < a:
        return
    both = tri != 0 and b != a
    P = q_ab.shape[0]
    V = q_ab.shape[1]
    best_ab = wp.float64(1.0e30)
    best_ba = wp.float64(1.0e30)
    for p in range(P):
        # float64 sums: the 66 float32 view distances add without further rounding
        s_ab = wp.float64(0.0)
        for v in range(V):
            s_ab += wp.float64(dist[al, b, q_ab[p, v]])
        best_ab = wp.min(best_ab, s_ab)
        if both:
            s_ba = wp.float64(0.0)
            for v in range(V):
                s_ba += wp.float64(dist[al, b, q_ba[p, v]])
            best_ba = wp.min(best_ba, s_ba)
    D[a, b] = best_ab
    if both:
        D[b, a] = best_ba


# ----------------------------------------------------------------------------- host side

def _check_H(H, name: str = "H") -> np.ndarray:
    H = np.asarray(H)
    if H.ndim != 3:
        raise ValueError(f"{name} must be (N, V, K) histograms, got shape {H.shape}")
    if not (np.issubdtype(H.dtype, np.floating) or np.issubdtype(H.dtype, np.integer)) or H.dtype == bool:
        raise ValueError(f"{name} must hold real numbers, got dtype {H.dtype}")
    H = np.ascontiguousarray(H, dtype=np.float32)  # no copy when already so
    if not np.all(np.isfinite(H)):
        raise ValueError(f"{name} contains NaN or inf (or values beyond float32 range)")
    if H.size and H.min() < 0:
        raise ValueError(f"{name} must be non-negative histograms, got a minimum of {float(H.min())}")
    return H


def _check_sets(H, H_b):
    """Validated float32 ``H`` and ``H_b`` (``None`` stays ``None``: the one-set case)."""
    H = _check_H(H)
    if H_b is None:
        return H, None
    H_b = _check_H(H_b, "H_b")
    if H_b.shape[1] != H.shape[1]:
        raise ValueError(f"H_b has {H_b.shape[1]} views a shape but H has {H.shape[1]}: the sets must agree")
    if H_b.shape[2] != H.shape[2]:
        raise ValueError(f"H_b has {H_b.shape[2]} words a view but H has {H.shape[2]}: the sets must agree")
    return H, H_b


def _check_perms(perms, V: int) -> np.ndarray:
    P = np.asarray(perms)
    if P.ndim != 2 or P.shape[1] != V or P.shape[0] < 1:
        raise ValueError(f"perms must be (P, {V}) with P >= 1, got shape {P.shape}")
    if not np.issubdtype(P.dtype, np.integer):
        raise ValueError(f"perms must be integer view indices, got dtype {P.dtype}")
    if P.min() < 0 or P.max() >= V:
        raise ValueError(f"perms must index views 0..{V - 1}, got {int(P.min())}..{int(P.max())}")
    return P.astype(np.int64)


def view_distance_matrix(H_a, H_b) -> np.ndarray:
    """View distances between every view of one shape and every view of another.

    Parameters
    ----------
    H_a : (Va, K) float
        Word histograms (non-negative) of the first shape's views.
    H_b : (Vb, K) float
        Those of the second shape.

    Returns
    -------
    Dv : (Va, Vb) float64
        ``1 - sum_k min(H_a[v], H_b[u]) / max(sum H_a[v], sum H_b[u])``; 0 when
        both views are empty, 1 when exactly one is.
    """
    A = np.asarray(H_a, dtype=np.float64)
    B = np.asarray(H_b, dtype=np.float64)
    if A.ndim != 2 or B.ndim != 2 or A.shape[1] != B.shape[1]:
        raise ValueError(f"H_a, H_b must be (Va, K), (Vb, K) with the same K, got {A.shape}, {B.shape}")
    if (A.size and A.min() < 0) or (B.size and B.min() < 0):
        raise ValueError("histograms must be non-negative")
    inter = np.empty((A.shape[0], B.shape[0]))
    step = max(1, (1 << 22) // max(1, B.size))  # bound the (rows, Vb, K) temporary
    for i in range(0, A.shape[0], step):
        inter[i:i + step] = np.minimum(A[i:i + step, None, :], B[None, :, :]).sum(-1)
    m = np.maximum(A.sum(1)[:, None], B.sum(1)[None, :])
    with np.errstate(invalid="ignore", divide="ignore"):
        Dv = np.where(m > 0, 1.0 - inter / np.where(m > 0, m, 1.0), 0.0)
    return np.clip(Dv, 0.0, 1.0)


def clock_match_reference(H, perms, H_b=None) -> np.ndarray:
    """Plain numpy clock matching, the definition written out (slow; for tests and small N).

    Parameters
    ----------
    H : (Na, V, K) float
        Per-shape, per-view word histograms.
    perms : (P, V) int
        View correspondences to try.
    H_b : (Nb, V, K) float, optional
        A second set of shapes; omitted: ``H`` against itself.

    Returns
    -------
    D : (Na, Nb) float64
        ``D[a, b] = min_p sum_v dist(H[a, v], H_b[b, perms[p, v]])`` (``H_b = H``
        when omitted, ``Nb = Na``).
    """
    H, H_b = _check_sets(H, H_b)
    H = H.astype(np.float64)
    H_b = H if H_b is None else H_b.astype(np.float64)
    perms = _check_perms(perms, H.shape[1])
    D = np.empty((H.shape[0], H_b.shape[0]))
    rows = np.arange(H.shape[1])
    for a in range(H.shape[0]):
        for b in range(H_b.shape[0]):
            Dv = view_distance_matrix(H[a], H_b[b])
            D[a, b] = Dv[rows[None, :], perms].sum(1).min()
    return D


def view_blocks(perms, V: int | None = None):
    """Group views into the blocks inside which ``perms`` pairs them.

    Parameters
    ----------
    perms : (P, V) int
    V : int, optional
        Number of views (default ``perms.shape[1]``).

    Returns
    -------
    blocks : list of (s_b,) int64 arrays
        The connected components of the graph ``v -- perms[p, v]``, each sorted.
    """
    perms = np.asarray(perms)
    V = perms.shape[1] if V is None else V
    perms = _check_perms(perms, V)
    parent = np.arange(V)

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for v, u in zip(np.tile(np.arange(V), perms.shape[0]), perms.ravel()):
        rv, ru = find(v), find(u)
        if rv != ru:
            parent[max(rv, ru)] = min(rv, ru)
    roots = np.array([find(v) for v in range(V)])
    return [np.flatnonzero(roots == r) for r in np.unique(roots)]


class _Plan:
    """Host-side preparation shared by the Warp and OpenCL launchers.

    ``Na`` row shapes against ``Nb`` column shapes; ``cross`` is False for one
    set against itself (``Nb = Na``, only pairs ``a <= b`` formed).
    """

    def __init__(self, Na: int, Nb: int, cross: bool, V: int, K: int, perms: np.ndarray, block):
        self.Na, self.Nb, self.cross, self.V, self.K = Na, Nb, cross, V, K
        self.blocks = view_blocks(perms, V)
        sizes = np.array([len(b) for b in self.blocks])
        self.qoffs = np.concatenate([[0], np.cumsum(sizes**2)[:-1]]).astype(np.int64)
        self.Q = int((sizes**2).sum())
        blk_of = np.empty(V, np.int64)
        pos = np.empty(V, np.int64)
        for i, b in enumerate(self.blocks):
            blk_of[b] = i
            pos[b] = np.arange(len(b))
        s_of = sizes[blk_of]
        q = lambda v, u: self.qoffs[blk_of[v]] + pos[v] * s_of[v] + pos[u]  # noqa: E731
        vv = np.broadcast_to(np.arange(V), perms.shape)
        self.q_ab = np.ascontiguousarray(q(vv, perms), np.int32)  # (P, V)
        self.q_ba = np.ascontiguousarray(q(perms, vv), np.int32)  # u = perms[p, v] in row a, v in row b
        # per block: columns of the k-major copies (made on the device), in groups of 4
        self.C4a = [(Na * len(b) + 3) // 4 for b in self.blocks]
        self.C4b = [(Nb * len(b) + 3) // 4 for b in self.blocks] if cross else self.C4a
        if block is None:
            block = max(1, _PAIR_BUFFER // max(1, Nb * self.Q))
        if isinstance(block, (bool, np.bool_)) or not isinstance(block, (int, np.integer)) or block < 1:
            raise ValueError(f"block must be a positive int (shapes per row chunk), got {block!r}")
        self.block = int(min(block, Na))
        self.tri = 0 if cross else 1

    def chunks(self):
        for a0 in range(0, self.Na, self.block):
            yield a0, min(self.Na, a0 + self.block)

    def grid(self, bi: int, a0: int, a1: int):
        """Row/column group ranges and the flat thread count for block ``bi``."""
        s = len(self.blocks[bi])
        rg0 = (a0 * s) // 4
        n_rg = (a1 * s + 3) // 4 - rg0
        # one set: columns of shapes before a0 pair only with rows below the diagonal
        cg0 = 0 if self.cross else rg0
        n_cg = self.C4b[bi] - cg0
        SR = (n_rg + _TILE - 1) // _TILE
        SC = (n_cg + _TILE - 1) // _TILE
        return s, rg0, n_rg, cg0, n_cg, SR * SC * _TILE * _TILE


def clock_match(H, perms, *, H_b=None, device=None, block=None) -> np.ndarray:
    """Clock-matching distances of shapes described by per-view histograms: all pairs, or query vs set.

    Parameters
    ----------
    H : (Na, V, K) float
        Non-negative word histograms, one per shape and view (converted to
        float32: word counts are exact).
    perms : (P, V) int
        ``perms[p, v]`` is the view of the second shape compared with view
        ``v`` of the first under correspondence ``p``.
    H_b : (Nb, V, K) float, optional
        A second set (same ``V`` and ``K``): every shape of ``H`` against
        every shape of ``H_b``, ``Na * Nb`` shape pairs.  Omitted: all pairs
        of ``H`` (``Na^2 / 2`` pairs formed, both orders read off them).
    device : None or str
        ``"cpu"``, ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``.
    block : int, optional
        Shapes of ``H`` per row chunk; the device holds a ``(block, Nb, Q)``
        float32 buffer (``Q`` = sum of squared view-block sizes, 1332 for
        CM-BOF).  Default: as many as fit in 512 MiB.

    Returns
    -------
    D : (Na, Nb) float64
        ``D[a, b] = min_p sum_v dist(H[a, v], H_b[b, perms[p, v]])`` with
        ``H_b = H`` when omitted (see the module docstring), accumulated in
        float32.  One set: symmetric when ``perms`` is closed under inverses
        (a group).  ``clock_match(H, perms, H_b=B)`` equals the block
        ``[:Na, Na:]`` of ``clock_match(concatenate([H, B]), perms)`` bit for
        bit: the same float32 intersections and the same summation order.
    """
    H, H_b = _check_sets(H, H_b)
    Na, V, K = H.shape
    Nb = Na if H_b is None else H_b.shape[0]
    perms = _check_perms(perms, V)
    dev = resolve_device(device)
    if Na == 0 or Nb == 0 or K == 0:
        return np.zeros((Na, Nb))  # no words: every view is empty and matches every other
    plan = _Plan(Na, Nb, H_b is not None, V, K, perms, block)
    if dev.is_warp:
        D = _clock_warp(H, H_b, plan, dev)
    else:
        D = _clock_opencl(H, H_b, plan, dev)
    return D.astype(np.float64)


def _clock_warp(H: np.ndarray, H_b, plan: _Plan, dev: Device) -> np.ndarray:
    name = dev.warp_name

    def gather(Hn, C4):
        # on the CPU the kernels read the caller's array in place
        Hw = wp.array(Hn, dtype=wp.float32, device=name, copy=name != "cpu")
        XT, sums = [], []
        for bi, b in enumerate(plan.blocks):
            XT.append(wp.empty((plan.K, C4[bi]), dtype=wp.vec4, device=name))
            sums.append(wp.empty(4 * C4[bi], dtype=wp.float32, device=name))
            views = wp.array(b.astype(np.int32), dtype=wp.int32, device=name)
            wp.launch(_gather_kernel, dim=C4[bi], inputs=[Hw, views, XT[bi], sums[bi]], device=name)
        return XT, sums

    XTa, sums_a = gather(H, plan.C4a)
    XTb, sums_b = (XTa, sums_a) if H_b is None else gather(H_b, plan.C4b)
    q_ab = wp.array(plan.q_ab, dtype=wp.int32, device=name)
    q_ba = wp.array(plan.q_ba, dtype=wp.int32, device=name)
    D = wp.zeros((plan.Na, plan.Nb), dtype=wp.float64, device=name)
    buf = wp.empty((plan.block, plan.Nb, plan.Q), dtype=wp.float32, device=name)
    for a0, a1 in plan.chunks():
        for bi in range(len(plan.blocks)):
            s, rg0, n_rg, cg0, n_cg, threads = plan.grid(bi, a0, a1)
            wp.launch(
                _minsum_kernel,
                dim=threads,
                inputs=[XTa[bi], sums_a[bi], XTb[bi], sums_b[bi], s, plan.Nb, plan.tri, a0, a1,
                        rg0, n_rg, cg0, n_cg, int(plan.qoffs[bi]), plan.Q, buf],
                device=name,
            )
        wp.launch(_reduce_kernel, dim=(a1 - a0, plan.Nb), inputs=[buf, q_ab, q_ba, a0, plan.tri, D],
                  device=name)
    return D.numpy()


def _clock_opencl(H: np.ndarray, H_b, plan: _Plan, dev: Device) -> np.ndarray:
    import pyopencl as cl

    ctx, queue, _ = opencl_context(dev.index)
    acc = "double" if opencl_has_fp64(dev.index) else "float"
    prg = opencl_program(dev.index, "clockmatch.cl", ACC=acc)
    k_gather = cl.Kernel(prg, "gather")
    k_minsum = cl.Kernel(prg, "minsum")
    k_reduce = cl.Kernel(prg, "reduce_perms")
    mf = cl.mem_flags
    V, P = plan.V, plan.q_ab.shape[0]
    i32 = np.int32

    def ro(x):
        return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(x))

    def gather(Hn, C4):
        Hb = ro(Hn)
        XT, sums = [], []
        for bi, b in enumerate(plan.blocks):
            cols = 4 * C4[bi]
            XT.append(cl.Buffer(ctx, mf.READ_WRITE, size=plan.K * cols * 4))
            sums.append(cl.Buffer(ctx, mf.READ_WRITE, size=cols * 4))
            cl.enqueue_fill_buffer(queue, XT[bi], np.float32(0), 0, plan.K * cols * 4)
            cl.enqueue_fill_buffer(queue, sums[bi], np.float32(0), 0, cols * 4)
            views = ro(b.astype(np.int32))
            k_gather(queue, (Hn.shape[0] * len(b),), None, Hb, views, i32(len(b)), i32(V), i32(plan.K),
                     i32(cols), XT[bi], sums[bi])
        return XT, sums

    XTa, sums_a = gather(H, plan.C4a)
    XTb, sums_b = (XTa, sums_a) if H_b is None else gather(H_b, plan.C4b)
    q_ab, q_ba = ro(plan.q_ab), ro(plan.q_ba)
    buf = cl.Buffer(ctx, mf.READ_WRITE, size=max(4, plan.block * plan.Nb * plan.Q * 4))
    Dh = np.zeros((plan.Na, plan.Nb), np.float64 if acc == "double" else np.float32)
    Db = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=Dh)
    for a0, a1 in plan.chunks():
        for bi in range(len(plan.blocks)):
            s, rg0, n_rg, cg0, n_cg, threads = plan.grid(bi, a0, a1)
            k_minsum(
                queue, (threads,), None, XTa[bi], sums_a[bi], XTb[bi], sums_b[bi], i32(plan.K),
                i32(plan.C4a[bi]), i32(plan.C4b[bi]), i32(s), i32(plan.Nb), i32(plan.tri), i32(a0), i32(a1),
                i32(rg0), i32(n_rg), i32(cg0), i32(n_cg), i32(plan.qoffs[bi]), i32(plan.Q), buf,
            )
        k_reduce(queue, (a1 - a0, plan.Nb), None, buf, q_ab, q_ba, i32(P), i32(V), i32(plan.Nb), i32(plan.Q),
                 i32(a0), i32(plan.tri), Db)
    cl.enqueue_copy(queue, Dh, Db)
    queue.finish()
    return Dh
