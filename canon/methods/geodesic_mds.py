"""Rows 2-5, 7 and 8 of the paper's tables: MDS canonical forms from geodesic distances.

Each method embeds the mesh's vertices in R^3 so that Euclidean distances
approximate geodesic ones (Elad & Kimmel 2003):

* ``classic_mds`` -- all-pairs geodesics + classical scaling;
* ``fast_mds`` -- FastMap from the pivots' geodesic rows only;
* ``ls_mds`` -- metric SMACOF (unit weights) from a classical-scaling start;
* ``nonmetric_mds`` -- Kruskal's non-metric SMACOF from a classical-scaling start;
* ``accelerated_mds_10`` / ``_20`` -- Shamai et al.'s Nyström MDS from 10 / 20
  farthest-point landmarks.

All run at the mesh's full resolution by default.  ``simplify_to=N``
reproduces the paper's protocol (it simplified to 2,000 vertices): the
embedding is computed on the quadric-simplified mesh and carried back to every
original vertex by inverse-distance weighting of the embeddings of its 4
nearest simplified vertices (nearest in the original space; this smooths the
canonical form at the scale of the coarse edges).

Memory: the all-pairs rows (classic, LS, non-metric) check their memory plan
(:mod:`canonforms.canon.memory`) before the geodesics run and raise
:class:`~canonforms.canon.memory.MemoryPlanError` -- naming the need, the
free memory and the options -- when the matrix and the solver's copies
cannot fit; ``simplify_to=`` or an accelerated row then runs instead.  On
CUDA (``"fmm"``/``"graph"`` geodesics of a connected mesh) classic, LS and
non-metric MDS keep the float32 matrix on the device as row tiles
(:class:`canonforms.kernels.tiles.DeviceDistances`, planned by
:func:`canonforms.canon.memory.plan_device_tiles`) and read it in place: no
host copy of the matrix.  Non-metric MDS packs a pair into 32 bits: at most
65,536 vertices (a clear ValueError beyond, naming the alternatives).  The
accelerated rows and ``fast_mds`` compute landmark / pivot rows only.

Disconnected meshes: geodesics between components are infinite; they are
replaced by the largest finite distance (``finite_distances(D, fill="max")``),
which places the components about one diameter apart.  FastMap and the
accelerated methods apply it to the rows they compute.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from ..registry import register

_GEODESIC_METHODS = ("fmm", "heat", "graph")


def _check_common(geodesic_method, simplify_to):
    if geodesic_method not in _GEODESIC_METHODS:
        raise ValueError(f"geodesic_method must be one of {_GEODESIC_METHODS}, got {geodesic_method!r}")
    if simplify_to is not None and (not isinstance(simplify_to, (int, np.integer)) or simplify_to < 4):
        raise ValueError(f"simplify_to must be None or an integer >= 4, got {simplify_to!r}")


def _with_simplification(mesh: Mesh, simplify_to, embed):
    """Run ``embed(V, F) -> (n, 3)`` on the mesh, or on its simplification and carry it back."""
    if simplify_to is None or simplify_to >= mesh.n_vertices:
        return embed(mesh.vertices, mesh.faces)
    from ..meshops import simplify

    coarse = simplify(mesh, int(simplify_to))
    Xc = embed(coarse.vertices, coarse.faces)
    return _carry_back(mesh.vertices, coarse.vertices, coarse.faces, Xc)


def _carry_back(V, Vc, Fc, Xc, k: int = 4):
    """Transfer a coarse-mesh embedding ``Xc (nc, 3)`` to the fine vertices ``V (n, 3)``.

    Inverse-distance weighting (power 2) over the ``k`` simplified vertices
    nearest in the original space; a fine vertex that coincides with a
    coarse one takes its embedding exactly.
    """
    from scipy.spatial import cKDTree

    k = min(k, len(Vc))
    dist, idx = cKDTree(Vc).query(V, k=k)
    dist = dist.reshape(len(V), k)
    idx = idx.reshape(len(V), k)
    w = 1.0 / np.maximum(dist, 1e-12 * (np.ptp(Vc, axis=0).max() or 1.0)) ** 2
    w /= w.sum(axis=1, keepdims=True)
    return np.einsum("nk,nkd->nd", w, Xc[idx])


def _plan(V, geodesic_method, device, consumer, **kw):
    """Refuse, before the geodesics run, an all-pairs job that cannot fit (MemoryPlanError)."""
    from ..memory import plan_all_pairs

    dev = "cpu" if geodesic_method == "heat" else device
    plan_all_pairs(len(V), device=dev, method=geodesic_method, consumer=consumer, **kw).check()


def _all_pairs(V, F, geodesic_method, device, consumer):
    from ..geodesics import finite_distances, geodesic_distances

    _plan(V, geodesic_method, device, consumer)
    D = geodesic_distances(V, F, method=geodesic_method, device=device)
    if not np.all(np.isfinite(D)):
        D = finite_distances(D, fill="max")
    # heat-method matrices are symmetrised by geodesic_distances; remove float noise on the diagonal
    np.fill_diagonal(D, 0.0)
    return D


def _device_tiles(V, F, geodesic_method, dev, consumer):
    """The float32 all-pairs matrix as device row tiles (``all_pairs(out="device")``), its
    tile plan checked first (MemoryPlanError before any large allocation)."""
    from ..geodesics import GeodesicSolver

    solver = GeodesicSolver(V, F, method=geodesic_method, device=dev.name)
    return solver.all_pairs(dtype=np.float32, out="device", plan={"consumer": consumer})


def _tiles_path(dev, geodesic_method, V, F) -> bool:
    """Whether an all-pairs row keeps its matrix on the GPU as tiles: CUDA, fmm/graph, connected
    (a connected mesh has no inf to replace, so finite_distances would be the identity)."""
    return dev.is_cuda and geodesic_method != "heat" and _connected(V, F)


def _connected(V, F) -> bool:
    from scipy.sparse.csgraph import connected_components

    from ..operators import edge_adjacency

    # isolated vertices (in no face) count as components of their own, as in the geodesics
    n_comp, _ = connected_components(edge_adjacency(V, F), directed=False)
    return n_comp == 1


@register("classic_mds", label="Classic MDS")
def classic_mds(mesh: Mesh, *, device=None, geodesic_method: str = "fmm", simplify_to=None):
    """All-pairs geodesics + classical scaling (Elad & Kimmel 2003).

    Parameters
    ----------
    mesh : Mesh
    device : None or str
        Geodesics run there.  On CUDA (with the default
        :class:`canonforms.canon.mds.MdsTuning`, ``"fmm"``/``"graph"``
        geodesics of a connected mesh) the float32 distance matrix stays on
        the device as row tiles (:class:`canonforms.kernels.tiles.DeviceDistances`)
        and classical scaling runs there too, reading them in place (block
        subspace iteration, see :func:`canonforms.canon.mds.classical_scaling`);
        otherwise the matrix comes to the host and the eigensolver is scipy eigsh.
    geodesic_method : {"fmm", "heat", "graph"}
    simplify_to : int, optional
        Compute on a simplification to about this many vertices (the paper used 2,000).
    """
    _check_common(geodesic_method, simplify_to)
    from ...kernels.device import resolve_device
    from ..mds import MdsTuning, classical_scaling

    dev = resolve_device(device)
    on_device = dev.is_cuda and MdsTuning().subspace_on_cuda

    def embed(V, F):
        if on_device and _tiles_path(dev, geodesic_method, V, F):
            # D stays on the GPU as float32 row tiles, squared on the fly by the subspace iteration
            D = _device_tiles(V, F, geodesic_method, dev, "classical")
            return classical_scaling(D, 3, solver="subspace")
        return classical_scaling(_all_pairs(V, F, geodesic_method, device, "classical"), 3)

    return _with_simplification(mesh, simplify_to, embed)


@register("fast_mds", label="Fast MDS")
def fast_mds(mesh: Mesh, *, device=None, geodesic_method: str = "fmm", n_pivot_iter: int = 2,
             seed: int = 0, simplify_to=None):
    """FastMap (Faloutsos & Lin 1995) on geodesics: only the pivots' single-source rows are computed.

    Parameters
    ----------
    mesh : Mesh
    device : None or str
    geodesic_method : {"fmm", "heat", "graph"}
    n_pivot_iter : int
        Pivot-heuristic rounds per dimension (see :func:`canonforms.canon.mds.fastmap`).
    seed : int
        Seeds the first pivot.
    simplify_to : int, optional
    """
    _check_common(geodesic_method, simplify_to)
    from ..geodesics import GeodesicSolver, finite_distances
    from ..mds import fastmap

    def embed(V, F):
        solver = GeodesicSolver(V, F, method=geodesic_method, device=device)

        def rows(src):
            r = np.asarray(solver.distances(np.asarray(src)), dtype=np.float64)
            return finite_distances(r, fill="max") if not np.all(np.isfinite(r)) else r

        return fastmap(rows, len(V), 3, n_pivot_iter=n_pivot_iter, random_state=seed)

    return _with_simplification(mesh, simplify_to, embed)


@register("ls_mds", label="LS MDS")
def ls_mds(mesh: Mesh, *, device=None, geodesic_method: str = "fmm", max_iter: int = 100,
           rtol: float = 1e-3, simplify_to=None):
    """Least-squares MDS: metric SMACOF with unit weights on all-pairs geodesics.

    Starts from classical scaling and stops by Pickup's rule
    ``stress(k-1)/stress(k) - 1 < rtol`` (1e-3) or after ``max_iter`` (100)
    updates, the TOSCA defaults the benchmark used.
    """
    _check_common(geodesic_method, simplify_to)
    from ...kernels.device import resolve_device
    from ..mds import smacof

    dev = resolve_device(device)

    def embed(V, F):
        if _tiles_path(dev, geodesic_method, V, F):
            # on CUDA the Guttman pass and the classical start read the device tiles in place
            D = _device_tiles(V, F, geodesic_method, dev, "smacof")
            return smacof(D, n_components=3, metric=True, init="classical", max_iter=max_iter, rtol=rtol,
                          device=dev.name).embedding_
        D = _all_pairs(V, F, geodesic_method, device, "smacof")
        return smacof(D, n_components=3, metric=True, init="classical", max_iter=max_iter, rtol=rtol,
                      device=device).embedding_

    return _with_simplification(mesh, simplify_to, embed)


@register("nonmetric_mds", label="Non-metric MDS")
def nonmetric_mds(mesh: Mesh, *, device=None, geodesic_method: str = "fmm", max_iter: int = 100,
                  rtol: float = 1e-3, simplify_to=None):
    """Kruskal's non-metric MDS (isotonic regression + Guttman steps, Stress-1) on all-pairs geodesics.

    Starts from classical scaling; stops when Stress-1 satisfies Pickup's rule
    or after ``max_iter`` updates.  The pairs are sorted once; every update
    (isotonic regression by pool-adjacent-violators, normalisation, Guttman
    step) runs on ``device`` (see :class:`canonforms.kernels.smacof.NonmetricOperator`).
    The embedding's scale is set by the normalised disparities
    (``sum dhat^2 = n(n-1)/2``), not by the geodesics, so it is rescaled by
    least squares onto the geodesic distances (a similarity transform, which
    changes no Stress-1) so that the canonical form keeps the mesh's size.
    """
    _check_common(geodesic_method, simplify_to)
    from ...kernels.device import resolve_device
    from ..mds import smacof

    dev = resolve_device(device)

    def embed(V, F):
        from scipy.spatial.distance import cdist

        from ...kernels.smacof.nonmetric import MAX_PAIRS_N

        if len(V) > MAX_PAIRS_N:
            raise ValueError(
                f"nonmetric_mds packs a vertex pair into 32 bits: at most {MAX_PAIRS_N:,} vertices, got "
                f"{len(V):,}. Alternatives: simplify_to={MAX_PAIRS_N}, ls_mds or classic_mds (metric), "
                "accelerated_mds_10/20 or fast_mds (landmark rows only)")
        tiles = _tiles_path(dev, geodesic_method, V, F)
        if tiles:
            # the pairs are sorted from one host tile at a time; the matrix stays on the GPU
            D = _device_tiles(V, F, geodesic_method, dev, "smacof_nonmetric")
        else:
            D = _all_pairs(V, F, geodesic_method, device, "smacof_nonmetric")
        X = smacof(D, n_components=3, metric=False, init="classical", max_iter=max_iter, rtol=rtol,
                   device=dev.name if tiles else device).embedding_
        small = len(X) <= 4000
        if small and tiles:
            D = D.to_numpy(np.float64)
        d = cdist(X, X) if small else None
        if d is None:
            # large meshes: the scale from a fixed random sample of pairs
            rng = np.random.default_rng(0)
            i = rng.integers(len(X), size=200_000)
            j = rng.integers(len(X), size=200_000)
            dij = D.take(i, j) if tiles else D[i, j]
            num = float(np.dot(dij, np.linalg.norm(X[i] - X[j], axis=1)))
            den = float(np.sum((X[i] - X[j]) ** 2))
        else:
            num, den = float((D * d).sum()), float((d * d).sum())
        return X * (num / den if den > 0 else 1.0)

    return _with_simplification(mesh, simplify_to, embed)


def _accelerated(mesh, n_landmarks, device, geodesic_method, seed, simplify_to):
    _check_common(geodesic_method, simplify_to)
    from ..geodesics import finite_distances
    from ..mds import nystrom_mds
    from ..sampling import farthest_point_sampling

    def embed(V, F):
        q = min(n_landmarks, len(V))
        idx, DL = farthest_point_sampling(V, F, q, seed=seed, method=geodesic_method, device=device)
        # DL is a fresh (q, n) float64 array without NaN (farthest_point_sampling rejects NaN
        # rows): one max finds an inf, and the squares go in place
        if not DL.max() < np.inf:
            DL = finite_distances(DL, fill="max")
        np.square(DL, out=DL)
        return nystrom_mds(DL.T, np.asarray(idx, dtype=np.int64), 3)

    return _with_simplification(mesh, simplify_to, embed)


@register("accelerated_mds_10", label="Accelerated MDS (10)")
def accelerated_mds_10(mesh: Mesh, *, device=None, geodesic_method: str = "fmm", seed: int = 0,
                       simplify_to=None):
    """Shamai et al.'s Nyström MDS (Procedure 1) from 10 farthest-point-sampled geodesic columns."""
    return _accelerated(mesh, 10, device, geodesic_method, seed, simplify_to)


@register("accelerated_mds_20", label="Accelerated MDS (20)")
def accelerated_mds_20(mesh: Mesh, *, device=None, geodesic_method: str = "fmm", seed: int = 0,
                       simplify_to=None):
    """Shamai et al.'s Nyström MDS (Procedure 1) from 20 farthest-point-sampled geodesic columns."""
    return _accelerated(mesh, 20, device, geodesic_method, seed, simplify_to)
