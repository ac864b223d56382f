"""Geodesic propagation on triangle meshes: Warp kernels, their OpenCL twin and the launchers.

Data: a triangle mesh ``V (n, 3) float64``, ``F (m, 3) int64`` and a batch of
source groups; result: a ``(batch, n) float32`` block of distances (each row
the distance to the nearest vertex of that row's source group).

The local update (the same code in Warp and in ``cl/geodesic.cl``)
-------------------------------------------------------------------
For a triangle ``(v, a, b)`` the update of ``v`` from the distances ``da, db``
is a *point-source* (circular wavefront) update: the triangle is laid in the
plane with ``a = (0, 0)``, ``b = (c, 0)``, ``v = (x, y)``, ``y > 0``; the
virtual source ``s`` is the point below the edge at distance ``da`` from
``a`` and ``db`` from ``b`` (two circles intersected), and ``d(v) = |v - s|``
when the segment ``s -> v`` crosses the edge ``[a, b]``; otherwise the
triangle gives nothing and the two edge updates ``da + |va|``, ``db + |vb|``
(always evaluated) carry the front through the vertex.  This is the update of
Novotni & Klein (2002) with the source re-derived from the two distances in
each triangle's unfolding instead of being stored.  Compared with the
Kimmel–Sethian planar-wavefront update it is exact whenever ``da`` and ``db``
are exact distances from one point in a flat (developable) region, so no
special source initialisation is needed (the 1-ring is exact through the edge
updates, the rest follows), and obtuse triangles need no splitting: a ray that
misses the opposite edge simply falls back to the edge updates, and the
neighbouring triangle whose edge it does cross gives the value.  On curved
regions the two distances come from slightly different virtual sources; the
resulting error is what the benchmark reports (see ``bench/bench_geodesics.py``:
0.2–0.3% mean relative error against exact geodesics on a regular icosphere
and on a decimated, irregular tube).  A row whose source group has several
vertices mixes their fronts where they meet, and the reconstructed source is
then neither (values there up to several percent low): the API marches group
members one at a time and takes the minimum; only the edge-graph mode
(``tri=0``, exact min-plus) marches a group at once.

``tri=0`` keeps only the edge updates: the result is then the edge-graph
(Dijkstra) metric.

Two schedules iterate the update to its fixed point (a value changes only if
it drops by more than ``rtol`` relative, ``rtol`` = ``TOL.geodesic_rtol``):

``march``
    one thread per source row runs a label-correcting, heap-ordered march
    (Dijkstra order with re-insertion when a value later improves, since the
    point-source update is not strictly causal).  Work-efficient: the path for
    the single-threaded Warp CPU backend and for OpenCL (PoCL spreads the rows
    over the cores; on the Warp CPU the launcher splits the rows over a few
    Python threads, since Warp releases the GIL during a CPU launch).
    Scratch: an indexed binary heap per row.  Measured re-insertions: under
    0.01% of pops.
``sweep``
    the block-based fast iterative method of Fu, Kirby & Whitaker (2011/2013),
    for the GPU: vertices are ordered along a Morton curve and cut into blocks
    of ``BLOCK`` (one CUDA warp); each sweep builds a work list of the
    (row, block) pairs next to a block that changed in the previous sweep, and
    persistent threads update only those, ``inner`` times in place, so
    converged regions cost nothing; inside a visited block only cells one of
    whose inputs changed in this or the previous sweep are recomputed (a
    per-cell stamp written by the neighbour that changed, re-read every inner
    iteration).  A numpy emulation of the lock-step schedule (inner = 4,
    delta = 3 edges; 10k-vertex sphere and tube) gives 29–44 sweeps and 9–11
    triangle evaluations per corner and source, against 40 when whole blocks
    are recomputed and 100–155 for plain Jacobi sweeps until nothing changes.  A value is committed only below a
    threshold that grows by ``delta_edges`` mean edge lengths per sweep
    (Meyer & Sanders' Delta-stepping buckets): without it fronts run ahead
    along hop counts and every block is corrected many times; a block holding
    values above the threshold stays on the work list.  The host reads the
    work-list length only every ``check_every`` sweeps (no other syncs).
    The earlier GPU schedule: one lane a vertex, layout ``(row, vertex)``.
``lanes``
    the same block fast iterative method with the layout transposed to
    ``(vertex, row)``: a CUDA warp's 32 lanes are 32 source rows (a *group*,
    consecutive in the Morton order, so their fronts are close) and walk the
    32 vertices of one block together.  Every topology read is one broadcast
    (corners packed as ``(a, b)`` int pairs and ``(c, x, y, la)`` quads), every
    distance read ``D[a, r0:r0 + 32]`` one coalesced 128-byte line, and all
    lanes run the same corner loop.  Inside a visited block each lane runs
    Gauss-Seidel passes in Morton order, alternating direction, and stops at
    its first pass without a change (Fu-Kirby-Whitaker's iterate-the-block-
    to-convergence, capped at ``inner``); cells are re-evaluated only when an
    input changed since they were last looked at (dirty ticks = sweep x 64 +
    pass).  The work list is per (group, block), 32x shorter than ``sweep``'s;
    the two launches of a sweep are recorded once and replayed.  Measured on
    the Warp CPU (128 rows sourced as all pairs does, 10k-vertex sphere and
    tube, inner 2–4, delta 2): 48–78 sweeps and 6.7–8.7 triangle evaluations
    per corner and row, where ``sweep`` needs 83–134 sweeps.  On an NVIDIA H200
    all pairs took 118–122 ms of kernel time at n = 10k (``sweep``: 235–286 ms)
    and 12.5–13.4 ms at n = 2–2.5k (17–21 ms), the same distances to 1e-6, so
    ``auto`` on CUDA picks it (``CUDA_AUTO_SCHEDULE``); batches smaller than
    ``LANES_MIN_ROWS`` run ``sweep`` (32 rows a warp leave most of the GPU idle
    for a handful of rows; ``sweep`` was faster there on 2k-vertex meshes).

``block``
    for a handful of rows (farthest-point sampling): one thread block of
    ``BLOCK_THREADS`` per row does the whole propagation in one launch, no work
    lists and no host round trips.  Thread ``t`` owns a contiguous Morton range
    of the row (``BLOCK_CONTIGUOUS``) and runs Gauss-Seidel over it in place,
    alternating direction, until a local pass changes nothing (at most
    ``inner``; dirty ticks as in ``lanes``, Delta-stepping threshold as in
    ``sweep``); then a block-wide barrier (``WP_TILE_SYNC``), and the row stops
    after a pass in which no thread changed anything.  Passes are capped
    (``BLOCK_MAX_PASSES``; RuntimeError when hit).  Lock-step emulation of 256
    threads (one row, 10k-vertex sphere and tube, inner 4, delta 4): 21-38
    passes, 6-9 triangle evaluations per corner; strided vertices (``t``,
    ``t + 256``, ...) need 94-262 passes at inner 1.  ``auto`` does not pick it
    unless ``BLOCK_SCHEDULE_MAX_ROWS`` > 0: measured on an NVIDIA H200 it takes
    about 15 ms a row of a 10k-vertex tube, ``sweep`` about 4 ms.

All converge to the same fixed point up to ``rtol``-sized differences in the
order of relaxation; ``march`` on Warp and on OpenCL run the same operations in
the same order and agree to float32 rounding.  On a GPU, ``sweep`` and
``lanes`` are not bit-reproducible: the blocks of one sweep race on their
halos (monotone updates, so the fixed point is the same), and values differ by
``rtol``-sized steps between runs and batch compositions.

Farthest-point sampling (:meth:`Propagator.farthest`, used by
:func:`canonforms.canon.sampling.farthest_point_sampling` for accelerated MDS)
runs its one-row ``sweep`` batches back to back on the device: the running
minimum over the samples and its arg max (ties to the lowest caller index, as
``numpy.argmax``) are two small kernels, the next source is read on the device,
and on CUDA each sample is one captured graph whose convergence loop is a
conditional while node, so the host waits once, for the ``(k, n)`` result.
Same samples and rows as the row-by-row host loop (bit-identical on the Warp
CPU, where the loop condition is read on the host).

Output: :func:`propagate` (rows of given sources) and
:func:`propagate_all_pairs` write the caller-order result on the device with
one kernel (``BIG`` -> ``inf``, float32 or float64; all pairs sourced in
kernel order and symmetrised by the minimum in the same kernel), then copy it
to the host straight into the numpy result (or hand back the ``warp.array``);
on a GPU the host pages of a fresh result are touched while the sweeps run.

All kernels compute in float32 and use ``BIG = 1e30`` for "not reached";
launchers turn it into ``inf``.
"""

from __future__ import annotations

import math
import os
import threading
import types
from dataclasses import dataclass
from typing import Any

import numpy as np

from .device import Device, opencl_context, opencl_program, resolve_device, warp

__all__ = [
    "GeodesicTopology",
    "Propagator",
    "build_topology",
    "propagate",
    "propagate_all_pairs",
    "to_host",
    "BIG",
    "BLOCK",
]

wp = warp()

BIG = 1.0e30
#: vertices per sweep block: one CUDA warp, so the in-place inner iterations run in lock step
BLOCK = 32
#: source rows per work item of the ``lanes`` schedule: one CUDA warp, one lane a row
LANES = 32
#: dirty ticks per sweep in the ``lanes`` schedule (bounds ``inner``)
ITER = 64
#: what schedule="auto" runs on CUDA: "lanes" (NVIDIA H200, 2026-12-13, all n rows, kernel alone:
#: 118-122 ms at n = 10k, 12.5-13.4 ms at n = 2-2.5k) rather than "sweep" (235-286 ms and
#: 17-21 ms in the same run; bench/results/bench_geodesics_cuda_variants.md)
CUDA_AUTO_SCHEDULE = "lanes"
#: replay the ``check_every`` sweeps between two host checks as one captured CUDA graph
GRAPH_SWEEPS = True
#: run the ``sweep``/``lanes`` update kernels compiled with fast math on CUDA
FAST_MATH_ON_CUDA = True
#: farthest-point sampling on the device (:meth:`Propagator.farthest`) where one-row batches run
#: ``sweep``: the running minimum and its arg max stay on the device, the host waits once
DEVICE_FPS = True
#: ... and on CUDA one captured graph a sample, the convergence loop a device-side while loop
#: (a CUDA 12.4 conditional node)
DEVICE_FPS_GRAPH = True
#: register cap of the CUDA ``lanes`` kernel: None (the compiler's choice), 64, 96 or 128
LANES_MAX_REGISTERS = None
#: batches of at most this many (row, vertex) cells keep their device scratch and captured graph
#: for the next run of the same shape (single-source queries, farthest-point sampling)
WORKSPACE_CELLS = 1 << 22
#: with CUDA_AUTO_SCHEDULE = "lanes", batches of fewer rows run ``sweep``: in the same H200 run
#: sweep was faster below 2,048 rows on 2k-vertex meshes (4.1 vs 5.1 ms for 1 row, 5.7 vs 7.4 ms
#: for 256) and about even on 10k-vertex ones; lanes won at 2,048 rows on every mesh
LANES_MIN_ROWS = 1024
#: schedule="auto" on CUDA runs ``block`` for batches of at most this many rows; 0 = never (auto
#: keeps ``sweep``/``lanes``).  Measured off: farthest-point sampling with ``block`` 4/4 made
#: accelerated MDS of a 10k-vertex tube 163 / 316 ms (10 / 20 landmarks) against 57 / 97 ms with
#: ``sweep`` 4/4 (NVIDIA H200, session 4): about 15 ms a row against 4, one SM's warps cannot
#: hide the latency of the dependent loads
BLOCK_SCHEDULE_MAX_ROWS = 0
#: threads of the one thread block a row gets in the ``block`` schedule (CUDA; the Warp CPU runs
#: one unless ``warp.config.enable_cpu_blocks``, which emulates them as cooperative fibers)
BLOCK_THREADS = 256
#: ``block`` schedule: thread t owns the contiguous Morton range [t m, (t + 1) m) (True) or the
#: strided vertices t, t + BLOCK_THREADS, ... (False); lock-step emulation on 10k-vertex meshes:
#: contiguous ranges need 1.2-4x fewer passes (they are surface patches a front crosses in one pass)
BLOCK_CONTIGUOUS = True
#: ``block`` schedule: the cap on passes (None: 4 n + 64, Bellman-Ford's bound with room for the
#: rtol-sized re-improvements); a row that hits it raises RuntimeError
BLOCK_MAX_PASSES = None
_BIG = wp.constant(1.0e30)
_HALF_BIG = wp.constant(0.5e30)
_QUARTER_BIG = wp.constant(0.25e30)
_ITER = wp.constant(ITER)


