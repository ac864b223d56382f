"""Host topology of the geodesic kernels: one packed per-corner layout, built once per mesh.

Vertices are renumbered along a Morton (Z-order) curve, so that consecutive
vertices form compact surface patches: the ``sweep`` and ``lanes`` schedules
cut that order into blocks of :data:`BLOCK_VERTICES` vertices, and every
schedule gains memory locality from it.

Corner ``k`` is a triangle seen from its vertex ``cv[k]`` (CSR ``ptr`` by
``cv``), with the two other vertices ``(a, b) = cab[k]`` and the planar
layout ``a = (0, 0)``, ``b = (c, 0)``, ``v = (x, y)``, ``y > 0``, packed as

* ``cab (L, 2) int32``: ``(a, b)``;
* ``geo (L, 4) float32``: ``(c, x, y, |va|)``;
* ``lb (L,) float32``: ``|vb|``

(``c = 0`` where the triangle update is switched off for a degenerate or thin
face). Three loads a corner; the Warp kernels read them as ``vec2i``/``vec4``
/``float`` and the OpenCL twin as ``int2``/``float4``/``float``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BLOCK_VERTICES", "GeodesicTopology", "build_topology"]

#: vertices per block of the ``sweep``/``lanes`` schedules (one CUDA warp walks a block)
BLOCK_VERTICES = 32


@dataclass(frozen=True)
class GeodesicTopology:
    """Packed per-corner arrays of a mesh, in a locality-preserving vertex order.

    Vertex ``perm[i]`` of the input is vertex ``i`` of the kernels
    (``inv[perm[i]] == i``). ``ptr``/``cv``/``cab``/``geo``/``lb``: the
    corners (see the module docstring). ``rel_ptr``/``rel_k`` list, for each
    vertex ``u``, the corners whose ``a`` or ``b`` is ``u`` (what ``u``
    relaxes in ``march``). ``relv_ptr``/``relv`` list, for each vertex ``u``,
    the distinct vertices sharing a kept face with ``u`` (what a change of
    ``u`` marks dirty in ``sweep``/``lanes``). ``bptr``/``badj`` is the CSR of
    block adjacency (a block and every block it shares an edge with).
    ``mean_edge`` is the mean length of the kept corners' ``|va|``.
    """

    n: int
    perm: np.ndarray
    inv: np.ndarray
    ptr: np.ndarray
    cv: np.ndarray
    cab: np.ndarray
    geo: np.ndarray
    lb: np.ndarray
    rel_ptr: np.ndarray
    rel_k: np.ndarray
    nblk: int
    bptr: np.ndarray
    badj: np.ndarray
    relv_ptr: np.ndarray
    relv: np.ndarray
    mean_edge: float

    @property
    def n_corners(self) -> int:
        return int(self.cv.shape[0])

    @property
    def nbytes(self) -> int:
        return int(sum(getattr(self, f).nbytes for f in (
            "ptr", "cv", "cab", "geo", "lb", "rel_ptr", "rel_k", "bptr", "badj", "relv_ptr", "relv")))


def _stable_order(keys: np.ndarray, bound: int) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` of int keys in ``[0, bound)``, as intp.

    Sorts the unique composite keys ``key * len + position`` with numpy's
    (unstable, SIMD) sort, which gives exactly the stable order; int32
    composites where they fit (much faster than the stable argsort).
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
    hash-based unique is much slower on large key sets)."""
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
    # on coordinate rows: numpy's min/max down the short axis of (n, 3) are much slower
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
    # corner t (0, 1, 2) of face f is (v, a, b) = (f[t], f[t+1], f[t+2]), numbered j = t m + f
    # before the stable sort by v
    Ft = Fp.T.astype(np.int32, order="C")
    tv0, ta0, tb0 = Ft.ravel(), Ft[[1, 2, 0]].ravel(), Ft[[2, 0, 1]].ravel()
    order = _stable_order(tv0, n)
    tv, ta, tb = tv0.take(order), ta0.take(order), tb0.take(order)
    # planar layout of every corner (b - a along the x axis, v above it), computed per corner j on
    # coordinate rows (numpy is slow down the short axis of (L, 3) arrays), then taken into the
    # kernel order.  Face edge E[t] = P[t+2] - P[t+1] is corner t's b - a; its v - a is -E[t+2]
    # and its v - b is E[t+1], so |v - a| and |v - b| are the other corners' |b - a|.
    X = np.ascontiguousarray((V.take(perm, axis=0) if reorder else V).T)
    P = [X.take(np.ascontiguousarray(Fp[:, t]), axis=1) for t in range(3)]
    E = np.empty((3, 3, m))  # (xyz, corner t, face)
    for t in range(3):
        np.subtract(P[(t + 2) % 3], P[(t + 1) % 3], out=E[:, t])
    ab = E.reshape(3, L)  # b - a of corner j = t m + f
    av = E[:, [2, 0, 1]].reshape(3, L)  # -(v - a)
    c = np.sqrt(ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2])
    la = np.concatenate([c[2 * m:], c[:m], c[m:2 * m]]).take(order).astype(np.float32)
    lb = np.concatenate([c[m:2 * m], c[2 * m:], c[:m]]).take(order).astype(np.float32)
    x = -(av[0] * ab[0] + av[1] * ab[1] + av[2] * ab[2])
    y = np.sqrt((ab[1] * av[2] - ab[2] * av[1]) ** 2 + (ab[2] * av[0] - ab[0] * av[2]) ** 2
                + (ab[0] * av[1] - ab[1] * av[0]) ** 2)
    c, x, y = c.take(order), x.take(order), y.take(order)
    safe_c = np.where(c > 0, c, 1.0)
    x /= safe_c
    y /= safe_c
    mean_len = float(np.mean(c)) if c.size else 1.0
    thin = (c <= clamp * mean_len) | (y <= clamp * mean_len)
    # c = 0 switches the triangle update off in the kernels (edge updates remain)
    c[thin] = 0.0
    c32 = c.astype(np.float32)
    cab = np.ascontiguousarray(np.stack([ta, tb], 1), dtype=np.int32)
    geo = np.ascontiguousarray(np.stack([c32, x.astype(np.float32), y.astype(np.float32), la], 1),
                               dtype=np.float32)
    lb = np.ascontiguousarray(lb, dtype=np.float32)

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
    # block adjacency of the sweep schedules
    nblk = (n + BLOCK_VERTICES - 1) // BLOCK_VERTICES
    kdt = np.int32 if nblk * nblk < 2**31 else np.int64
    pairs = np.empty(L + nblk, dtype=kdt)
    np.floor_divide(tv0, BLOCK_VERTICES, out=pairs[:L], casting="unsafe")
    pairs[:L] *= nblk
    pairs[:L] += ta0 // BLOCK_VERTICES
    pairs[L:] = np.arange(nblk, dtype=kdt) * (nblk + 1)
    pairs = _sorted_unique(pairs)
    bdst = pairs % nblk
    bptr = np.zeros(nblk + 1, dtype=np.int32)
    np.cumsum(np.bincount(pairs // nblk, minlength=nblk), out=bptr[1:])
    le = la[la > 0]
    i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
    return GeodesicTopology(
        n=n, perm=perm, inv=inv, ptr=ptr, cv=i32(tv), cab=cab, geo=geo, lb=lb,
        rel_ptr=rel_ptr, rel_k=i32(rel), nblk=nblk, bptr=bptr, badj=i32(bdst),
        relv_ptr=relv_ptr, relv=i32(relv), mean_edge=float(le.mean()) if le.size else 1.0,
    )
