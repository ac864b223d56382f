"""Farthest-point sampling of mesh vertices under geodesic distance.

Works on a triangle mesh ``V (n, 3) float64``, ``F (m, 3) int64`` through any
solver with ``.distances(sources) -> (k, n)``: the propagation solver of
:mod:`canonforms.canon.geodesics` (``method="fmm"`` or ``"graph"``) or
:class:`canonforms.canon.heat.HeatSolver` (``method="heat"``).
"""

from __future__ import annotations

import sys

import numpy as np

from .mesh import as_faces, as_vertices

__all__ = ["farthest_point_sampling"]

_METHODS = ("fmm", "heat", "graph")


def _make_solver(V, F, method: str, device):
    if method == "heat":
        from .heat import HeatSolver

        return HeatSolver(V, F, device=device)
    # imported here: the propagation solver pulls in the kernel launchers
    from .geodesics import GeodesicSolver

    return GeodesicSolver(V, F, method=method, device=device)


def farthest_point_sampling(V, F, k: int, *, seed: int | None = 0, start: int | None = None,
                            method: str = "fmm", device=None, solver=None):
    """Greedy farthest-point sampling on geodesics.

    Starts at ``start`` (or a vertex drawn with ``numpy.random.default_rng(seed)``),
    then repeatedly adds the vertex whose distance to the chosen set
    (``min`` over the chosen samples) is largest.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    k : int
        Number of samples, ``1 <= k <= n``.
    seed : int or None
        Seeds the random first vertex when ``start`` is None.
    start : int, optional
        First sample.
    method : {"fmm", "heat", "graph"}
        Geodesic solver built when ``solver`` is not given
        (:class:`~canonforms.canon.geodesics.GeodesicSolver` for ``"fmm"`` and
        ``"graph"``, :class:`~canonforms.canon.heat.HeatSolver` for ``"heat"``).
    device : None or str
        Passed to the solver.
    solver : object, optional
        A prebuilt solver with ``.distances(sources) -> (len(sources), n)``
        for this mesh (then ``method`` and ``device`` are unused).

    Returns
    -------
    idx : (k,) int64
        The samples, in the order chosen; ``idx[0]`` is the start.
    D : (k, n) float64
        ``D[i] = solver.distances([idx[i]])[0]``: the distances from every
        sample to all vertices, the by-product callers (landmark MDS,
        FastMap) reuse.

    Notes
    -----
    * Disconnected meshes: distances across components are ``+inf``, so a
      vertex of a component without a sample is always the farthest; every
      component gets one sample (the lowest-index vertex of each, in order,
      since ties go to the lowest index) before any component gets a second,
      as long as ``k`` allows.
    * Ties (equal distances) go to the lowest vertex index, so the result is
      deterministic for a given solver, ``seed`` and ``start``.
    * A chosen vertex is never chosen again, even where a solver's distances
      are slightly negative (the heat method can give that).
    * With a propagation solver whose one-row batches run the ``sweep``
      schedule (CUDA by default), the whole loop runs on the device
      (:meth:`canonforms.kernels.geodesic.Propagator.farthest`): the same
      samples and rows, one host wait instead of one a sample.
    """
    V = as_vertices(V)
    F = as_faces(F, V.shape[0])
    n = V.shape[0]
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"k must be an int, got {type(k).__name__}")
    k = int(k)
    if not 1 <= k <= n:
        raise ValueError(f"k must be in [1, n={n}], got {k}")
    if start is None:
        start = int(np.random.default_rng(seed).integers(n))
    else:
        if isinstance(start, (bool, np.bool_)) or not isinstance(start, (int, np.integer)):
            raise ValueError(f"start must be an int vertex index, got {type(start).__name__}")
        start = int(start)
        if not 0 <= start < n:
            raise ValueError(f"start must be in [0, {n}), got {start}")
    if solver is None:
        if method not in _METHODS:
            raise ValueError(f"method must be one of {_METHODS}, got {method!r}")
        solver = _make_solver(V, F, method, device)

    into = _fills_rows(solver)
    if into:
        # the propagation solver samples on the device where it can (same samples and rows)
        got = solver.farthest(start, k)
        if got is not None:
            idx, D = got
            if np.isnan(np.add.reduce(D, axis=1)).any():
                bad = np.flatnonzero(np.isnan(D).any(axis=1))
                if bad.size:
                    raise ValueError(f"solver returned NaN distances from vertex {int(idx[bad[0]])}")
            return idx, D
    idx = np.empty(k, dtype=np.int64)
    D = np.empty((k, n), dtype=np.float64)
    # distance of each vertex to the chosen set, -inf at the chosen ones (never picked again:
    # min(-inf, d) stays -inf for every non-NaN d, and NaN rows are rejected)
    nearest = np.full(n, np.inf)
    nxt = start
    for i in range(k):
        src = np.array([nxt], dtype=np.int64)
        if into:
            # the propagation solver writes the row straight into D
            solver.distances(src, out=D[i:i + 1])
        else:
            row = np.asarray(solver.distances(src), dtype=np.float64)
            if row.shape != (1, n):
                raise ValueError(f"solver.distances([v]) must return (1, {n}), got {row.shape}")
            D[i] = row[0]
        r = D[i]
        # a NaN makes the sum NaN (one fast reduction); only -inf next to +inf also does, and the
        # exact test below sorts that out
        if np.isnan(np.add.reduce(r)) and np.isnan(r).any():
            raise ValueError(f"solver returned NaN distances from vertex {nxt}")
        idx[i] = nxt
        np.minimum(nearest, r, out=nearest)
        nearest[nxt] = -np.inf
        if i + 1 < k:
            # np.argmax takes the first maximum (lowest index) and treats
            # +inf as the largest value: unsampled components come first
            nxt = int(np.argmax(nearest))
    return idx, D


def _fills_rows(solver) -> bool:
    """Whether ``solver.distances`` takes ``out=`` (the propagation solver).  If its module was
    never imported, the solver cannot be one, and the kernels stay unimported."""
    mod = sys.modules.get(__package__ + ".geodesics")
    return mod is not None and isinstance(solver, mod.GeodesicSolver)