# ============================================================================ host topology

@dataclass(frozen=True)
class GeodesicTopology:
    """Compact per-corner arrays of a mesh, in a locality-preserving vertex order.

    Vertex ``perm[i]`` of the input is vertex ``i`` of the kernels (``inv[perm[i]] == i``).
    Corner ``k`` is a triangle seen from its vertex ``cv[k]``, with the two
    other vertices ``ca[k]``, ``cb[k]`` and the planar layout ``a = (0, 0)``,
    ``b = (cc[k], 0)``, ``v = (cx[k], cy[k])``; ``la``/``lb`` are ``|va|``, ``|vb|``.
    ``ptr`` is the CSR of corners by ``cv``; ``rel_ptr``/``rel_k`` list, for each
    vertex ``u``, the corners whose ``a`` or ``b`` is ``u`` (what ``u`` relaxes).
    ``bptr``/``badj`` is the CSR of block adjacency (a block and every block it
    shares an edge with).  ``relv_ptr``/``relv`` list, for each vertex ``u``, the
    sorted distinct ``cv[k]`` over ``u``'s relax list: the vertices ``u``'s change
    can improve (every vertex sharing a non-degenerate face with ``u``), so a
    kernel can mark each of them once instead of once per corner.
    """

    n: int
    perm: np.ndarray
    inv: np.ndarray
    ptr: np.ndarray
    cv: np.ndarray
    ca: np.ndarray
    cb: np.ndarray
    cc: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    la: np.ndarray
    lb: np.ndarray
    rel_ptr: np.ndarray
    rel_k: np.ndarray
    nblk: int
    bptr: np.ndarray
    badj: np.ndarray
    relv_ptr: np.ndarray
    relv: np.ndarray

    @property
    def n_corners(self) -> int:
        return int(self.cv.shape[0])

    @property
    def nbytes(self) -> int:
        return int(sum(getattr(self, f).nbytes for f in (
            "ptr", "cv", "ca", "cb", "cc", "cx", "cy", "la", "lb", "rel_ptr", "rel_k", "bptr", "badj",
            "relv_ptr", "relv")))


