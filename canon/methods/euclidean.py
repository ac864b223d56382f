"""Rows 10 and 11 of the paper's tables: Euclidean canonical forms (Pickup et al. 2015).

No geodesics at all.  The mesh is scaled so that its largest distance to the
centroid is 1; feature points are the ``round(sqrt(n))`` vertices of largest
conformal factor (Ben-Chen & Gotsman 2008, :mod:`canonforms.canon.conformal`)
among the local maxima over the 2-ring; then a sparse-weight SMACOF
(:mod:`canonforms.canon.sparse_mds`), started from the scaled input, minimises

``sum_edges w_e (l_e - d_e(X))^2 + sum_{feature pairs} w_ab (10 - d_ab(X))^2``

with ``w_e = beta / l_e^2`` (each edge keeps its length, as a relative
strain) and ``w_ab`` the mean of the two points' normalised conformal factors
(:func:`~canonforms.canon.conformal.normalise_factor`, ``[0, 1]``): the feature
points -- the extremities -- are pushed apart to distance 10 while the edges
hold the surface together, which straightens the limbs into a pose-neutral
form.  Every other pair has weight 0.

* ``euclidean_random``: when fewer than ``round(sqrt(n))`` local maxima exist,
  the set is padded to exactly that many with vertices drawn at random
  (``numpy.random.default_rng(seed + component index)``), as in the paper.
* ``euclidean_normalised``: only the local maxima are used; the edge weights
  are divided by the number of edges and the feature-pair weights by their
  sum, so both terms have total weight of order 1 whatever the mesh size.

Choices where the paper leaves a gap (documented, deterministic):

* ``beta`` *(not given in the paper)* was tuned on the built-in data set
  (``bench/tune_euclidean.py``; ``docs/perf_euclidean.md`` gives the search
  and its effect): a smaller beta straightens the pose more (lower pose
  residual between two poses of one subject) but stretches the edges.  The
  default of each row is the best CM-BOF FT / DCG of the search over 3
  codebook seeds where it beats the others by more than their spread, else
  the previous default: ``BETA_RANDOM = 30`` (grid 3, 10, 30, 100, 300),
  ``BETA_NORMALISED = 300`` (grid 100, 300, 1000: 1000 within the spread,
  kept; the normalised row divides the edge weights by the number of edges,
  hence the larger value).
* Edge lengths below ``1e-3`` of the mean edge length are clamped to that for
  the weight only (a zero-length edge would get an infinite weight).
* Disconnected meshes: each connected component gets its own feature points
  (``round(sqrt(n_c))``) and its own SMACOF, on the common scale; the forms are
  then placed side by side along ``x`` (largest component at the origin),
  separated by a gap of 0.1 of the largest form's radius, so the parts never
  overlap.  Vertices in no face are put at the origin.
* Fewer than 4 feature points (a tiny component, a blob with few
  extremities): the run goes ahead with the pairs there are; with fewer than
  two feature points there is no feature pair and the edges alone are already
  at their targets, so the form is the scaled input (stress 0).
"""

from __future__ import annotations

import time

import numpy as np

from ...kernels.sparse_pairs import SPARSE_SMACOF_DEFAULT
from ..conformal import EdgeTopology, conformal_factor, edge_topology, local_maxima, normalise_factor
from ..mesh import Mesh
from ..registry import register
from ..sparse_mds import SOLVERS, sparse_smacof

__all__ = ["feature_points", "euclidean_pairs", "euclidean_embedding", "BETA_RANDOM", "BETA_NORMALISED"]

#: default ``beta`` of ``euclidean_random`` (tuned on the built-in data set; docs/perf_euclidean.md)
BETA_RANDOM = 30.0
#: default ``beta`` of ``euclidean_normalised`` (tuned on the built-in data set; docs/perf_euclidean.md)
BETA_NORMALISED = 300.0
#: feature-pair target distance (Pickup et al. 2015), in units of the max radius
FEATURE_TARGET = 10.0
#: edge lengths are clamped at this fraction of the mean edge length for the weights
_EDGE_CLAMP = 1e-3
#: gap between the forms of separate components, in units of the largest form's radius
_GAP = 0.1


