"""Geodesic distance matrices on triangle meshes: the public API over the propagation kernels.

``geodesic_distances(V, F, sources)`` and ``GeodesicSolver(V, F).distances(sources)``
return ``(n_sources, n) float64`` distances on the mesh ``V (n, 3) float64``,
``F (m, 3) int64``; with ``sources=None`` the ``(n, n)`` all-pairs matrix.

Methods
-------
``"fmm"`` (default)
    Iterated point-source triangle updates (:mod:`canonforms.kernels.geodesic`):
    first-order fast-marching family, but the update re-derives the unfolded
    virtual source from the two distances of each triangle (Novotni & Klein
    2002) instead of the Kimmel–Sethian planar wavefront, so it is exact on
    flat regions and needs no obtuse-triangle splitting.  Its mean relative
    error against exact (MMP) geodesics is a fraction of a percent on regular
    and decimated meshes, below that of first-order fast marching
    (``docs/performance.md`` has the figures, ``bench/bench_geodesics.py``
    reproduces them).  Kernels run in float32 (relative rounding of about
    ``1e-6`` per update; values are replaced only when they drop by more than
    ``TOL.geodesic_rtol``).
``"graph"``
    Shortest paths along mesh edges (the Dijkstra metric of
    :func:`canonforms.canon.operators.edge_adjacency`), same kernels with the
    triangle update off: a baseline (6–12% above the geodesic), not a geodesic.
``"heat"``
    Crane et al.'s heat method through :class:`canonforms.canon.heat.HeatSolver`
    (host, float64).

Symmetry: all-pairs matrices of ``"fmm"`` and ``"graph"`` are symmetrised by
the elementwise **minimum** of ``D`` and ``D.T`` (for ``"graph"`` the two
agree up to float32 rounding; for ``"fmm"`` they differ by up to about 1% of
the diameter, and in the benchmark the minimum, the mean and the raw rows are
within 0.03 percentage points of mean error of each other, so the choice is
the one that keeps a shortest-path reading); ``"heat"`` is symmetrised by the
**mean** (the heat solver's convention).

GPU: ``device="cuda"`` runs the ``lanes`` schedule for batches of 1024 rows or
more (all pairs), ``sweep`` for smaller ones; both are not bit-reproducible
(blocks race on their halos; values agree to ``TOL.float32_rel``, in practice
about ``1e-6`` relative, between runs).  ``all_pairs(dtype=np.float32)``
halves the copy off the device and ``out="warp"`` skips it; ``out="device"``
keeps the float32 matrix there as row tiles of fewer than ``2^31`` entries
(:class:`canonforms.kernels.tiles.DeviceDistances`, any n whose ``4 n^2``
bytes fit the device), which classical scaling and SMACOF read in place.

Disconnected meshes: the distance between vertices of different connected
components is ``+inf`` for every method.  Methods that need finite numbers
(MDS) call :func:`finite_distances`, which replaces ``inf`` by the largest
finite distance (or NaN).
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from ..kernels._symmetrize import symmetrize_inplace
from .mesh import Mesh, as_mesh_arrays
from .tolerances import TOL, Tolerances

__all__ = ["geodesic_distances", "GeodesicSolver", "finite_distances", "reuse_all_pairs"]

_METHODS = ("fmm", "graph", "heat")


def _mesh_arrays(V, F):
    if isinstance(V, Mesh):
        if F is not None:
            raise ValueError("pass either a Mesh or V and F, not a Mesh and F")
        return V.vertices, V.faces
    if F is None:
        raise ValueError("F (faces) is required when V is not a Mesh")
    return as_mesh_arrays(V, F)


def _as_index_array(a, n: int, what: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype == np.bool_ or arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and arr.size and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        elif arr.size == 0 and arr.dtype.kind == "f":
            arr = arr.astype(np.int64)
        else:
            raise ValueError(f"{what} must be integer vertex indices, got dtype {arr.dtype}")
    arr = arr.astype(np.int64, copy=False).reshape(-1)
    if arr.size:
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi >= n:
            raise ValueError(f"{what} out of range: indices must lie in [0, {n}), got min {lo}, max {hi}")
    return arr


def _as_groups(sources, n: int) -> tuple[list[np.ndarray], bool]:
    """Normalise ``sources`` into source groups; returns (groups, every group a single vertex)."""
    if isinstance(sources, (int, np.integer)) and not isinstance(sources, (bool, np.bool_)):
        return [_as_index_array([sources], n, "source")], True
    if isinstance(sources, (bool, np.bool_)):
        raise ValueError("sources must be vertex indices, got a bool")
    if isinstance(sources, np.ndarray):
        if sources.ndim == 1:
            idx = _as_index_array(sources, n, "sources")
            return [idx[i:i + 1] for i in range(idx.size)], True
        if sources.ndim == 2:
            idx = _as_index_array(sources, n, "sources")
            k = sources.shape[0]
            if sources.shape[1] == 0:
                raise ValueError("every source group needs at least one vertex, got an empty group")
            return list(idx.reshape(k, -1)), sources.shape[1] == 1
        raise ValueError(f"sources must be an int, a (k,) array or a list of groups, got ndim {sources.ndim}")
    if isinstance(sources, (str, bytes)) or not isinstance(sources, Sequence):
        raise ValueError(f"sources must be an int, a sequence of ints or of groups, got {type(sources).__name__}")
    groups, single = [], True
    for i, s in enumerate(sources):
        if isinstance(s, (Sequence, np.ndarray)) and not isinstance(s, str):
            g = _as_index_array(s, n, f"source group {i}")
            if g.size == 0:
                raise ValueError(f"source group {i} is empty: every group needs at least one vertex")
            single = single and g.size == 1
        else:
            g = _as_index_array([s], n, f"source {i}")
        groups.append(g)
    return groups, single


def finite_distances(D: np.ndarray, fill: str = "max") -> np.ndarray:
    """Replace the ``+inf`` entries (vertices in different components) of a distance matrix.

    Parameters
    ----------
    D : (k, n) float array
    fill : {"max", "nan"}
        ``"max"``: the largest finite entry of ``D`` (so a disconnected mesh
        looks like components placed as far apart as its diameter, the usual
        choice before MDS); ``"nan"``: NaN, for callers that mask.

    Returns
    -------
    (k, n) float64 copy; ``D`` is unchanged.

    Raises
    ------
    ValueError
        Unknown ``fill``, NaN or ``-inf`` in ``D``, or no finite entry to fill with.
    """
    if fill not in ("max", "nan"):
        raise ValueError(f"fill must be 'max' or 'nan', got {fill!r}")
    A = np.array(D, dtype=np.float64, copy=True)
    if np.isnan(A).any():
        raise ValueError("D contains NaN: finite_distances only replaces +inf")
    if (A == -np.inf).any():
        raise ValueError("D contains -inf: distances cannot be negative infinity")
    inf = np.isposinf(A)
    if not inf.any():
        return A
    if fill == "nan":
        A[inf] = np.nan
        return A
    finite = A[~inf]
    if finite.size == 0:
        raise ValueError("D has no finite entry: cannot fill +inf with the largest finite distance")
    A[inf] = finite.max()
    return A


def _default_batch(n: int, n_sources: int, bytes_per_cell: int, device) -> int:
    """Rows per batch so that the device scratch fits: 2 GiB (or half the free memory) on CUDA,
    256 MiB on host devices."""
    budget = 256 * 2**20
    if device.is_cuda:
        from ..kernels.device import warp

        try:
            free = int(warp().get_device(device.name).free_memory)
        except Exception:  # older Warp without free_memory: fall back to the fixed budget
            free = 4 * 2**30
        budget = min(2 * 2**30, free // 2)
    rows = max(1, budget // max(1, n * bytes_per_cell))
    return int(min(n_sources, rows))


class GeodesicSolver:
    """Geodesic distances on one mesh, with the topology precomputed (and uploaded) once.

    Parameters
    ----------
    V : (n, 3) float64 or Mesh
    F : (m, 3) int64, optional (omit when ``V`` is a Mesh)
    method : {"fmm", "graph", "heat"}
        See the module docstring.
    device : None or str
        ``"cpu"`` (Warp heap march; Warp runs a launch on one thread, so rows
        are split over ``os.cpu_count()`` concurrent launches), ``"cuda[:i]"``
        (Warp, block fast iterative method: ``lanes``, ``sweep`` for small batches), ``"opencl[:i]"`` (heap march, one work-item a source
        row).  ``"heat"`` runs on the host whatever the device.
    schedule : {"auto", "march", "sweep", "lanes"}
        Propagation schedule (``"fmm"``/``"graph"``); ``auto`` picks
        ``tuning.cuda_schedule`` on CUDA (``lanes``, with ``sweep`` below
        ``tuning.lanes_min_rows`` rows) and ``march`` elsewhere.  All reach the same fixed point up to
        ``tol.geodesic_rtol`` (see :mod:`canonforms.kernels.geodesic`).
    batch_size : int, optional
        Source rows propagated together; default fits the device budget
        (see :func:`geodesic_distances`).
    tol : Tolerances
    tuning : canonforms.kernels.geodesic.GeodesicTuning, optional
        How the propagation schedules run (defaults: the measured choices).

    Notes
    -----
    Works on any triangle soup: non-manifold edges and boundaries are fine
    (each corner is updated from its own triangle), faces with a repeated
    vertex and triangles thinner than ``tol.clamp`` times the mean edge get
    edge updates only.  ``+inf`` between connected components.
    """

    def __init__(self, V, F=None, *, method: str = "fmm", device=None, schedule: str = "auto",
                 batch_size: int | None = None, tol: Tolerances = TOL, tuning=None):
        if method not in _METHODS:
            raise ValueError(f"method must be one of {_METHODS}, got {method!r}")
        self.V, self.F = _mesh_arrays(V, F)
        self.n = int(self.V.shape[0])
        self.method = method
        self.tol = tol
        if batch_size is not None and (not isinstance(batch_size, (int, np.integer)) or batch_size < 1):
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        self.batch_size = batch_size
        if method == "heat":
            from .heat import HeatSolver

            self._heat = HeatSolver(self.V, self.F, device=device)
            self._prop = None
            self.topology = None
            self.schedule = None
            self.device = device
            self.deterministic = True
            return
        from ..kernels.geodesic import Propagator, build_topology

        self.topology = build_topology(self.V, self.F, clamp=tol.clamp)
        self._prop = Propagator(self.topology, device, schedule=schedule, rtol=tol.geodesic_rtol,
                                tuning=tuning)
        self.device = self._prop.dev
        self.schedule = self._prop.schedule
        #: False on a GPU: the sweep schedules' blocks race on their halos, so repeated runs (and
        #: runs in other batch sizes) agree to ``tol.float32_rel``, not bit for bit
        self.deterministic = self._prop.deterministic

    def _batch(self, n_rows: int) -> int:
        if self.batch_size is not None:
            return int(min(self.batch_size, max(1, n_rows)))
        if n_rows <= 1:
            # one row always fits; skips the free-memory query on CUDA (farthest-point sampling
            # asks for one row at a time)
            return 1
        return _default_batch(self.n, max(1, n_rows), self._prop.bytes_per_cell, self.device)

    def farthest(self, start: int, k: int):
        """Farthest-point sampling on the device, or None (then sample row by row).

        ``(idx, D)`` as :func:`canonforms.canon.sampling.farthest_point_sampling` returns them,
        from :meth:`canonforms.kernels.geodesic.Propagator.farthest`; None for ``"heat"``
        and where one-row batches do not run the ``sweep`` schedule (the Warp CPU's ``march``,
        OpenCL).  ``start`` and ``k`` are checked by the caller.
        """
        if self._prop is None:
            return None
        return self._prop.farthest(int(start), int(k), tri=self.method == "fmm")

    def distances(self, sources, *, dtype=np.float64, out: np.ndarray | None = None) -> np.ndarray:
        """Distances from each source (or source group) to every vertex.

        Parameters
        ----------
        sources : int, (k,) int array_like, (k, g) int array or list of k int sequences
            A flat list gives one row per vertex; a list of sequences gives one
            row per group, the distance to the nearest vertex of the group
            (``"fmm"`` and ``"heat"``: each member is propagated on its own and the
            rows reduced by the minimum, since merging the fronts of several point
            sources in one march biases the point-source update where they meet;
            ``"graph"``: one multi-source Dijkstra, exact).
        dtype : {numpy.float64, numpy.float32}
            Of the result (the kernels compute in float32 either way).
        out : (k, n) numpy array of ``dtype``, optional
            C-contiguous; filled in place and returned (saves a host copy, e.g. rows
            of a caller's matrix).

        Returns
        -------
        D : (k, n) dtype
            ``+inf`` where a vertex is in another component than every source of its row.
        """
        dt = _as_dtype(dtype)
        if isinstance(sources, np.ndarray) and sources.ndim == 1:
            # one row per vertex: checked once as an array, no per-row group lists
            rows = _as_index_array(sources, self.n, "sources")
            groups, single, k = None, True, rows.size
        else:
            groups, single = _as_groups(sources, self.n)
            k = len(groups)
            rows = np.array([g[0] for g in groups], dtype=np.int64) if single else None
        if out is not None:
            if (not isinstance(out, np.ndarray) or out.shape != (k, self.n) or out.dtype != dt
                    or not out.flags.c_contiguous):
                raise ValueError(f"out must be a C-contiguous ({k}, {self.n}) {dt} array, got "
                                 f"{getattr(out, 'shape', None)} {getattr(out, 'dtype', type(out).__name__)}")
        if k == 0:
            return out if out is not None else np.empty((0, self.n), dtype=dt)
        if self.method == "heat":
            if single:
                D = self._heat.distances(rows).astype(dt, copy=False)
            else:
                # distance to a set = minimum over its members (each member solved on its own)
                D = np.stack([self._heat.distances(g).min(axis=0) for g in groups]).astype(dt, copy=False)
            if out is None:
                return D
            out[...] = D
            return out
        from ..kernels.geodesic import propagate

        tri = self.method == "fmm"
        if not single and tri:
            # The point-source update mixes the fronts of two members where they meet and
            # reconstructs a virtual source that neither is (values up to ~7% low there), so a
            # group is marched one member at a time and reduced by the minimum.  The edge-graph
            # update is a min-plus recurrence: marching the whole group at once is exact.
            members = np.concatenate(groups)
            owner = np.repeat(np.arange(k), [g.size for g in groups])
            if out is None:
                out = np.empty((k, self.n), dtype=dt)
            out.fill(np.inf)
            b = self._batch(members.size)
            for j in range(0, members.size, b):
                rows = propagate(self._prop, [members[i:i + 1] for i in range(j, min(j + b, members.size))],
                                 tri=True, dtype=dt)
                np.minimum.at(out, owner[j:j + b], rows)
            return out
        if out is None:
            out = np.empty((k, self.n), dtype=dt)
        b = self._batch(k)
        for j in range(0, k, b):
            part = rows[j:j + b] if single else groups[j:j + b]
            propagate(self._prop, part, tri=tri, out=out[j:j + b], dtype=dt)
        return out

    def all_pairs(self, *, symmetrize: bool = True, dtype=np.float64, out: str = "numpy", plan: dict | None = None):
        """The ``(n, n)`` distance matrix (zero diagonal).

        Parameters
        ----------
        symmetrize : bool
            Elementwise minimum of ``D`` and ``D.T`` for ``"fmm"``/``"graph"``
            (on the device for Warp devices), mean for ``"heat"``.
        dtype : {numpy.float64, numpy.float32}
            Of the result.  ``float32`` (what the kernels compute) halves the
            device-to-host copy and the host memory: at n = 10k, 400 MB instead
            of 800 MB.
        out : {"numpy", "warp", "device"} or (n, n) numpy array
            ``"warp"`` (``"fmm"``/``"graph"`` on a Warp device): the ``warp.array``
            on the device, no host copy, for callers that stay on the GPU.
            ``"device"`` (same methods and devices, ``dtype=float32``): a
            :class:`canonforms.kernels.tiles.DeviceDistances`, the matrix as
            row tiles of fewer than ``2^31`` entries (any n that fits the
            device), filled tile by tile with a propagation batch that fits
            the memory left (:func:`canonforms.canon.memory.plan_device_tiles`);
            classical scaling and SMACOF read it in place, ``.to_numpy()``
            copies it to the host.  A
            C-contiguous array of ``dtype`` is filled in place and returned
            (reusing one skips the page faults of a fresh 400–800 MB allocation).
            A ``numpy.memmap`` (e.g. ``numpy.lib.format.open_memmap(path, "w+",
            dtype, (n, n))``) is a disk-backed matrix: rows stream to it batch by
            batch and it is symmetrised tile by tile, so only a batch of rows is
            in memory (for n where RAM is short).

        plan : dict, optional
            ``out="device"`` only: keyword arguments of
            :func:`canonforms.canon.memory.plan_device_tiles` (``device_free=``,
            ``host_free=``, ``reserve=``, ``consumer=``), e.g. to plan against
            a given free-memory figure.

        Returns
        -------
        D : (n, n) numpy array, ``warp.array`` of ``dtype`` or DeviceDistances

        Raises
        ------
        canonforms.canon.memory.MemoryPlanError
            Before any large allocation, when the job's estimated peak memory
            (:meth:`memory_plan`) exceeds what is free; the message names the
            need, the free memory and the options.
        """
        dt = _as_dtype(dtype)
        if isinstance(out, np.ndarray):
            if out.shape != (self.n, self.n) or out.dtype != dt or not out.flags.c_contiguous:
                raise ValueError(f"out must be a C-contiguous ({self.n}, {self.n}) {dt} array, "
                                 f"got {out.shape} {out.dtype}")
        elif not isinstance(out, str) or out not in ("numpy", "warp", "device"):
            raise ValueError(f"out must be 'numpy', 'warp', 'device' or a numpy array, got {out!r}")
        if isinstance(out, str) and out == "device":
            return self._all_pairs_tiles(symmetrize=symmetrize, dtype=dt, **(plan or {}))
        if self.method == "heat":
            if isinstance(out, str) and out == "warp":
                raise ValueError("out='warp' is not available for method='heat' (a host solver)")
            self.memory_plan(dtype=dt, out=out).check()
            if isinstance(out, np.memmap):
                return self._all_pairs_streamed(out, symmetrize=symmetrize, dtype=dt)
            D = self._heat.all_pairs(symmetrize=symmetrize, dtype=dt)
            if isinstance(out, np.ndarray):
                out[...] = D
                return out
            return D
        from ..kernels.geodesic import propagate_all_pairs

        self.memory_plan(dtype=dt, out=out).check()
        if isinstance(out, np.memmap):
            return self._all_pairs_streamed(out, symmetrize=symmetrize, dtype=dt)
        if isinstance(out, str) and out == "warp" and not self.device.is_warp:
            raise ValueError(f"out='warp' needs a Warp device ('cpu' or 'cuda'), got {self.device.name!r}")
        b = self._batch(self.n)
        return propagate_all_pairs(self._prop, tri=self.method == "fmm", symmetric=symmetrize,
                                   batch_size=b, dtype=dt, out=out)


    def tile_plan(self, *, consumer: str = "none", **free):
        """The :func:`canonforms.canon.memory.plan_device_tiles` plan of ``all_pairs(out="device")``
        (tile rows from ``tuning.tile_rows``, batch rows from ``batch_size`` or the free memory)."""
        from .memory import plan_device_tiles

        if self.method == "heat":
            raise ValueError("out='device' is not available for method='heat' (a host solver)")
        return plan_device_tiles(self.n, device=self.device, method=self.method, consumer=consumer,
                                 bytes_per_cell=self._prop.bytes_per_cell, tile_rows=self._prop.tuning.tile_rows,
                                 batch_rows=self.batch_size, **free)

    def _all_pairs_tiles(self, *, symmetrize: bool, dtype, consumer: str = "none", **free):
        from ..kernels.geodesic import propagate_all_pairs_tiles

        if dtype != np.float32:
            raise ValueError(f"out='device' keeps a float32 matrix: pass dtype=numpy.float32, got {dtype}")
        if self.method == "heat":
            raise ValueError("out='device' is not available for method='heat' (a host solver)")
        if not self.device.is_warp:
            raise ValueError(f"out='device' needs a Warp device ('cpu' or 'cuda'), got {self.device.name!r}")
        plan = self.tile_plan(consumer=consumer, **free).check()
        return propagate_all_pairs_tiles(self._prop, tri=self.method == "fmm", symmetric=symmetrize,
                                         tile_rows=plan.tile_rows, batch_size=plan.batch_rows)

    def memory_plan(self, *, dtype=np.float64, out="numpy", consumer: str = "none", **free):
        """The :class:`canonforms.canon.memory.MemoryPlan` of :meth:`all_pairs` (and a consumer).

        ``out`` as for :meth:`all_pairs` (a ``numpy.memmap`` plans a matrix on
        disk, ``"warp"`` one kept on the device); ``consumer`` and the
        ``host_free`` / ``device_free`` overrides as for
        :func:`canonforms.canon.memory.plan_all_pairs`.
        """
        from .memory import plan_all_pairs

        dev = self.device if self.method != "heat" else "cpu"
        batch = self.batch_size if self.batch_size is not None else None
        return plan_all_pairs(self.n, device=dev, method=self.method, dtype=dtype, consumer=consumer,
                              batch_rows=batch, to_disk=isinstance(out, np.memmap),
                              keep_on_device=isinstance(out, str) and out == "warp", **free)

    def _all_pairs_streamed(self, out: np.memmap, *, symmetrize: bool, dtype) -> np.memmap:
        """All pairs into a memory-mapped ``out``: row batches, then tile-wise symmetrisation.

        Only one batch of rows and two ``(tile, tile)`` tiles are in memory at
        a time; the result equals the in-memory :meth:`all_pairs` (the same
        rows, the same minimum -- or, for ``"heat"``, mean -- of ``D`` and
        ``D.T``, the same zero diagonal).
        """
        if out.shape != (self.n, self.n) or out.dtype != dtype or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous ({self.n}, {self.n}) {dtype} memmap, "
                             f"got {out.shape} {out.dtype}")
        b = self.batch_size or max(1, min(self.n, (256 * 2 ** 20) // (12 * self.n)))
        for j in range(0, self.n, b):
            rows = np.arange(j, min(j + b, self.n), dtype=np.int64)
            self.distances(rows, dtype=dtype, out=out[j:j + b])
        if symmetrize:
            symmetrize_inplace(out, "mean" if self.method == "heat" else "min", tile=2048)
        np.fill_diagonal(out, 0.0)
        out.flush()
        return out


def _as_dtype(dtype) -> np.dtype:
    try:
        dt = np.dtype(dtype)
    except TypeError as exc:
        raise ValueError(f"dtype must be float32 or float64, got {dtype!r}") from exc
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dt}")
    return dt


def geodesic_distances(V, F=None, sources=None, *, method: str = "fmm", device=None,
                       batch_size: int | None = None, symmetrize: bool = True,
                       schedule: str = "auto", dtype=np.float64, out: str = "numpy",
                       tol: Tolerances = TOL, tuning=None):
    """Geodesic distances on a triangle mesh.

    Parameters
    ----------
    V : (n, 3) float64 or Mesh
    F : (m, 3) int64, optional when ``V`` is a Mesh
    sources : None, int, (k,) int array_like or list of k groups
        ``None``: all pairs.  See :meth:`GeodesicSolver.distances`.
    method : {"fmm", "graph", "heat"}
    device : None or str
    batch_size : int, optional
        Source rows per kernel launch.  Default: as many as fit 256 MiB of
        scratch on host devices, 2 GiB (at most half the free memory) on CUDA
        (``march`` needs 12 bytes per (row, vertex), ``sweep``/``lanes`` about 9).
    symmetrize : bool
        All pairs only: minimum of ``D`` and ``D.T`` (``fmm``, ``graph``), mean (``heat``).
    schedule : {"auto", "march", "sweep", "lanes"}
    dtype : {numpy.float64, numpy.float32}
        Of the result; ``float32`` halves the copy off the device.
    out : {"numpy", "warp"} or (n, n) numpy array
        All pairs only: ``"warp"`` returns the device ``warp.array``, an array
        is filled in place, a ``numpy.memmap`` is a disk-backed matrix (see
        :meth:`GeodesicSolver.all_pairs`).  All-pairs jobs check their memory
        plan first and raise :class:`canonforms.canon.memory.MemoryPlanError`
        when they cannot fit.
    tol : Tolerances
    tuning : canonforms.kernels.geodesic.GeodesicTuning, optional
        How the propagation schedules run (defaults: the measured choices).

    Returns
    -------
    D : (k, n) dtype, or (n, n) when ``sources`` is None; ``+inf`` across components.

    Examples
    --------
    >>> D = geodesic_distances(mesh, sources=[0, 5])          # (2, n)
    >>> d = geodesic_distances(mesh, sources=[[0, 5]])         # (1, n): to the nearer of 0, 5
    """
    memo = _REUSE.get()
    if sources is None and memo is not None and isinstance(out, str) and out == "numpy":
        Va, Fa = _mesh_arrays(V, F)
        h = hashlib.sha1(Va.tobytes())
        h.update(Fa.tobytes())
        key = (h.hexdigest(), method, str(device), schedule, bool(symmetrize), np.dtype(dtype).str, tol,
               tuning)
        hit = memo.get(key)
        if hit is None:
            hit = GeodesicSolver(Va, Fa, method=method, device=device, schedule=schedule,
                                 batch_size=batch_size, tol=tol, tuning=tuning).all_pairs(symmetrize=symmetrize, dtype=dtype)
            memo.put(key, hit)
        return hit.copy()  # callers may write into their matrix; the memo's stays as computed
    solver = GeodesicSolver(V, F, method=method, device=device, schedule=schedule,
                            batch_size=batch_size, tol=tol, tuning=tuning)
    if sources is None:
        return solver.all_pairs(symmetrize=symmetrize, dtype=dtype, out=out)
    if not (isinstance(out, str) and out == "numpy"):
        raise ValueError("out='warp' or an out array is only available for all pairs (sources=None)")
    return solver.distances(sources, dtype=dtype)



# ----------------------------------------------------------------------------- opt-in reuse

class _AllPairsMemo:
    """Least-recently-used all-pairs matrices, bounded in bytes."""

    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self.items: OrderedDict = OrderedDict()
        self.hits = 0

    def get(self, key):
        D = self.items.get(key)
        if D is not None:
            self.items.move_to_end(key)
            self.hits += 1
        return D

    def put(self, key, D):
        if D.nbytes > self.max_bytes:
            return
        self.items[key] = D
        while sum(a.nbytes for a in self.items.values()) > self.max_bytes:
            self.items.popitem(last=False)


_REUSE: contextvars.ContextVar = contextvars.ContextVar("canonforms_reuse_all_pairs", default=None)


@contextlib.contextmanager
def reuse_all_pairs(max_bytes: int = 1 << 30):
    """Inside this block, compute each mesh's all-pairs matrix once and reuse it.

    Several canonical forms of one mesh (classic, LS and non-metric MDS) start
    from the same all-pairs geodesic matrix; within ``with reuse_all_pairs():``
    :func:`geodesic_distances` with ``sources=None`` returns a copy of the
    matrix computed earlier for the same vertices, faces, method, device,
    schedule, symmetrisation and dtype.  Opt-in because an ``(n, n)`` matrix is
    large (n = 15,000: 1.8 GB in float64): at most ``max_bytes`` are kept,
    least recently used first out.

    Yields
    ------
    memo : object with ``hits`` (how many computations were saved)
    """
    memo = _AllPairsMemo(max_bytes)
    token = _REUSE.set(memo)
    try:
        yield memo
    finally:
        _REUSE.reset(token)
