"""Row 14 of the paper's tables: detail-preserving unfolding without geodesics (Sahillioglu & Kavan 2016).

The method moves the vertices as far apart from each other as possible
(the spread ``sum_{i<j} |x_i - x_j|^2 = n sum_i |x_i - c|^2``) under a
finite-element regulariser that keeps the shape locally rigid.  It uses no
geodesic distances, so a fused limb (topological noise) changes only the
surface near the fusion, not the whole metric.

The paper regularises a tetrahedral mesh of the volume.  ``volume="tet"``
does so where the optional extra ``tet`` is installed (pytetwild, MPL-2.0:
fTetWild; TetGen is AGPL and stays out): the volume is meshed
(:func:`canonforms.canon.tet.tetrahedralize`; fTetWild re-meshes the
surface), every input vertex is embedded in it by barycentric coordinates
(:func:`canonforms.canon.tet.embed`) and follows the tets.
``volume="surface"`` regularises the surface itself; ``"auto"`` (default)
takes ``"tet"`` where the extra is importable, else ``"surface"``.

1. **large-scale unfolding** (:func:`canonforms.canon.unfold_global.arap_edges_local_global`):
   local/global minimisation of the as-rigid-as-possible energy with
   linear FE weights (the surface's cotangent weights, or the tet mesh's
   stiffness matrix) minus ``mu`` times the spread,
   ``mu = kappa * lambda_2`` of the stiffness matrix (the local step on
   ``device``, the prefactored global solve on the host); on a tet mesh the
   surface vertices are then read off their tets;
2. the uniform scale that best restores the edge lengths;
3. **constraint projection** by the projected-gradient kernel
   (:func:`canonforms.canon.unfold.unfold`): ``settle`` Jacobi sweeps in
   which every edge keeps its length (hard) and every pair of vertices
   opposite an interior edge keeps its distance as a spring of stiffness
   ``bending`` (the mass-spring surrogate of the FE bending stiffness);
   then the polish, Chebyshev-accelerated sweeps onto the edges alone,
   until the largest relative edge error is ``<= tol`` or ``max_polish``
   sweeps ran.

Edge tolerance: the polish holds every edge of the 1,000-vertex test
humanoid to a mean relative error ``<= 5e-3`` and a largest ``<= 0.1``
(tests/test_unfold_methods.py, every backend); over the built-in data set
the mean is 0.8 %, the worst mesh's mean 2.2 % and the largest single edge
0.45 (docs/perf_unfold.md).  The ``tol = 1e-2`` target is met on average,
not on every edge: a closed surface is generically rigid (Gluck 1975), so
an unfolded pose has no exact-length surface near it and the polish ends in
a least-squares state with a few edges at several per cent
(``info.violation``; the spread of the large-scale stage, ``kappa``, sets
how far).  Works on any mesh (non-manifold and non-watertight input
included: the energy is a sum over edges); :func:`yusuf_form` needs a
connected edge graph (else ``ValueError``), and the registered ``yusuf``
unfolds a disconnected mesh one component at a time.  No random numbers:
deterministic.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from ..registry import register
from ..unfold import (DistanceConstraints, bending_pairs, edge_constraints, edge_scale, normalise_rms, polish_sweeps,
                      unfold)
from ..tet import embed, have_tetwild, tet_edges_and_weights, tetrahedralize
from ..unfold_global import arap_edges_local_global, arap_local_global

__all__ = ["yusuf_form"]


def yusuf_form(V, F, *, volume: str = "auto", kappa: float = 0.6, global_iterations: int = 20,
               bending: float = 0.5, iterations: int = 0, eta: float = 0.01, settle: int = 200, tol: float = 1e-2,
               max_polish: int | None = None,
               device=None, tuning=None):
    """Yusuf's (Sahillioglu & Kavan 2016) unfolded form of ``(V, F)``; see the module docstring.

    Returns
    -------
    X : (n, 3) float64
        At the input's scale, centred at the origin.
    info : UnfoldResult
        Of the constraint-projection stage.
    """
    if not 0 <= kappa < 1:
        raise ValueError(f"kappa must lie in [0, 1), got {kappa}")
    if not 0 < bending <= 1:
        raise ValueError(f"bending must lie in (0, 1], got {bending}")
    if volume not in ("auto", "surface", "tet"):
        raise ValueError(f"volume must be 'auto', 'surface' or 'tet', got {volume!r}")
    if volume == "auto":
        volume = "tet" if have_tetwild() else "surface"
    X, r = normalise_rms(np.asarray(V, dtype=np.float64))
    Vn = X.copy()
    edges = edge_constraints(Vn, F)
    cons = edges
    P = bending_pairs(F)
    if len(P):
        lp = np.linalg.norm(Vn[P[:, 1]] - Vn[P[:, 0]], axis=1)
        cons = DistanceConstraints.concat(edges, DistanceConstraints.from_lengths(P, lp, stiffness=bending))
    if volume == "tet":
        P, T = tetrahedralize(Vn, F)
        Et, wt = tet_edges_and_weights(P, T)
        X = embed(Vn, P, T) @ arap_edges_local_global(P, Et, wt, kappa=kappa, iterations=global_iterations,
                                                      device=device, tuning=tuning)
    else:
        X = arap_local_global(Vn, F, kappa=kappa, iterations=global_iterations, device=device, tuning=tuning)
    X = X * edge_scale(X, edges.pairs, edges.lo)
    if max_polish is None:
        max_polish = polish_sweeps(len(X))
    res = unfold(X, cons, a=1.0, eta=eta, iterations=iterations, settle=settle, tol=tol, max_polish=max_polish,
                 device=device, tuning=tuning)
    return (res.X - res.X.mean(axis=0)) * r, res


@register("yusuf", label="Yusuf", approximation=(
    "surface ARAP (cotangent FE) regulariser instead of a tetrahedral FEM; spread pushed by local/global solves,"
    " edges restored by the projected-gradient kernel"))
def yusuf(mesh: Mesh, *, volume: str = "auto", kappa: float = 0.6, global_iterations: int = 20, bending: float = 0.5,
          iterations: int = 0, eta: float = 0.01, settle: int = 200, tol: float = 1e-2, max_polish: int | None = None,
          tuning=None, device=None):
    """Sahillioglu & Kavan (2016) unfolding canonical form, on the surface.

    Parameters
    ----------
    volume : {"auto", "surface", "tet"}
        FE regulariser on the surface or on a tetrahedral mesh of the volume
        (module docstring; "tet" needs the extra ``tet`` and a closed surface).
    kappa : float
        Spread weight as a fraction of the stiffness matrix's smallest
        non-zero eigenvalue (in ``[0, 1)``).  Default 0.6, tuned on the
        built-in data set (``bench/tune_unfold.py``, docs/perf_unfold.md):
        the best CM-BOF FT / DCG of the grid 0.1, 0.3, 0.6 over 3 codebook
        seeds, beyond their spread; a larger kappa unfolds more (lower pose
        residual) and stretches more edges.
    global_iterations : int
        Local/global ARAP iterations (default 20).
    bending : float
        Stiffness of the bending springs (default 0.5).
    iterations, eta, settle, tol, max_polish :
        As in :func:`canonforms.canon.methods.liu.liu` (defaults 0, 0.01,
        200 sweeps, 1e-2 and 1,000 sweeps per 2,000 vertices).
    tuning : UnfoldTuning, optional

    A disconnected mesh is unfolded one connected component at a time, each
    form moved rigidly onto its component's place in the input
    (:func:`canonforms.canon.methods.components.per_component`); pieces
    of fewer than 4 vertices and vertices in no face stay where they are.
    """
    from .components import per_component

    def form(V, F):
        return yusuf_form(V, F, volume=volume, kappa=kappa, global_iterations=global_iterations, bending=bending,
                          iterations=iterations, eta=eta, settle=settle, tol=tol, max_polish=max_polish,
                          device=device, tuning=tuning)[0]

    return per_component(mesh, form, align=True)