def feature_points(V, F, *, count: int | None = None, pad: bool, seed: int = 0, phi=None,
                   topology: EdgeTopology | None = None):
    """Feature points of one connected mesh: top conformal-factor 2-ring maxima.

    Parameters
    ----------
    V : (n, 3), F : (m, 3)
    count : int, optional
        How many (default ``round(sqrt(n))``).
    pad : bool
        Fill up to ``count`` with random vertices (the *random* variant) when
        there are fewer local maxima.
    seed : int
        Seed of the padding draw.
    phi : (n,) array_like, optional
        The conformal factor, if already computed.
    topology : EdgeTopology, optional
        :func:`~canonforms.canon.conformal.edge_topology` of ``F``, if already found.

    Returns
    -------
    idx : (k,) int64, the maxima by decreasing factor, then the random padding
    phi : (n,) float64, the conformal factor
    """
    n = len(V)
    topology = edge_topology(F, n) if topology is None else topology
    if phi is None:
        phi = conformal_factor(V, F, topology=topology)
    k = int(round(np.sqrt(n))) if count is None else int(count)
    if k < 0:
        raise ValueError(f"count must be >= 0, got {k}")
    idx = local_maxima(phi, F, rings=2, topology=topology)[:k]
    if pad and len(idx) < k:
        used = np.zeros(n, dtype=bool)
        used[idx] = True
        used[np.bincount(np.asarray(F).ravel(), minlength=n) == 0] = True  # never pad with a vertex in no face
        rest = np.flatnonzero(~used)
        extra = np.random.default_rng(seed).choice(rest, size=min(k - len(idx), len(rest)), replace=False)
        idx = np.r_[idx, np.sort(extra)]
    return np.asarray(idx, dtype=np.int64), phi


def euclidean_pairs(V, F, features, phi_normalised, *, beta: float, normalised: bool,
                    feature_target: float = FEATURE_TARGET, topology: EdgeTopology | None = None):
    """The weighted pair list of the Euclidean canonical form (module docstring).

    ``topology``: :func:`~canonforms.canon.conformal.edge_topology` of ``F``, if already found.

    Returns
    -------
    pairs : (p, 2) int64, delta : (p,) float64, weights : (p,) float64
        Edges first, then the feature pairs ``a < b`` (in feature order).
    """
    E = (edge_topology(F, len(V)) if topology is None else topology).edges
    # np.take: the same rows as V[E[:, 0]], gathered several times faster
    le = np.linalg.norm(np.take(V, E[:, 0], axis=0) - np.take(V, E[:, 1], axis=0), axis=1)
    floor = _EDGE_CLAMP * max(float(le.mean()) if len(le) else 0.0, np.finfo(float).tiny)
    we = beta / np.maximum(le, floor) ** 2
    f = np.asarray(features, dtype=np.int64)
    a, b = np.triu_indices(len(f), 1)
    fp = np.c_[f[a], f[b]]
    wf = 0.5 * (phi_normalised[f[a]] + phi_normalised[f[b]])
    if normalised:
        if len(E):
            we = we / len(E)
        if wf.sum() > 0:
            wf = wf / wf.sum()
    pairs = np.concatenate([E, fp]).astype(np.int64, copy=False)
    delta = np.concatenate([le, np.full(len(fp), float(feature_target))])
    return pairs, delta, np.concatenate([we, wf])


def _component_form(V, F, topo, *, beta, normalised, seed, max_iter, rtol, solver, device, tuning, stats,
                    topology_seconds):
    t1 = time.perf_counter()
    phi = conformal_factor(V, F, topology=topo, device=device)
    t2 = time.perf_counter()
    idx, _ = feature_points(V, F, pad=not normalised, seed=seed, phi=phi, topology=topo)
    pairs, delta, w = euclidean_pairs(V, F, idx, normalise_factor(phi), beta=beta, normalised=normalised,
                                      topology=topo)
    t3 = time.perf_counter()
    # one mesh component: its edges join every vertex of it
    res = sparse_smacof(pairs, delta, w, V, max_iter=max_iter, rtol=rtol, solver=solver, device=device, tuning=tuning,
                        connected=True)
    stats.append({"n": len(V), "features": len(idx), "pairs": len(pairs), "n_iter": res.n_iter,
                  "stress": res.stress, "solver": res.solver,
                  "seconds": {"topology": topology_seconds, "conformal_factor": t2 - t1, "features": t3 - t2,
                              "smacof_setup": res.timings["setup"], "iterations": res.timings["iterations"]}})
    return res.X


