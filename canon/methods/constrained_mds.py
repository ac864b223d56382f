"""Row 6 of the paper's tables: constrained MDS (Sahillioglu 2015), the original mesh deformed toward its MDS pose.

Sahillioglu, "A shape deformation algorithm for constrained multidimensional
scaling" (Computers & Graphics, 2015): an MDS embedding of the geodesic
metric gives the pose-neutral *positions*; instead of replacing the mesh by
the embedding (which smooths and distorts its details), the original mesh is
deformed toward it under a deformation regulariser that allows large motions
and keeps the surface's local shape.  Here:

1. ``n_landmarks`` farthest-point samples of the geodesic metric
   (:func:`canonforms.canon.sampling.farthest_point_sampling`) and their
   geodesic rows ``D (q, n)``;
2. classical scaling of the landmarks extended to every vertex by landmark
   MDS (:func:`canonforms.canon.mds.landmark_mds`, de Silva & Tenenbaum);
3. that embedding rigidly aligned onto the mesh
   (:func:`canonforms.canon.procrustes.procrustes`; the embedding's mirror
   image is tried too, since classical scaling fixes axes only up to sign,
   and the better-fitting proper rotation is kept: the mesh is never turned
   inside out), after the uniform scale that matches its edge lengths to
   the mesh's (see :func:`aligned_embedding`);
4. the *original* mesh deformed as-rigidly-as-possible
   (:class:`canonforms.canon.arap.ARAP`, cotangent weights) with the
   landmark vertices as soft handles pulled to their aligned embedding
   positions, the targets reached in ``n_steps`` stages.

A disconnected mesh is processed one connected component at a time
(:func:`canonforms.canon.methods.components.per_component`).

How it departs from the paper: the paper's regulariser is volumetric
(registration of a tetrahedralisation); this row uses the surface ARAP
energy (no tetrahedral mesh, so it also runs on non-watertight input) and
soft landmark handles.  Handle weight, landmark count and step schedule are
not given in the paper (*unverified*; chosen on the built-in data set, see
the parameters).
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from ..registry import register
from .components import per_component

__all__ = ["constrained_mds", "aligned_embedding"]


def aligned_embedding(V: np.ndarray, F: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``X (n, 3)`` scaled to the mesh's edge lengths and moved by the proper rigid motion that best fits it to ``V``.

    Scale: the least-squares factor ``s`` that makes the embedding's edge
    lengths match the mesh's (``s l'_e ~ l_e`` over the edges of ``F``, the
    scale of :func:`canonforms.canon.quality.edge_length_distortion`).  An
    MDS embedding of geodesics is larger than the shape where the surface is
    curved (a sphere's embedding is a larger sphere), and as-rigid-as-possible
    targets at the wrong scale would stretch the surface.  Rotation: both
    ``s X`` and its mirror image ``s X * (-1, 1, 1)`` are fitted with a rotation
    (no reflection) and the better fit is returned, so an embedding that is a
    mirror image of the mesh's pose is flipped before it is used as a target.
    """
    from ..procrustes import procrustes
    from ..quality import unique_edges

    E = unique_edges(F)
    l0 = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    l1 = np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)
    den = float(l1 @ l1)
    Xs = X * (float(l0 @ l1) / den if den > 0 else 1.0)
    best, best_r = None, np.inf
    for sign in (1.0, -1.0):
        Xm = Xs * np.array([sign, 1.0, 1.0])
        Y = procrustes(V, Xm, scale=False, reflection=False).apply(Xm)
        r = float(((Y - V) ** 2).sum())
        if r < best_r:
            best, best_r = Y, r
    return best


def _check_positive_int(name, val, lo=1):
    if isinstance(val, (bool, np.bool_)) or not isinstance(val, (int, np.integer)) or val < lo:
        raise ValueError(f"{name} must be an int >= {lo}, got {val!r}")


@register("constrained_mds", label="Constrained MDS",
          approximation="surface ARAP with soft landmark handles instead of the paper's volumetric registration")
def constrained_mds(mesh: Mesh, *, device=None, n_landmarks: int = 100, handle_weight: float = 0.3,
                    n_steps: int = 4, max_iter: int = 10, geodesic_method: str = "fmm", seed: int = 0):
    """The original mesh deformed as-rigidly-as-possible toward its landmark-MDS pose.

    Parameters
    ----------
    mesh : Mesh
    device : None or str
        Where the landmark geodesics run (the rest is host numpy/scipy).
    n_landmarks : int
        Farthest-point landmarks (default 100; at least 4, capped at the
        vertex count).  They are the ARAP handles too.
    handle_weight : float
        Soft-handle weight relative to the mean diagonal of the cotangent
        Laplacian (default 0.3: on the built-in data set larger weights did
        not bring two poses closer but cost detail; the figures are in
        ``docs/perf_constrained_lian.md``).
    n_steps : int
        Stages in which the targets move from the rigidly placed mesh to the
        embedding (default 4; far targets in one stage flip cells).
    max_iter : int
        ARAP iterations a stage (default 10).
    geodesic_method : {"fmm", "heat", "graph"}
    seed : int
        Seeds the first farthest-point sample.

    Returns
    -------
    (n, 3) float64
        Deformed vertices (the registry keeps the input faces).
    """
    from ..arap import ARAP
    from ..geodesics import finite_distances
    from ..mds import landmark_mds
    from ..sampling import farthest_point_sampling

    _check_positive_int("n_landmarks", n_landmarks, 4)
    _check_positive_int("n_steps", n_steps)
    _check_positive_int("max_iter", max_iter)
    if not (np.isfinite(handle_weight) and handle_weight > 0):
        raise ValueError(f"handle_weight must be positive and finite, got {handle_weight!r}")
    if geodesic_method not in ("fmm", "heat", "graph"):
        raise ValueError(f"geodesic_method must be 'fmm', 'heat' or 'graph', got {geodesic_method!r}")
    if mesh.n_vertices < 4:
        raise ValueError(f"constrained_mds needs at least 4 vertices, got {mesh.n_vertices}")

    def form(V, F):
        q = min(int(n_landmarks), len(V))
        idx, DL = farthest_point_sampling(V, F, q, seed=seed, method=geodesic_method, device=device)
        if not DL.max() < np.inf:
            # a component joined only through a vertex can still have unreachable rows
            DL = finite_distances(DL, fill="max")
        X = landmark_mds(DL, idx, 3)
        Y = aligned_embedding(V, F, X)
        solver = ARAP(V, F, idx, soft_weight=handle_weight)
        return solver.deform(Y[idx], n_steps=int(n_steps), max_iter=int(max_iter)).vertices

    return per_component(mesh, form)