def _stable_order(keys: np.ndarray, bound: int) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` of int keys in ``[0, bound)``, as intp.

    Sorts the unique composite keys ``key * len + position`` with numpy's
    (unstable, SIMD) sort, which gives exactly the stable order; int32
    composites where they fit.  About 10x faster than the stable argsort.
    """
    L = keys.shape[0]
    if L == 0 or bound * L >= 2**62:
        return np.argsort(keys, kind="stable")
    dt = np.int32 if bound * L < 2**31 else np.int64
    comp = keys.astype(dt)
    comp *= L
    comp += np.arange(L, dtype=dt)
    comp.sort()
    comp %= L
    return comp.astype(np.intp)


def _sorted_unique(a: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1-D int array (sorted), by a sort and a neighbour compare (numpy's
    hash-based unique was 10-20x slower on 100k keys)."""
    a = np.sort(a)
    if a.size > 1:
        keep = np.empty(a.shape, dtype=bool)
        keep[0] = True
        np.not_equal(a[1:], a[:-1], out=keep[1:])
        a = a[keep]
    return a


def _spread_bits(q: np.ndarray) -> np.ndarray:
    """Bits 0..9 of ``q`` moved to bits 0, 3, 6, ..., 27 (magic-number bit spreading)."""
    q = (q | (q << 16)) & 0x030000FF
    q = (q | (q << 8)) & 0x0300F00F
    q = (q | (q << 4)) & 0x030C30C3
    return (q | (q << 2)) & 0x09249249


def _morton_order(V: np.ndarray) -> np.ndarray:
    """Vertex order along a 3D Z-curve: consecutive vertices form compact surface patches."""
    # on coordinate rows: numpy's min/max down the short axis of (n, 3) are 10x slower
    X = np.ascontiguousarray(V.T)
    lo = X.min(axis=1)
    span = max(float((X.max(axis=1) - lo).max()), 1e-300)
    q = np.clip(((X - lo[:, None]) / span * 1023.0).astype(np.int64), 0, 1023).astype(np.int32)
    # bit b of axis a goes to bit 3 b + a (30 bits); equal codes keep the input order
    code = _spread_bits(q[0])
    code |= _spread_bits(q[1]) << 1
    code |= _spread_bits(q[2]) << 2
    return _stable_order(code, 1 << 30)


def build_topology(V: np.ndarray, F: np.ndarray, *, clamp: float = 1e-8,
                   reorder: bool = True) -> GeodesicTopology:
    """Precompute the corner arrays the kernels read (host, once per mesh).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Already validated (:func:`canonforms.canon.mesh.as_faces`).
    clamp : float
        Edges shorter than ``clamp`` times the mean edge length and triangles
        thinner than that get no triangle update (edge updates only), so a
        degenerate face cannot produce NaN.
    reorder : bool
        Renumber vertices along a Morton curve (memory locality, sweep blocks).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = V.shape[0]
    perm = _morton_order(V) if reorder else np.arange(n, dtype=np.int64)
    inv = np.empty(n, dtype=np.int64)
    inv[perm] = np.arange(n)
    Fp = inv.take(F)
    # a face with a repeated vertex has no area and only self edges worth nothing
    keep = (Fp[:, 0] != Fp[:, 1]) & (Fp[:, 1] != Fp[:, 2]) & (Fp[:, 0] != Fp[:, 2])
    if not keep.all():
        Fp = Fp[keep]
    m = Fp.shape[0]
    L = 3 * m
    # corner t (0, 1, 2) of face f is (v, a, b) = (f[t], f[t+1], f[t+2]); before sorting by v it
    # is corner j = t m + f, the order the stable sort by v breaks ties in
    f0, f1, f2 = (np.ascontiguousarray(Fp[:, t]) for t in range(3))  # intp: index the geometry
    Ft = Fp.T.astype(np.int32, order="C")  # the corner lists in the kernels' int32
    tv0, ta0 = Ft.ravel(), Ft[[1, 2, 0]].ravel()
    order = _stable_order(tv0, n)
    tv, ta = tv0.take(order), ta0.take(order)
    tb = Ft[[2, 0, 1]].ravel().take(order)
    # Geometry per face on coordinate rows, then permuted to the kernel order.  Bit-identical to
    # norm / einsum / cross on the (L, 3) corner vectors v - a, b - a (the earlier code): the
    # same float64 operations in the same order.  Corner t's b - a is the face edge
    # E[t] = f[t+2] - f[t+1]; its v - a is -E[t+2] (exact negation, so products and cross
    # components only change sign, and |v - a|, |v - b| are the other corners' |b - a|).
    X = np.ascontiguousarray(V.T) if not reorder else np.ascontiguousarray(V.take(perm, axis=0).T)
    P0, P1, P2 = X.take(f0, axis=1), X.take(f1, axis=1), X.take(f2, axis=1)
    E = np.empty((3, 3, m))  # (xyz, corner t, face)
    np.subtract(P2, P1, out=E[:, 0])
    np.subtract(P0, P2, out=E[:, 1])
    np.subtract(P1, P0, out=E[:, 2])
    s = E.reshape(3, L) ** 2
    c = s[0] + s[1]
    c += s[2]
    np.sqrt(c, out=c)
    c32 = c.astype(np.float32)
    la = np.concatenate([c32[2 * m:], c32[:m], c32[m:2 * m]]).take(order)
    lb = np.concatenate([c32[m:2 * m], c32[2 * m:], c32[:m]]).take(order)
    x = np.empty(L)
    y = np.empty(L)
    t1, t2 = s[0, :m], s[1, :m]  # scratch
    for t in range(3):
        a, b = E[:, (t + 2) % 3], E[:, t]  # v - a = -a, b - a = b
        xt, yt = x[t * m:(t + 1) * m], y[t * m:(t + 1) * m]
        # the earlier einsum("ij,ij->i") summed the products as (p0 + p2) + p1 from +0.0 (numpy
        # 2.4's unrolled loop, checked bit for bit here): the negated sum, 0 - d turning -0.0
        # into +0.0 as that did
        np.multiply(a[0], b[0], out=xt)
        xt += np.multiply(a[2], b[2], out=t1)
        xt += np.multiply(a[1], b[1], out=t1)
        np.subtract(0.0, xt, out=xt)
        # np.cross then norm: (c0^2 + c1^2) + c2^2
        np.multiply(a[1], b[2], out=yt)
        yt -= np.multiply(a[2], b[1], out=t1)
        yt *= yt
        np.multiply(a[2], b[0], out=t2)
        t2 -= np.multiply(a[0], b[2], out=t1)
        t2 *= t2
        yt += t2
        np.multiply(a[0], b[1], out=t2)
        t2 -= np.multiply(a[1], b[0], out=t1)
        t2 *= t2
        yt += t2
    np.sqrt(y, out=y)
    # the mean over the kernel order (np.mean's pairwise sum depends on the order)
    mean_len = float(np.mean(c.take(order))) if c.size else 1.0
    safe_c = np.where(c > 0, c, 1.0)
    x /= safe_c
    y /= safe_c
    thin = (c <= clamp * mean_len) | (y <= clamp * mean_len)
    # cc = 0 switches the triangle update off in the kernels (edge updates remain)
    c[thin] = 0.0

    def f32(a):
        return a.astype(np.float32).take(order)

    ptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(Fp.reshape(-1), minlength=n), out=ptr[1:])
    # relax lists: corner k is recomputed when its a or b vertex improves; entry j of
    # (ta, tb) in the stable order of its vertex, i.e. sorted by vertex * 2L + j (unique keys);
    # corner = j mod L
    kdt = np.int32 if n * 2 * L < 2**31 else np.int64
    rel = np.empty(2 * L, dtype=kdt)
    rel[:L] = ta
    rel[L:] = tb
    # every kept face at u has one corner with a = u and one with b = u: twice u's corners
    rel_ptr = 2 * ptr
    rel *= 2 * L
    rel += np.arange(2 * L, dtype=kdt)
    rel.sort()
    rel %= L
    # the distinct cv of u's relax list = the vertices sharing a kept face with u; that relation
    # is symmetric, so they are also the distinct a and b of u's own corners (pairs u n + v)
    kdt = np.int32 if n * n < 2**31 else np.int64
    uv = np.empty(2 * L, dtype=kdt)
    uv[:L] = tv
    uv[L:] = tv
    uv *= n
    uv[:L] += ta
    uv[L:] += tb
    uv = _sorted_unique(uv)
    relv = uv % n
    relv_ptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(uv // n, minlength=n), out=relv_ptr[1:])
    # block adjacency for the sweep schedule
    nblk = (n + BLOCK - 1) // BLOCK
    kdt = np.int32 if nblk * nblk < 2**31 else np.int64
    pairs = np.empty(L + nblk, dtype=kdt)
    np.floor_divide(tv0, BLOCK, out=pairs[:L], casting="unsafe")
    pairs[:L] *= nblk
    pairs[:L] += ta0 // BLOCK
    pairs[L:] = np.arange(nblk, dtype=kdt) * (nblk + 1)
    pairs = _sorted_unique(pairs)
    bdst = pairs % nblk
    bptr = np.zeros(nblk + 1, dtype=np.int32)
    np.cumsum(np.bincount(pairs // nblk, minlength=nblk), out=bptr[1:])
    i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
    return GeodesicTopology(
        n=n, perm=perm, inv=inv, ptr=ptr, cv=i32(tv), ca=i32(ta), cb=i32(tb),
        cc=f32(c), cx=f32(x), cy=f32(y), la=la, lb=lb,
        rel_ptr=rel_ptr, rel_k=i32(rel), nblk=nblk, bptr=bptr, badj=i32(bdst),
        relv_ptr=relv_ptr, relv=i32(relv),
    )


# ============================================================================ Warp kernels

@wp.func
def corner_value(da: float, db: float, c: float, x: float, y: float, la: float, lb: float,
                 tri: int) -> float:
    """Best value corner (v, a, b) offers v: two edge updates and the point-source update."""
    best = wp.min(da + la, db + lb)
    if tri != 0 and c > 0.0 and da < _HALF_BIG and db < _HALF_BIG:
        # source abscissa, written as a product so that da ~ db >> c keeps its digits
        sx = 0.5 * c + (da - db) * (da + db) / (2.0 * c)
        h2 = (da - sx) * (da + sx)
        if h2 >= 0.0:
            sy = -wp.sqrt(h2)
            # the segment s -> v meets the edge's line at xc = sx + t (x - sx), t = -sy / (y - sy)
            # in (0, 1] (y > 0 >= sy); 0 <= xc <= c is tested multiplied by y - sy > 0, where
            # xc (y - sy) = sx y - sy x: no division
            xn = sx * y - sy * x
            if xn >= 0.0 and xn <= c * (y - sy):
                dx = x - sx
                dy = y - sy
                best = wp.min(best, wp.sqrt(dx * dx + dy * dy))
    return best


@wp.func
def corner_value_h(da: float, db: float, c: float, x: float, y: float, la: float, lb: float,
                   h: float, tri: int) -> float:
    """:func:`corner_value` with ``h = 0.5 / c`` precomputed (no division; ``lanes``): the source
    abscissa differs from it by float32 rounding (about 1 ulp), not by method."""
    best = wp.min(da + la, db + lb)
    if tri != 0 and c > 0.0 and da < _HALF_BIG and db < _HALF_BIG:
        sx = 0.5 * c + (da - db) * (da + db) * h
        h2 = (da - sx) * (da + sx)
        if h2 >= 0.0:
            sy = -wp.sqrt(h2)
            xn = sx * y - sy * x
            if xn >= 0.0 and xn <= c * (y - sy):
                dx = x - sx
                dy = y - sy
                best = wp.min(best, wp.sqrt(dx * dx + dy * dy))
    return best


@wp.func
def heap_less(D: wp.array2d(dtype=float), r: int, u: int, w: int) -> bool:
    # ties broken by vertex id so that Warp and OpenCL pop in the same order
    du = D[r, u]
    dw = D[r, w]
    return du < dw or (du == dw and u < w)


@wp.func
def heap_sift_up(D: wp.array2d(dtype=float), heap: wp.array2d(dtype=wp.int32),
                 pos: wp.array2d(dtype=wp.int32), r: int, i0: int):
    i = i0
    v = heap[r, i]
    while i > 0:
        p = (i - 1) // 2
        q = heap[r, p]
        if heap_less(D, r, v, q):
            heap[r, i] = q
            pos[r, q] = i
            i = p
        else:
            break
    heap[r, i] = v
    pos[r, v] = i


@wp.func
def heap_sift_down(D: wp.array2d(dtype=float), heap: wp.array2d(dtype=wp.int32),
                   pos: wp.array2d(dtype=wp.int32), r: int, size: int):
    i = int(0)
    v = heap[r, 0]
    while True:
        ch = 2 * i + 1
        if ch >= size:
            break
        if ch + 1 < size:
            if heap_less(D, r, heap[r, ch + 1], heap[r, ch]):
                ch = ch + 1
        q = heap[r, ch]
        if heap_less(D, r, q, v):
            heap[r, i] = q
            pos[r, q] = i
            i = ch
        else:
            break
    heap[r, i] = v
    pos[r, v] = i


@wp.kernel
def march_kernel(
    src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
    ptr: wp.array(dtype=wp.int32), cv: wp.array(dtype=wp.int32),
    ca: wp.array(dtype=wp.int32), cb: wp.array(dtype=wp.int32),
    cc: wp.array(dtype=float), cx: wp.array(dtype=float), cy: wp.array(dtype=float),
    la: wp.array(dtype=float), lb: wp.array(dtype=float),
    rel_ptr: wp.array(dtype=wp.int32), rel_k: wp.array(dtype=wp.int32),
    tri: int, rtol: float,
    D: wp.array2d(dtype=float), heap: wp.array2d(dtype=wp.int32), pos: wp.array2d(dtype=wp.int32),
    npop: wp.array(dtype=wp.int32),
):
    r = wp.tid()
    n = D.shape[1]
    for v in range(n):
        D[r, v] = _BIG
        pos[r, v] = -1
    size = int(0)
    for s in range(src_ptr[r], src_ptr[r + 1]):
        v = src_idx[s]
        if pos[r, v] < 0:
            D[r, v] = 0.0
            heap[r, size] = v
            pos[r, v] = size
            heap_sift_up(D, heap, pos, r, size)
            size += 1
    pops = int(0)
    while size > 0:
        u = heap[r, 0]
        pos[r, u] = -1
        size -= 1
        pops += 1
        if size > 0:
            heap[r, 0] = heap[r, size]
            heap_sift_down(D, heap, pos, r, size)
        # every corner of u is re-evaluated, popped neighbours too: a vertex first reached by
        # an edge update is corrected by the triangle update of a later pop (this keeps flat
        # regions exact; skipping popped vertices costs 1e-4 relative there)
        for e in range(rel_ptr[u], rel_ptr[u + 1]):
            k = rel_k[e]
            w = cv[k]
            old = D[r, w]
            val = corner_value(D[r, ca[k]], D[r, cb[k]], cc[k], cx[k], cy[k], la[k], lb[k], tri)
            if val < old - rtol * old:
                D[r, w] = val
                i = pos[r, w]
                if i < 0:
                    # first reach, or a later improvement of a popped vertex (label correcting)
                    i = size
                    heap[r, i] = w
                    size += 1
                heap_sift_up(D, heap, pos, r, i)
    # pops / n - 1 = re-insertions per vertex: the price of the non-causal update
    npop[r] = pops


@wp.kernel
def sweep_seed_kernel(src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
                      block: int, D: wp.array2d(dtype=float), stamp: wp.array2d(dtype=wp.int32)):
    r = wp.tid()
    for s in range(src_ptr[r], src_ptr[r + 1]):
        v = src_idx[s]
        D[r, v] = 0.0
        stamp[r, v // block] = 1


@wp.func
def block_active(k: int, r: int, b: int, stamp: wp.array2d(dtype=wp.int32),
                 pend: wp.array2d(dtype=wp.int32), bptr: wp.array(dtype=wp.int32),
                 badj: wp.array(dtype=wp.int32)) -> int:
    # active: a neighbouring block (or itself) changed in the last sweep, or it has values
    # waiting for the threshold
    if pend[r, b] >= k - 1:
        return 1
    for e in range(bptr[b], bptr[b + 1]):
        if stamp[r, badj[e]] >= k - 1:
            return 1
    return 0


@wp.kernel
def sweep_worklist_kernel(kbuf: wp.array(dtype=wp.int32), chunk: int, stamp: wp.array2d(dtype=wp.int32),
                          pend: wp.array2d(dtype=wp.int32),
                          bptr: wp.array(dtype=wp.int32), badj: wp.array(dtype=wp.int32),
                          count: wp.array(dtype=wp.int32), items: wp.array(dtype=wp.int32)):
    # one thread per (row, chunk of blocks): one atomic per chunk, not per block
    r, ch = wp.tid()
    k = kbuf[0]
    nblk = stamp.shape[1]
    b0 = ch * chunk
    b1 = wp.min(b0 + chunk, nblk)
    m = int(0)
    for b in range(b0, b1):
        m += block_active(k, r, b, stamp, pend, bptr, badj)
    if m > 0:
        base = wp.atomic_add(count, k, m)
        for b in range(b0, b1):
            if block_active(k, r, b, stamp, pend, bptr, badj) != 0:
                items[base] = r * nblk + b
                base += 1


@wp.func
def sweep_threshold(delta: float, k: int) -> float:
    # Delta-stepping: values up to this distance may be committed in sweep k
    return wp.min(delta * float(k - 1), _QUARTER_BIG)


@wp.kernel
def sweep_advance_kernel(kbuf: wp.array(dtype=wp.int32)):
    # the sweep number lives on the device, so a sequence of sweeps is one replayable CUDA graph
    kbuf[0] = kbuf[0] + 1


@wp.kernel
def sweep_cond_kernel(kbuf: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), max_sweeps: int,
                      irow: wp.array(dtype=wp.int32), cond: wp.array(dtype=wp.int32),
                      sweeps: wp.array(dtype=wp.int32)):
    # the host loop's test on the device: go on while the last sweep had work and the cap is not
    # passed; at the stop, the row's sweep count (negative: stopped by the cap, not converged)
    k = kbuf[0]
    last = count[k - 1]
    if last != 0 and k <= max_sweeps:
        cond[0] = 1
    else:
        cond[0] = 0
        if last != 0:
            sweeps[irow[0]] = 2 - k
        else:
            sweeps[irow[0]] = k - 2


@wp.kernel
def fps_seed_kernel(chosen: wp.array(dtype=wp.int32), irow: wp.array(dtype=wp.int32),
                    inv: wp.array(dtype=wp.int32), block: int, D: wp.array2d(dtype=float),
                    stamp: wp.array2d(dtype=wp.int32)):
    # one thread: the sample of row irow (caller numbering) is the source of the one-row batch
    v = inv[chosen[irow[0]]]
    D[0, v] = 0.0
    stamp[0, v // block] = 1


@wp.kernel
def fps_row_kernel(K: wp.array2d(dtype=float), inv: wp.array(dtype=wp.int32), irow: wp.array(dtype=wp.int32),
                   chosen: wp.array(dtype=wp.int32), res: wp.array2d(dtype=wp.float64),
                   nearest: wp.array(dtype=float), best: wp.array(dtype=float)):
    # caller vertex j: the row into res (BIG -> inf, as emit_kernel), the running minimum over
    # the samples (-inf at a sample: never picked again) and its maximum.  The values are float32
    # ones, so the float32 minimum equals the host's float64 one.
    j = wp.tid()
    i = irow[0]
    d = K[0, inv[j]]
    val = d
    if d >= _HALF_BIG:
        val = float(wp.inf)
    res[i, j] = wp.float64(val)
    m = wp.min(nearest[j], val)
    if j == chosen[i]:
        m = -float(wp.inf)
    nearest[j] = m
    wp.atomic_max(best, 0, m)


@wp.kernel
def fps_pick_kernel(nearest: wp.array(dtype=float), best: wp.array(dtype=float),
                    irow: wp.array(dtype=wp.int32), chosen: wp.array(dtype=wp.int32)):
    # the next sample: the lowest caller index holding the maximum (numpy.argmax's tie rule);
    # chosen[i + 1] starts at n
    j = wp.tid()
    i = irow[0]
    if nearest[j] == best[0]:
        wp.atomic_min(chosen, i + 1, j)


@wp.kernel
def fps_next_kernel(irow: wp.array(dtype=wp.int32)):
    irow[0] = irow[0] + 1


@wp.kernel
def sweep_update_kernel(
    kbuf: wp.array(dtype=wp.int32), inner: int, block: int, nthreads: int, delta: float,
    count: wp.array(dtype=wp.int32), items: wp.array(dtype=wp.int32),
    ptr: wp.array(dtype=wp.int32),
    ca: wp.array(dtype=wp.int32), cb: wp.array(dtype=wp.int32),
    cc: wp.array(dtype=float), cx: wp.array(dtype=float), cy: wp.array(dtype=float),
    la: wp.array(dtype=float), lb: wp.array(dtype=float),
    relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32),
    tri: int, rtol: float,
    D: wp.array2d(dtype=float), stamp: wp.array2d(dtype=wp.int32), pend: wp.array2d(dtype=wp.int32),
    dirty: wp.array2d(dtype=wp.int32),
):
    t = wp.tid()
    k = kbuf[0]
    thresh = sweep_threshold(delta, k)
    n = D.shape[1]
    nblk = stamp.shape[1]
    total = count[k] * block
    j = t
    while j < total:
        item = items[j / block]
        r = item / nblk
        b = item - r * nblk
        v = b * block + j % block
        # a cell is recomputed only if an input changed in this or the previous sweep (or it
        # waits for the threshold): most cells of an active block are skipped.  The stamp is
        # re-read every inner iteration, so a change propagates inside the block within the
        # sweep; stamps are sweep numbers, not iteration numbers, so a write not yet visible
        # inside this launch is still seen by the next one.
        if v < n:
            changed = int(0)
            waiting = int(0)
            for it in range(inner):
                if dirty[r, v] >= k - 1:
                    old = D[r, v]
                    best = old
                    for q in range(ptr[v], ptr[v + 1]):
                        best = wp.min(best, corner_value(D[r, ca[q]], D[r, cb[q]], cc[q], cx[q], cy[q],
                                                         la[q], lb[q], tri))
                    if best < old - rtol * old:
                        if best < thresh:
                            D[r, v] = best
                            changed = 1
                            # every cell that reads v (its distinct neighbours) must look again
                            for e in range(relv_ptr[v], relv_ptr[v + 1]):
                                dirty[r, relv[e]] = k
                        else:
                            # Delta-stepping: a value beyond this sweep's threshold waits, so
                            # that fronts advance in distance order instead of along hop counts
                            waiting = 1
            # every writer stores the same k: the races are benign
            if changed != 0:
                stamp[r, b] = k
            if waiting != 0:
                pend[r, b] = k
                dirty[r, v] = k
        j += nthreads


@wp.func
def relax_cell(D: wp.array2d(dtype=float), dirty: wp.array2d(dtype=wp.int32), r: int, v: int, need: int,
               tick0: int, tick: int, thresh: float, rtol: float, tri: int,
               ptr: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
               lbh: wp.array(dtype=wp.vec2), relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32)):
    """One Gauss-Seidel visit of cell ``(r, v)`` in the ``lanes`` and ``block`` schedules:
    ``(moved, waiting, corner evaluations)``.

    ``D`` and ``dirty`` are indexed ``[row, vertex]``; ``lanes`` passes transposed views of its
    ``(vertex, row)`` arrays (same strides, so the same addresses as indexing them directly).
    The cell is looked at only if an input changed at tick ``need`` or later; a value that drops
    by more than ``rtol`` is committed below ``thresh`` (its distinct neighbours marked with
    ``tick``), else it waits for a later threshold (marked ``tick0``, the start of this pass).
    Corners packed: ``cab = (a, b)``, ``geo = (c, x, y, |va|)``, ``lbh = (|vb|, 0.5 / c)``: three
    loads a corner, not seven, and no division.
    """
    res = wp.vec3i(0, 0, 0)
    if dirty[r, v] >= need:
        old = D[r, v]
        best = old
        q0 = ptr[v]
        q1 = ptr[v + 1]
        res[2] = q1 - q0
        for q in range(q0, q1):
            ab = cab[q]
            gq = geo[q]
            bh = lbh[q]
            best = wp.min(best, corner_value_h(D[r, ab[0]], D[r, ab[1]], gq[0], gq[1], gq[2], gq[3], bh[0], bh[1],
                                               tri))
        if best < old - rtol * old:
            if best < thresh:
                D[r, v] = best
                res[0] = 1
                # one write per distinct neighbour (a corner list holds each twice)
                for e in range(relv_ptr[v], relv_ptr[v + 1]):
                    dirty[r, relv[e]] = tick
            else:
                # Delta-stepping: beyond this pass's threshold, wait for the next
                res[1] = 1
                if dirty[r, v] < tick0:
                    dirty[r, v] = tick0
    return res


# ---------------------------------------------------------------------------- lanes schedule
# Transposed layout D[v, r] (vertex, source row): a CUDA warp's 32 lanes are 32 source rows of
# one group and walk the same vertex of the same block together, so every topology read is one
# broadcast, every distance read D[ca, r0:r0+32] one coalesced 128-byte line, and all lanes run
# the same corner loop (no divergence from differing valences).


@wp.kernel
def lanes_seed_kernel(src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
                      block: int, lanes: int, D: wp.array2d(dtype=float),
                      stamp: wp.array2d(dtype=wp.int32)):
    r = wp.tid()
    for s in range(src_ptr[r], src_ptr[r + 1]):
        v = src_idx[s]
        D[v, r] = 0.0
        stamp[r / lanes, v / block] = 1


@wp.kernel
def lanes_update_kernel(
    kbuf: wp.array(dtype=wp.int32), inner: int, block: int, lanes: int, nwarps: int, batch: int, delta: float,
    count: wp.array(dtype=wp.int32), items: wp.array(dtype=wp.int32),
    ptr: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
    lbh: wp.array(dtype=wp.vec2),
    relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32),
    tri: int, rtol: float,
    D: wp.array2d(dtype=float), stamp: wp.array2d(dtype=wp.int32), pend: wp.array2d(dtype=wp.int32),
    dirty: wp.array2d(dtype=wp.int32), evals: wp.array(dtype=wp.int32),
):
    # D and dirty: transposed views [row, vertex] of the (vertex, row) arrays (see relax_cell);
    # every topology read in relax_cell is a broadcast (all lanes at the same vertex)
    # one warp (``lanes`` consecutive threads) per work item (group g, block b); lane = row
    t = wp.tid()
    k = kbuf[0]
    thresh = sweep_threshold(delta, k)
    lane = t % lanes
    w = t / lanes
    n = D.shape[1]
    nblk = stamp.shape[1]
    total = count[k]
    # dirty ticks: sweep * ITER + pass.  Pass 0 looks at every cell an input of which changed
    # since the start of the previous sweep; pass p > 0 only at cells changed during pass p - 1
    # or later (so a converged cell is not recomputed every pass); a lane stops at its first
    # pass without a change (local convergence, Fu-Kirby-Whitaker's block iteration)
    tick0 = k * _ITER
    ev = int(0)
    j = w
    while j < total:
        item = items[j]
        g = item / nblk
        b = item - g * nblk
        r = g * lanes + lane
        v0 = b * block
        v1 = wp.min(v0 + block, n)
        changed = int(0)
        waiting = int(0)
        if r < batch:
            it = int(0)
            while it < inner:
                need = (k - 1) * _ITER
                if it > 0:
                    need = tick0 + it - 1
                moved = int(0)
                for s in range(v1 - v0):
                    # Gauss-Seidel in Morton order, alternating direction: a front crosses the
                    # block in one or two passes instead of one vertex ring per pass
                    v = v0 + s
                    if it % 2 == 1:
                        v = v1 - 1 - s
                    c = relax_cell(D, dirty, r, v, need, tick0, tick0 + it, thresh, rtol, tri, ptr, cab, geo, lbh,
                                   relv_ptr, relv)
                    moved = wp.max(moved, c[0])
                    waiting = wp.max(waiting, c[1])
                    ev += c[2]
                if moved == 0:
                    break
                changed = 1
                it += 1
        # every writer stores the same k: the races are benign
        if changed != 0:
            stamp[g, b] = k
        if waiting != 0:
            pend[g, b] = k
        j += nwarps
    evals[t] = evals[t] + ev


#: the GPU update kernels compiled with fast math (approximate sqrt, flush to zero): CUDA only, so
#: the CPU march stays bit-equal to its OpenCL twin; on a GPU ``sweep``/``lanes`` results already
#: differ by rtol-sized steps between runs (racing halos), which the approximation stays below
sweep_update_kernel_fast = wp.kernel(sweep_update_kernel.func, module="unique", module_options={"fast_math": True})
lanes_update_kernel_fast = wp.kernel(lanes_update_kernel.func, module="unique", module_options={"fast_math": True})
#: the fast ``lanes`` kernel with a register cap (``__maxnreg__``), for occupancy: its memory
#: reads form long dependent chains (dirty tick -> corner -> two distances), whose latency only
#: more resident warps hide; ``LANES_MAX_REGISTERS`` picks one (None: the compiler's choice)
_LANES_CAPPED = {r: wp.kernel(lanes_update_kernel.func, module="unique", module_options={"fast_math": True},
                              cuda_max_registers=r) for r in (64, 96, 128)}


# ---------------------------------------------------------------------------- block schedule
# One thread block per source row runs the whole propagation in one launch: Gauss-Seidel passes
# over the row in place, a block-wide barrier after each, until a pass changes nothing.  No work
# lists and no host round trips: for a handful of rows (farthest-point sampling) a sweep's
# launch latency and work-list scan, not its update, were the cost.


@wp.func_native("WP_TILE_SYNC();")
def block_sync():
    """Block-wide barrier (Warp's own tile barrier): ``__syncthreads()`` on CUDA, a fiber yield
    on a CPU block emulated with ``warp.config.enable_cpu_blocks``, nothing for a one-thread
    CPU block.  On CUDA it also makes every global write before it visible to the block."""
    ...


@wp.kernel
def block_kernel(
    src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
    ptr: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
    lbh: wp.array(dtype=wp.vec2),
    relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32),
    tri: int, rtol: float, inner: int, delta: float, contiguous: int, max_passes: int,
    D: wp.array2d(dtype=float), dirty: wp.array2d(dtype=wp.int32), flag: wp.array2d(dtype=wp.int32),
    passes: wp.array(dtype=wp.int32), evals: wp.array(dtype=wp.int32),
):
    # r = row (one thread block), lane = thread in the block; every lane reaches every barrier
    # the same number of times (the loop exit reads one value after a barrier)
    r, lane = wp.tid()
    nl = wp.block_dim()
    n = D.shape[1]
    m = (n + nl - 1) / nl  # vertices a lane owns
    v = lane
    while v < n:
        D[r, v] = _BIG
        dirty[r, v] = -1
        v += nl
    if lane == 0:
        # flag[r, p % 3]: some lane changed (or holds a value waiting for the threshold) in pass p
        flag[r, 0] = 0
        flag[r, 1] = 0
        flag[r, 2] = 0
        evals[r] = 0
    block_sync()
    for s in range(src_ptr[r] + lane, src_ptr[r + 1], nl):
        u = src_idx[s]
        D[r, u] = 0.0
        # tick 0 (pass 0): the sources' neighbours are evaluated in pass 1
        for e in range(relv_ptr[u], relv_ptr[u + 1]):
            dirty[r, relv[e]] = 0
    block_sync()
    ev = int(0)
    p = int(1)
    while p <= max_passes:
        if lane == 0:
            # slot p + 1 was last read after the barrier of pass p - 2: free to clear
            flag[r, (p + 1) % 3] = 0
        thresh = wp.min(delta * float(p), _QUARTER_BIG)
        # dirty ticks: pass * ITER + local iteration.  Local iteration 0 looks at every cell an input
        # of which changed since the start of the previous pass; iteration i > 0 only at cells
        # changed during iteration i - 1 or later.  A lane iterates its own vertices (alternating
        # direction) until a local pass without a change, capped at ``inner`` (the block fast
        # iterative method's iterate-the-block-to-convergence, here inside one thread)
        tick0 = p * _ITER
        active = int(0)
        it = int(0)
        while it < inner:
            need = (p - 1) * _ITER
            if it > 0:
                need = tick0 + it - 1
            moved = int(0)
            for s in range(m):
                ss = s
                if it % 2 == 1:
                    ss = m - 1 - s
                v = lane + ss * nl
                if contiguous != 0:
                    v = lane * m + ss
                if v < n:
                    c = relax_cell(D, dirty, r, v, need, tick0, tick0 + it, thresh, rtol, tri, ptr, cab, geo, lbh,
                                   relv_ptr, relv)
                    moved = wp.max(moved, c[0])
                    active = wp.max(active, c[1])
                    ev += c[2]
            if moved == 0:
                break
            active = 1
            it += 1
        if active != 0:
            # every writer stores the same 1: the race is benign
            flag[r, p % 3] = 1
        block_sync()
        # all lanes read the same slot after the barrier: they leave the loop together
        if flag[r, p % 3] == 0:
            break
        p += 1
    wp.atomic_add(evals, r, ev)
    if lane == 0:
        # pass count; max_passes + 1 = did not converge
        passes[r] = p


#: the ``block`` kernel compiled with fast math (CUDA only; see the sweep twins above)
block_kernel_fast = wp.kernel(block_kernel.func, module="unique", module_options={"fast_math": True})


@wp.func
def emit_value(K: wp.array2d(dtype=float), transposed: int, i: int, v: int, symmetric: int,
               inv: wp.array(dtype=wp.int32)) -> float:
    if symmetric != 0:
        # all pairs in one batch, row r sourced at kernel vertex r: K is square in kernel order
        # and the minimum of both orders is the same expression in either layout
        vi = inv[i]
        return wp.min(K[vi, v], K[v, vi])
    if transposed != 0:
        return K[v, i]
    return K[i, v]


@wp.kernel
def emit_kernel(K: wp.array2d(dtype=float), transposed: int, row_map: wp.array(dtype=wp.int32),
                use_map: int, row0: int, inv: wp.array(dtype=wp.int32), symmetric: int,
                out: wp.array2d(dtype=Any)):
    # out[row_map[row0 + i] (or i), j] = distance from batch row i to caller vertex j, BIG -> inf;
    # generic in out's dtype (float32 or float64): Warp instantiates one kernel per dtype
    i, j = wp.tid()
    d = emit_value(K, transposed, i, inv[j], symmetric, inv)
    orow = i
    if use_map != 0:
        orow = row_map[row0 + i]
    if d >= _HALF_BIG:
        out[orow, j] = out.dtype(wp.inf)
    else:
        out[orow, j] = out.dtype(d)


@wp.kernel
def symmin_kernel(out: wp.array2d(dtype=Any)):
    # in place out <- minimum(out, out.T): each unordered pair owned by its upper-triangle thread
    i, j = wp.tid()
    if i < j:
        m = wp.min(out[i, j], out[j, i])
        out[i, j] = m
        out[j, i] = m


# ============================================================================ launchers

_TOPO_FIELDS = ("ptr", "cv", "ca", "cb", "cc", "cx", "cy", "la", "lb", "rel_ptr", "rel_k", "bptr", "badj")


class _WarpTopo:
    """The topology arrays uploaded once to one Warp device."""

    def __init__(self, topo: GeodesicTopology, device: str):
        self.device = device
        # relv_ptr / relv: the sweep schedules' dirty marking (one write per neighbour)
        for f in _TOPO_FIELDS + ("relv_ptr", "relv"):
            a = getattr(topo, f)
            if a.size == 0:  # a mesh with only degenerate faces: keep the arrays non-empty
                a = np.zeros(1, a.dtype)
            setattr(self, f, wp.array(a, dtype=wp.int32 if a.dtype == np.int32 else wp.float32,
                                      device=device))
        self.inv = wp.array(topo.inv.astype(np.int32), dtype=wp.int32, device=device)
        self._topo = topo
        self._packed = None

    def packed(self):
        """``(cab, geo, lbh)``: the corners as (a, b) int pairs, (c, x, y, la) float quads and
        (lb, 0.5 / c) pairs (``lanes``; ``0.5 / c`` is 0 where the triangle update is off)."""
        if self._packed is None:
            t = self._topo
            cab = np.ascontiguousarray(np.stack([t.ca, t.cb], 1), dtype=np.int32).reshape(-1, 2)
            geo = np.ascontiguousarray(np.stack([t.cc, t.cx, t.cy, t.la], 1), dtype=np.float32).reshape(-1, 4)
            with np.errstate(divide="ignore"):
                h = np.where(t.cc > 0, np.float32(0.5) / np.where(t.cc > 0, t.cc, np.float32(1)), 0)
            lbh = np.ascontiguousarray(np.stack([t.lb, h.astype(np.float32)], 1), dtype=np.float32).reshape(-1, 2)
            if cab.shape[0] == 0:  # a mesh with only degenerate faces: keep the arrays non-empty
                cab, geo, lbh = np.zeros((1, 2), np.int32), np.zeros((1, 4), np.float32), np.zeros((1, 2), np.float32)
            self._packed = (wp.array(cab, dtype=wp.vec2i, device=self.device),
                            wp.array(geo, dtype=wp.vec4, device=self.device),
                            wp.array(lbh, dtype=wp.vec2, device=self.device))
        return self._packed


class _CLTopo:
    """The topology arrays uploaded once to one OpenCL device."""

    def __init__(self, topo: GeodesicTopology, index: int):
        import pyopencl as cl

        self.ctx, self.queue, _ = opencl_context(index)
        mf = cl.mem_flags
        for f in _TOPO_FIELDS:
            a = getattr(topo, f)
            buf = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) if a.size else \
                cl.Buffer(self.ctx, mf.READ_ONLY, 4)
            setattr(self, f, buf)


def _source_csr(groups) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(groups, np.ndarray):
        # one source vertex per row: the all-pairs path, no per-row Python work
        idx = np.ascontiguousarray(groups.reshape(-1), dtype=np.int32)
        return np.arange(idx.size + 1, dtype=np.int32), idx
    sizes = np.fromiter((len(g) for g in groups), dtype=np.int64, count=len(groups))
    ptr = np.zeros(len(groups) + 1, dtype=np.int32)
    ptr[1:] = np.cumsum(sizes)
    idx = np.concatenate([np.asarray(g, dtype=np.int32) for g in groups]) if len(groups) else \
        np.zeros(0, dtype=np.int32)
    return ptr, np.ascontiguousarray(idx, dtype=np.int32)


#: per-schedule defaults of (inner, delta_edges): ``sweep`` 2/2 was the fastest of the grid
#: measured on an H100 (bench/results/bench_geodesics_cuda.md); ``lanes`` 2/2 was the fastest
#: of its grid on an H200 (1/2, 2/2, 4/2, 8/2, 4/1.5, 4/3, 8/4; bench_geodesics_cuda_variants.md)
_SCHEDULE_DEFAULTS = {"march": (1, 1.0), "sweep": (2, 2.0), "lanes": (2, 2.0), "block": (4, 4.0)}
#: ``block`` 4/4: the fewest triangle evaluations at 21-38 passes in a lock-step emulation of
#: 256 threads (one row, 10k-vertex sphere and tube; inner 8 without a threshold: 13-20 passes
#: but 12-16 evaluations per corner instead of 6-9); on an NVIDIA H200 about 15 ms a row of a
#: 10k-vertex tube, 3-4x `sweep` (see BLOCK_SCHEDULE_MAX_ROWS)
#: ``sweep`` defaults for batches of at most FEW_ROWS rows on CUDA (farthest-point sampling and
#: other single-row queries): a GPU that is mostly idle gains from fewer, longer sweeps.  One row
#: on an NVIDIA H100 (2026-12-13): 10k-vertex tube 3.62 ms at 4/4 vs 4.01 ms at 2/2, 10k sphere
#: 1.66 vs 1.78 ms (8/4: 4.40 / 1.85; 16/no threshold: 6.11 / 2.33)
FEW_ROWS, _FEW_ROWS_SWEEP = 32, (4, 4.0)


class Propagator:
    """Run the propagation kernels for one mesh on one device; topology uploaded once.

    Parameters
    ----------
    topo : GeodesicTopology
    device : str or Device
    schedule : {"auto", "march", "sweep", "lanes", "block"}
        ``block``: one thread block per row, one launch (small batches; CUDA,
        also runs on the Warp CPU).  ``auto``: on CUDA ``CUDA_AUTO_SCHEDULE`` (``lanes``, the fastest
        measured on a GPU; batches of fewer than ``LANES_MIN_ROWS`` rows run
        ``sweep``); ``march`` on the Warp CPU and
        on OpenCL.  The OpenCL twin implements ``march`` only.  ``sweep`` (one
        lane a vertex, row-major ``(row, vertex)`` layout) is the earlier GPU
        schedule.
    rtol : float
        A value is replaced only when it drops by more than ``rtol`` relative.
    inner : int, optional
        ``sweep``: in-place iterations per visited block; ``lanes``: the cap on
        Gauss-Seidel passes per visited block (a lane stops at its first pass
        without a change).  Default 2 for both (fastest measured on an H200 for
        ``lanes``, on an H100 for ``sweep``).
    check_every : int
        Sweeps between host reads of the work-list length.
    delta_edges : float, optional
        ``sweep``/``lanes``: the distance threshold grows by this many mean
        edge lengths per sweep (Delta-stepping buckets; larger = fewer sweeps,
        more corrections behind the front).  Default 2 for both.
    threads : int, optional
        Warp CPU ``march``: Python threads launching disjoint row ranges
        (default ``os.cpu_count()``).
    """

    def __init__(self, topo: GeodesicTopology, device=None, *, schedule: str = "auto",
                 rtol: float = 1e-6, inner: int | None = None, check_every: int = 8,
                 delta_edges: float | None = None, threads: int | None = None):
        self.topo = topo
        self.dev: Device = resolve_device(device)
        if schedule not in ("auto", "march", "sweep", "lanes", "block"):
            raise ValueError(f"schedule must be 'auto', 'march', 'sweep', 'lanes' or 'block', got {schedule!r}")
        #: auto on a GPU: batches of at most BLOCK_SCHEDULE_MAX_ROWS rows run ``block`` (read at run time)
        self.auto_block = schedule == "auto" and self.dev.is_warp and self.dev.name != "cpu"
        #: auto on a GPU: batches of fewer than LANES_MIN_ROWS rows run ``sweep`` (``lanes`` puts
        #: 32 rows on one warp, so a few rows would leave most of the GPU idle)
        self.auto_small = False
        if schedule == "auto":
            if self.dev.is_warp and self.dev.name != "cpu":
                schedule = CUDA_AUTO_SCHEDULE
                self.auto_small = schedule == "lanes"
            else:
                schedule = "march"
        if self.dev.is_opencl and schedule != "march":
            raise ValueError("the OpenCL twin implements schedule='march' only")
        self.schedule = schedule
        self._last_schedule = schedule
        self.rtol = float(rtol)
        self.check_every = int(check_every)
        self.threads = int(threads) if threads is not None else max(1, os.cpu_count() or 1)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads!r}")
        if self.check_every < 1:
            raise ValueError("check_every must be >= 1")
        le = topo.la[topo.la > 0]
        self._edge = float(le.mean()) if le.size else 1.0
        self._inner_arg, self._delta_arg = inner, delta_edges
        self.inner, self.delta_edges, self.delta = self._settings(schedule)
        if self.auto_small:
            self._settings("sweep")
        self._wtopo = _WarpTopo(topo, self.dev.name) if self.dev.is_warp else None
        self._cltopo = _CLTopo(topo, self.dev.index) if self.dev.is_opencl else None
        self._cl_march = None
        self._perm = None
        self._ws = None  # the kept sweep workspace (see _workspace)
        self._block_ws = None  # the kept ``block`` launch and scratch (see _run_block)
        self._ws_lock = threading.Lock()
        self.last_sweeps = 0
        self.last_block_visits = 0.0
        self.last_evals = None
        self._npop = None

    def _settings(self, schedule: str, rows: int | None = None) -> tuple[int, float, float]:
        """``(inner, delta_edges, delta)`` of a schedule: the arguments, else its defaults
        (for ``rows`` <= ``FEW_ROWS`` rows of ``sweep`` on CUDA, the few-rows defaults)."""
        d_inner, d_delta = _SCHEDULE_DEFAULTS[schedule]
        if schedule == "sweep" and rows is not None and rows <= FEW_ROWS and self.dev.name.startswith("cuda"):
            d_inner, d_delta = _FEW_ROWS_SWEEP
        inner = d_inner if self._inner_arg is None else self._inner_arg
        delta_edges = d_delta if self._delta_arg is None else self._delta_arg
        if not isinstance(inner, (int, np.integer)) or inner < 1:
            raise ValueError(f"inner must be an int >= 1, got {inner!r}")
        if schedule in ("lanes", "block") and inner >= ITER:
            raise ValueError(f"inner must be < {ITER} for schedule={schedule!r}, got {inner!r}")
        if not delta_edges > 0:
            raise ValueError(f"delta_edges must be > 0, got {delta_edges!r}")
        # the sweep threshold grows by delta per sweep (Meyer & Sanders' Delta-stepping buckets)
        return int(inner), float(delta_edges), float(delta_edges) * self._edge

    def schedule_for(self, rows: int) -> str:
        """The schedule a batch of ``rows`` source rows runs."""
        if self.auto_block and 0 < rows <= BLOCK_SCHEDULE_MAX_ROWS:
            return "block"
        if self.auto_small and rows < LANES_MIN_ROWS:
            return "sweep"
        return self.schedule

    @property
    def transposed(self) -> bool:
        """True when the last :meth:`run` returned ``(n, rows)`` (the ``lanes`` layout)."""
        return self._last_schedule == "lanes"

    @property
    def deterministic(self) -> bool:
        """Whether a row's values are bit-identical whatever the run and the batch it is in.

        ``march`` only: rows are independent, heap-ordered marches.  ``sweep``
        and ``lanes`` reach the same fixed point, but on a GPU the blocks of one
        sweep race on their halos, and ``lanes`` visits a block for all 32 rows
        of a group when one of them needs it, so values may differ by
        ``rtol``-sized steps between runs and batch compositions.
        """
        return self.schedule == "march"

    def last_pops(self) -> np.ndarray | None:
        """Heap pops per row of the last ``march`` batch (``n`` = no re-insertion)."""
        if self._npop is None:
            return None
        return self._npop.numpy() if hasattr(self._npop, "numpy") else self._npop

    # bytes of device scratch per (row, vertex) cell: what batch sizing divides by
    @property
    def bytes_per_cell(self) -> int:
        if self.schedule == "march":
            return 12  # D float32 + heap int32 + pos int32
        return 8 + 1  # D and the dirty stamps, plus block stamps and work-list items

    def run(self, groups, *, tri: bool = True):
        """Distances for one batch of source groups, in kernel (permuted) vertex order.

        Parameters
        ----------
        groups : sequence of sequences of int, or (k,) int array
            Kernel-order vertex ids; row ``r`` gets the distance to the nearest of
            ``groups[r]``; a 1-D array means one source per row.
        tri : bool
            False: edge updates only (edge-graph metric).

        Returns
        -------
        D : float32 ``warp.array`` on the device (Warp), or numpy array (OpenCL), with
            ``BIG`` where a vertex is not reached: ``(len(groups), n)``, or
            ``(n, k32)`` with ``k32`` = ``len(groups)`` rounded up to a multiple of
            ``LANES`` when :attr:`transposed` (column ``r`` is row ``r``).
        """
        sp, si = _source_csr(groups)
        if self.dev.is_opencl:
            return self._run_cl(sp, si, tri)
        sched = self.schedule_for(sp.shape[0] - 1)
        self._last_schedule = sched
        if sched == "march":
            return self._run_march(sp, si, tri)
        inner, _, delta = self._settings(sched, sp.shape[0] - 1)
        # the kept workspace (and its graph) serves one run at a time: runs of one Propagator
        # from several threads take turns
        with self._ws_lock:
            if sched == "block":
                return self._run_block(sp, si, tri, inner, delta)
            if sched == "lanes":
                return self._run_lanes(sp, si, tri, inner, delta)
            return self._run_sweep(sp, si, tri, inner, delta)

    def _run_march(self, sp, si, tri):
        t, d = self._wtopo, self.dev.name
        batch, n = sp.shape[0] - 1, self.topo.n
        D = wp.empty((batch, n), dtype=wp.float32, device=d)
        heap = wp.empty((batch, n), dtype=wp.int32, device=d)
        pos = wp.empty((batch, n), dtype=wp.int32, device=d)
        npop = wp.empty(batch, dtype=wp.int32, device=d)
        self._npop = npop
        sid = wp.array(si, dtype=wp.int32, device=d)

        def launch(a, b):
            # rows a..b-1: views of the batch arrays, the source CSR re-based to row a
            wp.launch(march_kernel, dim=b - a, device=d, inputs=[
                wp.array(sp[a:b + 1], dtype=wp.int32, device=d), sid,
                t.ptr, t.cv, t.ca, t.cb, t.cc, t.cx, t.cy, t.la, t.lb, t.rel_ptr, t.rel_k,
                int(tri), self.rtol, D[a:b], heap[a:b], pos[a:b], npop[a:b]])

        nthr = min(self.threads, batch) if self.dev.is_cpu else 1
        if nthr <= 1:
            launch(0, batch)
            return D
        # Warp runs a CPU launch on one thread but releases the GIL while it runs: launches on
        # disjoint row ranges from a few Python threads use the other cores
        from concurrent.futures import ThreadPoolExecutor

        cuts = np.linspace(0, batch, nthr + 1).astype(int)
        with ThreadPoolExecutor(nthr) as ex:
            list(ex.map(lambda i: launch(cuts[i], cuts[i + 1]), range(nthr)))
        return D

    def _persistent_threads(self, work: int) -> int:
        """Threads of a persistent launch: enough to fill the GPU once, at most one per work unit."""
        if self.dev.is_cpu:
            return BLOCK * 16
        sm = int(getattr(wp.get_device(self.dev.name), "sm_count", 0) or 132)
        nthreads = min(work, sm * 2048)
        return max(BLOCK, nthreads // BLOCK * BLOCK)

    def _fast(self, precise, fast):
        """The fast-math twin of an update kernel on CUDA (``FAST_MATH_ON_CUDA``), else ``precise``."""
        return fast if FAST_MATH_ON_CUDA and self.dev.name.startswith("cuda") else precise

    def _workspace(self, key, cells, make):
        """Device scratch of a sweep-schedule batch shape, with its recorded launches.

        Batches of at most ``WORKSPACE_CELLS`` cells keep theirs (the last shape only) for the
        next run of the same shape: farthest-point sampling and other single-row queries then
        reuse the arrays and the captured CUDA graph instead of allocating and capturing
        again.  Returns ``(ws, reused)``."""
        if cells <= WORKSPACE_CELLS and self._ws is not None and self._ws.key == key:
            return self._ws, True
        ws = make()
        ws.key, ws.graph = key, None
        self._ws = ws if cells <= WORKSPACE_CELLS else None
        return ws, False

    def _converge(self, ws, max_sweeps):
        """Host loop of the sweep schedules.

        ``ws.launches`` are the recorded launches of one sweep (work list, update, advance of
        the sweep number): the sweep number lives on the device (``ws.kbuf``), so the
        ``check_every`` sweeps between two host checks are the same launches every time.  On
        CUDA they are captured once as a CUDA graph and replayed (``GRAPH_SWEEPS``): one graph
        launch instead of 3 x ``check_every`` kernel launches, whose host cost (about 10 us
        each, 50-100 us for an unrecorded launch) was most of a sweep's time for small
        batches.  The work-list length is read every ``check_every`` sweeps.  Returns the
        counts of the sweeps run."""
        d = self.dev.name

        def block_of_sweeps():
            self._launch_sweeps(ws)

        run = block_of_sweeps
        if GRAPH_SWEEPS and d.startswith("cuda"):
            if ws.graph is None:
                with wp.ScopedCapture(device=d) as cap:
                    block_of_sweeps()
                ws.graph = cap.graph
            run = lambda: wp.capture_launch(ws.graph)  # noqa: E731
        k = 2
        while True:
            run()
            k += self.check_every
            last = int(ws.count[k - 1:k].numpy()[0])
            if last == 0 or k > max_sweeps:
                break
        if last != 0:
            raise RuntimeError(f"geodesic sweep did not converge in {max_sweeps} sweeps")
        c = ws.count[2:k].numpy()
        # report sweeps that did work (the trailing empty ones cost only the work-list scan)
        self.last_sweeps = int(np.count_nonzero(c))
        return c

    def _sweep_launches(self, ws, worklist_dim, chunk, update, update_dim, update_inputs):
        """The recorded launches of one sweep: work list, update, sweep-number advance."""
        d = self.dev.name
        return [
            wp.launch(sweep_worklist_kernel, dim=worklist_dim, device=d, record_cmd=True,
                      inputs=[ws.kbuf, chunk, ws.stamp, ws.pend, self._wtopo.bptr, self._wtopo.badj,
                              ws.count, ws.items]),
            wp.launch(update, dim=update_dim, device=d, record_cmd=True, inputs=update_inputs),
            wp.launch(sweep_advance_kernel, dim=1, device=d, inputs=[ws.kbuf], record_cmd=True),
        ]

    def _scratch(self, D, dirty, rows, nblk, max_sweeps):
        d = self.dev.name
        return types.SimpleNamespace(
            D=D, dirty=dirty,
            stamp=wp.zeros((rows, nblk), dtype=wp.int32, device=d),
            pend=wp.zeros((rows, nblk), dtype=wp.int32, device=d),
            items=wp.empty(rows * nblk, dtype=wp.int32, device=d),
            count=wp.zeros(max_sweeps + 2 + self.check_every, dtype=wp.int32, device=d),
            kbuf=wp.zeros(1, dtype=wp.int32, device=d))

    def _launch_sweeps(self, ws):
        """The ``check_every`` sweeps between two checks of the work list (recorded launches)."""
        for _ in range(self.check_every):
            for launch in ws.launches:
                launch.launch()

    @staticmethod
    def _reset_state(ws, dirty_tick):
        """Distances BIG, dirty ticks, stamps, counts, sweep number 2 (device work only, so it
        can be captured)."""
        ws.D.fill_(BIG)
        ws.dirty.fill_(dirty_tick)
        ws.stamp.zero_()
        ws.pend.zero_()
        ws.count.zero_()
        ws.kbuf.fill_(2)

    def _reset(self, ws, dirty_tick, sp, si):
        """Fresh state for a run (:meth:`_reset_state`) and its source CSR on the device."""
        self._reset_state(ws, dirty_tick)
        d = self.dev.name
        return wp.array(sp, dtype=wp.int32, device=d), wp.array(si, dtype=wp.int32, device=d)

    def _run_sweep(self, sp, si, tri, inner, delta):
        batch = sp.shape[0] - 1
        ws, max_sweeps = self._sweep_workspace(batch, tri, inner, delta)
        # dirty tick 1: every cell is evaluated the first time its block is visited
        spd, sid = self._reset(ws, 1, sp, si)
        wp.launch(sweep_seed_kernel, dim=batch, device=self.dev.name,
                  inputs=[spd, sid, BLOCK, ws.D, ws.stamp])
        c = self._converge(ws, max_sweeps)
        # block visits per row and block: the sweep schedule's work relative to one pass
        self.last_block_visits = float(c.sum()) / max(1, batch * self.topo.nblk)
        self.last_evals = None
        # a kept workspace is overwritten by the next run: hand back a copy
        return wp.clone(ws.D) if self._ws is ws else ws.D

    def _sweep_workspace(self, batch, tri, inner, delta):
        """The ``sweep`` scratch and recorded launches of a batch shape (kept, see
        :meth:`_workspace`), and the sweep cap."""
        t, d = self._wtopo, self.dev.name
        n, nblk = self.topo.n, self.topo.nblk
        # Bellman-Ford needs at most n rounds; rtol-sized re-improvements are bounded as well
        max_sweeps = 4 * n + 64
        # a work-list thread scans ``chunk`` blocks one after another (dependent reads): long
        # chunks for many rows (fewer atomics), one block a thread for a few rows (latency)
        chunk = max(1, min(32, (batch * nblk) // 32768))
        nchunk = (nblk + chunk - 1) // chunk
        nthreads = BLOCK * 64 if self.dev.is_cpu else self._persistent_threads(batch * nblk * BLOCK)

        def make():
            ws = self._scratch(wp.empty((batch, n), dtype=wp.float32, device=d),
                               wp.empty((batch, n), dtype=wp.int32, device=d), batch, nblk, max_sweeps)
            ws.launches = self._sweep_launches(
                ws, (batch, nchunk), chunk, update, nthreads, [
                    ws.kbuf, inner, BLOCK, nthreads, float(delta), ws.count, ws.items, t.ptr, t.ca, t.cb,
                    t.cc, t.cx, t.cy, t.la, t.lb, t.relv_ptr, t.relv, int(tri), self.rtol,
                    ws.D, ws.stamp, ws.pend, ws.dirty])
            return ws

        update = self._fast(sweep_update_kernel, sweep_update_kernel_fast)
        # the kernel is part of the key: the module flags may change between runs
        ws, _ = self._workspace(("sweep", batch, int(tri), inner, float(delta), update), batch * n, make)
        return ws, max_sweeps

    def farthest(self, start: int, k: int, *, tri: bool = True):
        """Greedy farthest-point sampling from caller vertex ``start``, on the device.

        The same samples and rows as :func:`canonforms.canon.sampling.farthest_point_sampling`
        run row by row through :func:`propagate` (the same one-row ``sweep`` runs, the running
        minimum in float32, which holds the float32 distances exactly, ties to the lowest
        caller index), without a host round trip per row: each sample is reset, seed, the
        sweeps until the work list is empty (``capture_while``), the row written into the
        result, the minimum updated and its arg max taken, all on the device.  On CUDA with
        ``DEVICE_FPS_GRAPH`` one sample is one captured graph (the convergence loop a
        conditional node), replayed ``k`` times; elsewhere the same launches run uncaptured
        (``capture_while`` then reads its condition on the host).

        Returns ``(idx, D)``: ``(k,)`` int64 samples in caller order, ``(k, n)`` float64 rows
        (``inf`` = not reached); ``None`` when ``DEVICE_FPS`` is off or this propagator's
        one-row batches do not run the ``sweep`` schedule on Warp (then the caller samples row
        by row).
        """
        if not DEVICE_FPS or not self.dev.is_warp or self.schedule_for(1) != "sweep":
            return None
        n, d = self.topo.n, self.dev.name
        if not 1 <= k <= n or not 0 <= start < n:
            raise ValueError(f"need 1 <= k <= n = {n} and 0 <= start < n, got k={k}, start={start}")
        inner, _, delta = self._settings("sweep", 1)
        with self._ws_lock:
            ws, max_sweeps = self._sweep_workspace(1, tri, inner, delta)
            # the workspace is this shape's already (n, tri, settings): its sampling scratch and
            # graph are kept per sample count
            f = getattr(ws, "fps", None)
            if f is None or f.k != k:
                f = ws.fps = types.SimpleNamespace(
                    k=k, graph=None,
                    res=wp.empty((k, n), dtype=wp.float64, device=d),
                    nearest=wp.empty(n, dtype=wp.float32, device=d),
                    chosen=wp.empty(k + 1, dtype=wp.int32, device=d),
                    sweeps=wp.zeros(k + 1, dtype=wp.int32, device=d),
                    irow=wp.zeros(1, dtype=wp.int32, device=d),
                    best=wp.zeros(1, dtype=wp.float32, device=d),
                    cond=wp.zeros(1, dtype=wp.int32, device=d))
            first = np.full(k + 1, n, dtype=np.int32)
            first[0] = start
            f.chosen.assign(first)
            f.nearest.fill_(np.inf)
            f.irow.zero_()
            inv = self._wtopo.inv

            def sweeps_until_done():
                self._launch_sweeps(ws)
                wp.launch(sweep_cond_kernel, dim=1, device=d,
                          inputs=[ws.kbuf, ws.count, max_sweeps, f.irow, f.cond, f.sweeps])

            def one_sample():
                # dirty tick 1, as _run_sweep
                self._reset_state(ws, 1)
                f.cond.fill_(1)
                f.best.fill_(-np.inf)
                wp.launch(fps_seed_kernel, dim=1, device=d, inputs=[f.chosen, f.irow, inv, BLOCK, ws.D, ws.stamp])
                wp.capture_while(f.cond, sweeps_until_done)
                wp.launch(fps_row_kernel, dim=n, device=d,
                          inputs=[ws.D, inv, f.irow, f.chosen, f.res, f.nearest, f.best])
                wp.launch(fps_pick_kernel, dim=n, device=d, inputs=[f.nearest, f.best, f.irow, f.chosen])
                wp.launch(fps_next_kernel, dim=1, device=d, inputs=[f.irow])

            run = one_sample
            if DEVICE_FPS_GRAPH and d.startswith("cuda") and not _FPS_GRAPH_FAILED:
                if f.graph is None:
                    f.graph = _capture_or_none(d, one_sample)
                if f.graph is not None:
                    run = lambda: wp.capture_launch(f.graph)  # noqa: E731
            for _ in range(k):
                run()
            D = to_host(f.res, np.empty((k, n), dtype=np.float64))
            idx = f.chosen.numpy()[:k].astype(np.int64)
            sweeps = f.sweeps.numpy()[:k]
        if (sweeps < 0).any():
            raise RuntimeError(f"geodesic sweep did not converge in {max_sweeps} sweeps")
        self.last_sweeps = int(sweeps[-1])
        self.last_block_visits, self.last_evals = 0.0, None
        return idx, D

    def _run_lanes(self, sp, si, tri, inner, delta):
        t, d = self._wtopo, self.dev.name
        batch, n, nblk = sp.shape[0] - 1, self.topo.n, self.topo.nblk
        groups = (batch + LANES - 1) // LANES
        width = groups * LANES  # padded lanes of the last group idle
        max_sweeps = 4 * n + 64
        # 32x fewer rows of block stamps than ``sweep``: shorter chunks keep the work-list scan
        # parallel (about 32k threads, each one atomic) instead of 32 dependent blocks a thread
        chunk = max(1, min(32, (groups * nblk) // 32768))
        nchunk = (nblk + chunk - 1) // chunk
        nthreads = self._persistent_threads(groups * nblk * LANES)
        nwarps = nthreads // LANES

        def make():
            ws = self._scratch(wp.empty((n, width), dtype=wp.float32, device=d),
                               wp.empty((n, width), dtype=wp.int32, device=d), groups, nblk, max_sweeps)
            ws.evals = wp.zeros(nthreads, dtype=wp.int32, device=d)
            cab, geo, lbh = t.packed()
            # recorded launches (packing 25 arguments anew costs more host time per launch than a
            # sweep's GPU work at n = 2.5k); the sweep number and threshold come from the device
            ws.launches = self._sweep_launches(
                ws, (groups, nchunk), chunk, update, nthreads, [
                    ws.kbuf, inner, BLOCK, LANES, nwarps, batch, float(delta), ws.count, ws.items, t.ptr, cab, geo,
                    lbh, t.relv_ptr, t.relv, int(tri), self.rtol, ws.D.transpose(), ws.stamp, ws.pend,
                    ws.dirty.transpose(), ws.evals])
            return ws

        update = self._fast(lanes_update_kernel, _LANES_CAPPED.get(LANES_MAX_REGISTERS, lanes_update_kernel_fast))
        ws, reused = self._workspace(("lanes", batch, int(tri), inner, float(delta), update), width * n, make)
        # tick of sweep 1: every cell of a block visited in sweep 2 is evaluated once
        spd, sid = self._reset(ws, ITER, sp, si)
        if reused:
            ws.evals.zero_()
        wp.launch(lanes_seed_kernel, dim=batch, device=d, inputs=[spd, sid, BLOCK, LANES, ws.D, ws.stamp])
        c = self._converge(ws, max_sweeps)
        self.last_block_visits = float(c.sum()) * LANES / max(1, batch * nblk)
        # corner evaluations per (row, corner): the work relative to one Jacobi pass
        self.last_evals = float(ws.evals.numpy().astype(np.int64).sum()) / max(1, batch * self.topo.n_corners)
        return wp.clone(ws.D) if self._ws is ws else ws.D

    def _run_block(self, sp, si, tri, inner, delta):
        """``block``: one launch, one thread block of ``BLOCK_THREADS`` per row (see
        :func:`block_kernel`); ``(rows, n)`` layout.  The recorded launch, the source buffers
        and the scratch are kept for the next batch of the same size; the result is fresh."""
        t, d = self._wtopo, self.dev.name
        batch, n = sp.shape[0] - 1, self.topo.n
        D = wp.empty((batch, n), dtype=wp.float32, device=d)
        self.last_block_visits = 0.0
        self.last_evals = None
        if batch == 0:
            self.last_sweeps = 0
            return D
        max_passes = int(BLOCK_MAX_PASSES) if BLOCK_MAX_PASSES is not None else 4 * n + 64
        kern = self._fast(block_kernel, block_kernel_fast)
        key = (batch, int(tri), inner, float(delta), max_passes, BLOCK_THREADS, bool(BLOCK_CONTIGUOUS), kern)
        ws = self._block_ws
        if ws is None or ws.key != key or ws.sid.shape[0] < max(1, si.size):
            cab, geo, lbh = t.packed()
            ws = types.SimpleNamespace(
                key=key, spd=wp.empty(batch + 1, dtype=wp.int32, device=d),
                sid=wp.empty(max(1, si.size, 4 * batch), dtype=wp.int32, device=d),
                dirty=wp.empty((batch, n), dtype=wp.int32, device=d),
                flag=wp.empty((batch, 3), dtype=wp.int32, device=d),
                passes=wp.empty(batch, dtype=wp.int32, device=d),
                evals=wp.empty(batch, dtype=wp.int32, device=d))
            # recorded once: packing the arguments anew costs tens of microseconds a launch
            ws.launch = wp.launch_tiled(kern, dim=[batch], block_dim=BLOCK_THREADS, device=d, record_cmd=True,
                                        inputs=[ws.spd, ws.sid, t.ptr, cab, geo, lbh, t.relv_ptr, t.relv,
                                                int(tri), self.rtol, int(inner), float(delta),
                                                int(bool(BLOCK_CONTIGUOUS)), max_passes, D, ws.dirty, ws.flag,
                                                ws.passes, ws.evals])
            self._block_ws = ws if batch * n <= WORKSPACE_CELLS else None
        ws.spd.assign(sp)
        if si.size:
            wp.copy(ws.sid, wp.array(si, dtype=wp.int32, device="cpu"), count=si.size)
        ws.launch.set_param_by_name("D", D)
        ws.launch.launch()
        P = ws.passes.numpy()
        worst = int(P.max())
        if worst > max_passes:
            bad = np.flatnonzero(P > max_passes)
            raise RuntimeError(f"geodesic block schedule did not converge in {max_passes} passes "
                               f"(rows {bad[:8].tolist()}{' ...' if bad.size > 8 else ''}; BLOCK_MAX_PASSES)")
        # passes of the slowest row, counting the last one that found nothing to change
        self.last_sweeps = worst
        # every pass looks at each of a row's vertices once: visits per row = passes (mean)
        self.last_block_visits = float(P.mean())
        self.last_evals = float(ws.evals.numpy().astype(np.int64).sum()) / max(1, batch * self.topo.n_corners)
        return D

    def _run_cl(self, sp, si, tri):
        import pyopencl as cl

        t = self._cltopo
        batch, n = sp.shape[0] - 1, self.topo.n
        if self._cl_march is None:
            self._cl_march = cl.Kernel(opencl_program(self.dev.index, "geodesic.cl"), "march")
        mf = cl.mem_flags
        spb = cl.Buffer(t.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=sp)
        sib = cl.Buffer(t.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=si) if si.size else \
            cl.Buffer(t.ctx, mf.READ_ONLY, 4)
        D = np.empty((batch, n), dtype=np.float32)
        Db = cl.Buffer(t.ctx, mf.READ_WRITE, max(D.nbytes, 4))
        heap = cl.Buffer(t.ctx, mf.READ_WRITE, max(batch * n * 4, 4))
        pos = cl.Buffer(t.ctx, mf.READ_WRITE, max(batch * n * 4, 4))
        npop = np.empty(batch, dtype=np.int32)
        npb = cl.Buffer(t.ctx, mf.READ_WRITE, max(batch * 4, 4))
        self._cl_march(t.queue, (batch,), None, spb, sib, t.ptr, t.cv, t.ca, t.cb, t.cc, t.cx, t.cy, t.la, t.lb,
            t.rel_ptr, t.rel_k, np.int32(n), np.int32(int(tri)), np.float32(self.rtol), Db, heap, pos, npb)
        cl.enqueue_copy(t.queue, D, Db)
        cl.enqueue_copy(t.queue, npop, npb)
        self._npop = npop
        t.queue.finish()
        return D

    def _perm_dev(self):
        if self._perm is None:
            self._perm = wp.array(self.topo.perm.astype(np.int32), dtype=wp.int32, device=self.dev.name)
        return self._perm


#: set when a capture of the farthest-point sampling graph failed (a driver without CUDA 12.4
#: conditional nodes): the launches then run uncaptured, with a host read of the loop condition
_FPS_GRAPH_FAILED = False


def _capture_or_none(device: str, body):
    """``body``'s launches captured as a CUDA graph, or None (and uncaptured runs from then on)
    when the capture fails."""
    global _FPS_GRAPH_FAILED
    try:
        with wp.ScopedCapture(device=device) as cap:
            body()
        return cap.graph
    except Exception as exc:  # noqa: BLE001 - any capture failure falls back to the same launches
        import warnings

        _FPS_GRAPH_FAILED = True
        warnings.warn(f"farthest-point sampling runs uncaptured: graph capture failed ({exc!r})",
                      RuntimeWarning, stacklevel=3)
        return None


def _check_dtype(dtype) -> np.dtype:
    dt = np.dtype(dtype)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dt}")
    return dt


def _emit(prop: Propagator, K, res, rows: int, *, use_map: int, row0: int, symmetric: int):
    """Launch the emit kernel: ``rows`` batch rows of ``K`` (kernel layout) -> ``res`` (caller order)."""
    kern = emit_kernel
    wp.launch(kern, dim=(rows, prop.topo.n), device=prop.dev.name, inputs=[
        K, int(prop.transposed), prop._perm_dev(), int(use_map), int(row0), prop._wtopo.inv,
        int(symmetric), res])


def to_host(A, out: np.ndarray | None = None) -> np.ndarray:
    """Copy a Warp array into a numpy array (``out`` if given: no second host copy).

    On the Warp CPU the array's memory is returned as is (no copy) unless
    ``out`` is given.  On CUDA the copy goes straight into the numpy buffer
    (pageable memory; see ``bench/bench_geodesics.py`` for what pinned memory
    would save).
    """
    if out is None:
        if A.device.is_cpu:
            return A.numpy()
        out = np.empty(A.shape, dtype=wp.dtype_to_numpy(A.dtype))
    if out.shape != tuple(A.shape) or out.dtype != wp.dtype_to_numpy(A.dtype) or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous {tuple(A.shape)} {wp.dtype_to_numpy(A.dtype)} array, "
                         f"got {out.shape} {out.dtype}")
    if out.size:
        wp.copy(wp.array(out, dtype=A.dtype, device="cpu", copy=False), A)
        wp.synchronize_device(A.device)
    return out


def propagate(prop: Propagator, groups, *, tri: bool = True, out: np.ndarray | None = None,
              dtype=np.float64) -> np.ndarray:
    """Run one batch and return it in the caller's vertex order, ``inf`` = not reached.

    Parameters
    ----------
    prop : Propagator
    groups : (k,) int array (one source per row) or sequence of k int sequences
        Source vertices in the caller's numbering.
    tri : bool
    out : (k, n) numpy array, optional
        Written in place (C-contiguous, of ``dtype``).
    dtype : {float64, float32}

    Returns
    -------
    D : (k, n) dtype
    """
    dt = _check_dtype(dtype)
    topo = prop.topo
    if isinstance(groups, np.ndarray):
        kgroups = topo.inv[groups.astype(np.int64).reshape(-1)]
    else:
        kgroups = [topo.inv[np.asarray(g, dtype=np.int64)] for g in groups]
    K = prop.run(kgroups, tri=tri)
    batch = len(groups)
    if prop.dev.is_warp:
        res = wp.empty((batch, topo.n), dtype=wp.float32 if dt == np.float32 else wp.float64,
                       device=prop.dev.name)
        _emit(prop, K, res, batch, use_map=0, row0=0, symmetric=0)
        if out is not None and out.dtype != dt:
            raise ValueError(f"out has dtype {out.dtype}, expected {dt}")
        return to_host(res, out)
    Dn = K[:, topo.inv]
    res = out if out is not None else np.empty((batch, topo.n), dtype=dt)
    res[...] = Dn
    res[Dn >= 0.5 * BIG] = math.inf
    return res


class _Prefault:
    """Touch the pages of a fresh host array from background threads while the GPU sweeps.

    A fresh ``(n, n)`` numpy array is mapped lazily: the device-to-host copy would
    otherwise pay a page fault per page (400 MB at n = 10k in float32).  One
    write a 4 KiB page, in slices (numpy releases the GIL for them, so the
    launch loop keeps the GPU fed); :meth:`join` before the copy.
    """

    def __init__(self, buf: np.ndarray, threads: int | None = None, slice_bytes: int = 8 * 2**20):
        import threading

        self.flat = buf.reshape(-1)
        self.step = max(1, 4096 // buf.itemsize)
        self.slice = max(self.step, slice_bytes // buf.itemsize)
        nthr = threads if threads is not None else max(1, min(4, (os.cpu_count() or 2) // 2))
        cuts = np.linspace(0, self.flat.size, nthr + 1).astype(np.int64)
        self._threads = [threading.Thread(target=self._touch, args=(int(cuts[i]), int(cuts[i + 1])),
                                          daemon=True) for i in range(nthr)]
        for t in self._threads:
            t.start()

    def _touch(self, a: int, b: int):
        for s in range(a, b, self.slice):
            self.flat[s:min(b, s + self.slice):self.step] = 0

    def join(self):
        for t in self._threads:
            t.join()


def propagate_all_pairs(prop: Propagator, *, tri: bool = True, symmetric: bool = True,
                        batch_size: int | None = None, dtype=np.float64, out: str = "numpy",
                        prefault: bool = True):
    """The ``(n, n)`` matrix, caller order, zero diagonal, ``inf`` across components.

    Parameters
    ----------
    prop : Propagator
    tri : bool
    symmetric : bool
        Elementwise minimum of ``D`` and ``D.T`` (on the device for Warp devices:
        fused into the output kernel when all rows fit one batch, else one
        in-place pass after the batches).
    batch_size : int, optional
        Source rows per kernel run (default: all).
    dtype : {float64, float32}
    out : {"numpy", "warp"} or (n, n) numpy array
        ``"warp"`` (Warp devices only): return the ``warp.array`` on the device
        (no host copy; for callers that stay on the GPU).  An array (C-contiguous,
        of ``dtype``) is written in place: a caller that reuses one skips the
        page faults of a fresh ``(n, n)`` allocation.
    prefault : bool
        GPU, fresh numpy output: touch its pages from background threads while
        the sweeps run (:class:`_Prefault`), so the copy does not pay the page faults.

    Returns
    -------
    D : (n, n) numpy array or ``warp.array`` of ``dtype``
    """
    dt = _check_dtype(dtype)
    n = prop.topo.n
    host_out = None
    if isinstance(out, np.ndarray):
        if out.shape != (n, n) or out.dtype != dt or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous ({n}, {n}) {dt} array, got {out.shape} {out.dtype}")
        host_out, out = out, "numpy"
    elif out not in ("numpy", "warp"):
        raise ValueError(f"out must be 'numpy', 'warp' or a numpy array, got {out!r}")
    b = n if batch_size is None else max(1, min(int(batch_size), n))
    if not prop.dev.is_warp:
        if out == "warp":
            raise ValueError(f"out='warp' needs a Warp device, got {prop.dev.name}")
        res = host_out if host_out is not None else np.empty((n, n), dtype=dt)
        for j in range(0, n, b):
            propagate(prop, np.arange(j, min(j + b, n)), tri=tri, out=res[j:j + b], dtype=dt)
        if symmetric:
            _symmetrize_min_inplace(res)
        return res
    pre = None
    if out == "numpy" and host_out is None and not prop.dev.is_cpu:
        host_out = np.empty((n, n), dtype=dt)
        if prefault:
            pre = _Prefault(host_out)
    try:
        res = _all_pairs_device(prop, tri, symmetric, b, dt)
    finally:
        if pre is not None:
            pre.join()
    if out == "warp":
        return res
    return to_host(res, host_out)


def _all_pairs_device(prop: Propagator, tri: bool, symmetric: bool, b: int, dt: np.dtype):
    n = prop.topo.n
    # rows are sourced in kernel (Morton) order: the ``lanes`` groups then hold 32 sources of one
    # surface patch, whose fronts visit the same blocks in the same sweeps
    res = wp.empty((n, n), dtype=wp.float32 if dt == np.float32 else wp.float64, device=prop.dev.name)
    if b >= n:
        K = prop.run(np.arange(n, dtype=np.int64), tri=tri)
        # symmetric: output row i reads kernel rows inv[i] and column inv[i] (fused minimum);
        # otherwise kernel row r is output row perm[r]
        _emit(prop, K, res, n, use_map=int(not symmetric), row0=0, symmetric=int(symmetric))
    else:
        for j in range(0, n, b):
            K = prop.run(np.arange(j, min(j + b, n), dtype=np.int64), tri=tri)
            _emit(prop, K, res, min(b, n - j), use_map=1, row0=j, symmetric=0)
            del K
        if symmetric:
            kern = symmin_kernel
            wp.launch(kern, dim=(n, n), device=prop.dev.name, inputs=[res])
    return res


def _symmetrize_min_inplace(D: np.ndarray, block: int = 1024) -> None:
    """``D <- minimum(D, D^T)`` tile by tile, without an (n, n) temporary."""
    n = D.shape[0]
    for i in range(0, n, block):
        for j in range(i, n, block):
            a = D[i:i + block, j:j + block]
            m = np.minimum(a, D[j:j + block, i:i + block].T)
            D[i:i + block, j:j + block] = m
            D[j:j + block, i:i + block] = m.T