def euclidean_embedding(mesh: Mesh, *, beta: float, normalised: bool, seed: int = 0, max_iter: int = 100,
                        rtol: float = 1e-3, solver: str = "auto", device=None, tuning=SPARSE_SMACOF_DEFAULT,
                        stats: list | None = None) -> np.ndarray:
    """The Euclidean canonical form's vertices ``(n, 3)`` (both variants; module docstring).

    ``stats``, if a list, receives one dict a component (vertices, feature
    points, pairs, Guttman steps, final stress, solver, and the seconds of
    each stage: topology (the edge list), conformal factor (curvature
    included), features, SMACOF setup, iterations).
    """
    if not (np.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be a positive finite number, got {beta}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    V0, F = mesh.vertices, mesh.faces
    n = len(V0)
    t0 = time.perf_counter()
    topo = edge_topology(F, n)
    n_comp, lab = topo.components
    t_topo = time.perf_counter() - t0
    used = lab >= 0  # the vertices of some face
    Vu = V0 if used.all() else V0[used]
    c = Vu.mean(axis=0)
    r = float(np.max(np.linalg.norm(Vu - c, axis=1)))
    if r <= 0:
        raise ValueError("mesh has zero extent (all vertices at one point)")
    V = (V0 - c) / r
    stats = [] if stats is None else stats
    X = np.zeros((n, 3))
    forms = []
    for comp in range(n_comp):
        if n_comp == 1 and used.all():
            vid, Vc, Fc, tc = np.arange(n), V, F, topo  # the usual case: the whole mesh, its topology
        else:
            t0 = time.perf_counter()
            vid = np.flatnonzero(lab == comp)
            remap = np.full(n, -1, dtype=np.int64)
            remap[vid] = np.arange(len(vid))
            Vc, Fc = V[vid], remap[F[lab[F[:, 0]] == comp]]
            tc = edge_topology(Fc, len(vid))
            t_topo = time.perf_counter() - t0
        Xc = _component_form(Vc, Fc, tc, beta=beta, normalised=normalised, seed=seed + comp, max_iter=max_iter,
                             rtol=rtol, solver=solver, device=device, tuning=tuning, stats=stats,
                             topology_seconds=t_topo)
        forms.append((vid, Xc - Xc.mean(axis=0)))
    # side by side along x, largest component first (at the origin)
    forms.sort(key=lambda t: -len(t[0]))
    radius = [float(np.max(np.linalg.norm(Xc, axis=1))) for _, Xc in forms]
    gap = _GAP * max(radius)
    x = 0.0
    for k, (vid, Xc) in enumerate(forms):
        if k:
            x += radius[k - 1] + gap + radius[k]
        X[vid] = Xc + np.array([x, 0.0, 0.0])
    return X


_APPROX = ("beta is not given in the paper: tuned on the built-in data set (docs/perf_euclidean.md); "
           "disconnected meshes: one form a component, placed side by side")


@register("euclidean_random", label="Euclidean (random)", approximation=_APPROX)
def euclidean_random(mesh: Mesh, *, beta: float = BETA_RANDOM, seed: int = 0, max_iter: int = 100,
                     rtol: float = 1e-3, solver: str = "auto", device=None):
    """Euclidean canonical form, random padding (Pickup et al. 2015; module docstring).

    Parameters
    ----------
    beta : float
        Edge-weight factor (``w_e = beta / l_e^2``).
    seed : int
        Seed of the random feature-point padding.
    max_iter, rtol : SMACOF stopping rule (Pickup: 100 steps, ``stress(k-1)/stress(k) - 1 < 1e-3``).
    solver : {"auto", "factor", "cg"}
        Host sparse LU, device conjugate gradient (Warp devices), or
        ``"auto"``: CG on CUDA, the LU elsewhere (:func:`~canonforms.canon.sparse_mds.sparse_smacof`).
    device : None or str
    """
    return euclidean_embedding(mesh, beta=beta, normalised=False, seed=seed, max_iter=max_iter, rtol=rtol,
                               solver=solver, device=device)


@register("euclidean_normalised", label="Euclidean (normalised)", approximation=_APPROX)
def euclidean_normalised(mesh: Mesh, *, beta: float = BETA_NORMALISED, max_iter: int = 100, rtol: float = 1e-3,
                         solver: str = "auto", device=None):
    """Euclidean canonical form, normalised weights (Pickup et al. 2015; module docstring).

    Parameters
    ----------
    beta : float
        Edge-weight factor (``w_e = beta / (l_e^2 * n_edges)``).
    max_iter, rtol : SMACOF stopping rule (Pickup: 100 steps, ``stress(k-1)/stress(k) - 1 < 1e-3``).
    solver : {"auto", "factor", "cg"}
        Host sparse LU, device conjugate gradient (Warp devices), or
        ``"auto"``: CG on CUDA, the LU elsewhere (:func:`~canonforms.canon.sparse_mds.sparse_smacof`).
    device : None or str
    """
    return euclidean_embedding(mesh, beta=beta, normalised=True, max_iter=max_iter, rtol=rtol, solver=solver,
                               device=device)
