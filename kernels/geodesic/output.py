"""Output of the geodesic kernels: caller-order results, ``BIG`` -> ``inf``, host copies.

:func:`propagate` (rows of given sources) and :func:`propagate_all_pairs`
write the caller-order result on the device with one kernel (``BIG`` ->
``inf``, float32 or float64; all pairs sourced in kernel order and
symmetrised by the minimum in the same kernel), then copy it to the host
straight into the numpy result (or hand back the ``warp.array``); on a GPU the
host pages of a fresh result are touched while the sweeps run.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np

from .._symmetrize import symmetrize_inplace
from ..device import warp
from .update import BIG, HALF_BIG_W

if TYPE_CHECKING:  # pragma: no cover
    from .propagator import Propagator

__all__ = ["Prefault", "emit_kernel", "symmin_kernel", "to_host", "propagate", "propagate_all_pairs",
           "propagate_all_pairs_tiles"]

wp = warp()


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
    if d >= HALF_BIG_W:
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


def _check_dtype(dtype) -> np.dtype:
    dt = np.dtype(dtype)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dt}")
    return dt


def _emit(prop: Propagator, K, res, rows: int, *, use_map: int, row0: int, symmetric: int):
    """Launch the emit kernel: ``rows`` batch rows of ``K`` (kernel layout) -> ``res`` (caller order)."""
    wp.launch(emit_kernel, dim=(rows, prop.topo.n), device=prop.dev.name, inputs=[
        K, int(prop.transposed), prop.perm_device(), int(use_map), int(row0), prop.inv_device(),
        int(symmetric), res])


def to_host(A, out: np.ndarray | None = None) -> np.ndarray:
    """Copy a Warp array into a numpy array (``out`` if given: no second host copy).

    On the Warp CPU the array's memory is returned as is (no copy) unless
    ``out`` is given.  On CUDA the copy goes straight into the numpy buffer
    (pageable memory).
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


class Prefault:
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
        the sweeps run (:class:`Prefault`), so the copy does not pay the page faults.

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
            symmetrize_inplace(res, "min")
        return res
    pre = None
    if out == "numpy" and host_out is None and not prop.dev.is_cpu:
        host_out = np.empty((n, n), dtype=dt)
        if prefault:
            pre = Prefault(host_out)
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
            wp.launch(symmin_kernel, dim=(n, n), device=prop.dev.name, inputs=[res])
    return res


def propagate_all_pairs_tiles(prop: Propagator, *, tri: bool = True, symmetric: bool = True,
                              tile_rows: int | None = None, batch_size: int | None = None):
    """The ``(n, n)`` float32 matrix as device row tiles (:class:`canonforms.kernels.tiles.DeviceDistances`).

    Tile ``t`` holds the caller-order rows ``[a_t, b_t)``: its sources run in
    batches of at most ``batch_size`` rows (default: the whole tile), each
    batch's sources sorted into kernel (Morton) order -- so the ``lanes``
    groups keep sources of one surface patch -- and scattered into the
    tile's rows by the output kernel; the propagation scratch of one batch
    is freed before the next.  ``symmetric``: then ``min(D, D^T)`` one tile
    pair at a time.  The values equal :func:`propagate_all_pairs`'s (the
    same rows, the same minimum; bit for bit with ``march``).

    Parameters
    ----------
    prop : Propagator
        On a Warp device.
    tri, symmetric : bool
    tile_rows : int, optional
        Rows a tile (:func:`canonforms.kernels.tiles.tile_layout`; default the
        fewest tiles of fewer than ``2^31`` entries).
    batch_size : int, optional
        Source rows a propagation batch (at most a tile's rows).

    Returns
    -------
    DeviceDistances
    """
    from ..tiles import DeviceDistances, symmetrize_min_tiles

    if not prop.dev.is_warp:
        raise ValueError(f"device tiles need a Warp device ('cpu' or 'cuda'), got {prop.dev.name!r}")
    topo = prop.topo
    n = topo.n
    D = DeviceDistances.empty(n, prop.dev, tile_rows)
    d = prop.dev.name
    if len(D.tiles) == 1 and (batch_size is None or batch_size >= n):
        # one tile, one batch: the one-matrix path, its minimum fused into the output kernel
        K = prop.run(np.arange(n, dtype=np.int64), tri=tri)
        _emit(prop, K, D.tiles[0], n, use_map=int(not symmetric), row0=0, symmetric=int(symmetric))
        return D
    for (a, b), tile in zip(zip(D.row_starts[:-1], D.row_starts[1:]), D.tiles):
        a, b = int(a), int(b)
        ks = np.sort(topo.inv[a:b].astype(np.int64))  # the tile's sources, kernel order
        row_map = wp.array((topo.perm[ks] - a).astype(np.int32), dtype=wp.int32, device=d)
        bb = (b - a) if batch_size is None else max(1, min(int(batch_size), b - a))
        for c in range(0, b - a, bb):
            K = prop.run(ks[c:c + bb], tri=tri)
            wp.launch(emit_kernel, dim=(min(bb, b - a - c), n), device=d, inputs=[
                K, int(prop.transposed), row_map, 1, int(c), prop.inv_device(), 0, tile])
            del K
    if symmetric:
        symmetrize_min_tiles(D)
    return D

