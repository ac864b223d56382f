"""Quality measures of a canonical form against its input mesh.

Every function takes the input ``mesh`` (or its vertices) and a form with the
*same faces* (what every registered method returns), so vertex ``i`` of one
corresponds to vertex ``i`` of the other.

* :func:`edge_length_distortion` -- mean (and max) relative change of edge
  lengths, after the uniform scale that best matches the form's edge lengths
  to the input's (least squares), because MDS forms are defined up to scale
  only for the methods that rescale: ``|s l'_e - l_e| / l_e``.
* :func:`laplacian_detail_error` -- how well surface detail survives:
  differential (Laplacian) coordinates ``delta = L_u X`` with the uniform
  graph Laplacian (``delta_i = x_i - mean of its neighbours``).  The vectors
  turn with the part they sit on, so their *magnitudes* are compared:
  ``sum_i | s |delta'_i| - |delta_i| | / sum_i |delta_i|`` with ``s`` the
  edge-length scale.  A rigidly moved part keeps its detail exactly (error 0);
  smoothing or flattening detail raises it.
* :func:`pose_residual` -- the similarity-aligned Procrustes distance between
  two meshes with shared connectivity (two poses of one subject, or their
  canonical forms), normalised by the RMS radius of the first: the number the
  benchmark reports as "pose residual".

Invariants: all three are zero for an identical pair and unchanged by a
rigid motion (and a uniform scale) of the form.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import Mesh, unique_edges
from .procrustes import procrustes_residual

__all__ = ["unique_edges", "edge_length_distortion", "laplacian_detail_error", "pose_residual"]


def _vertices(x) -> np.ndarray:
    V = x.vertices if isinstance(x, Mesh) else np.asarray(x, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"expected a Mesh or (n, 3) vertices, got shape {V.shape}")
    return np.asarray(V, dtype=np.float64)


def _pair(mesh: Mesh, form):
    X = _vertices(form)
    if X.shape != mesh.vertices.shape:
        raise ValueError(f"form has {X.shape} vertices, the mesh {mesh.vertices.shape}: not the same connectivity")
    if not np.all(np.isfinite(X)):
        raise ValueError("form has non-finite vertices")
    return np.asarray(mesh.vertices, dtype=np.float64), X


def edge_length_distortion(mesh: Mesh, form, *, rescale: bool = True) -> dict:
    """Relative edge-length change of ``form`` against ``mesh``.

    Returns ``{"mean": ..., "max": ..., "scale": s}`` with the per-edge error
    ``|s l'_e - l_e| / l_e`` over edges of non-zero input length; ``s`` is the
    least-squares scale (``rescale=True``) or 1.
    """
    V, X = _pair(mesh, form)
    E = unique_edges(mesh.faces)
    l0 = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    l1 = np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)
    ok = l0 > 0
    if not np.any(ok):
        raise ValueError("mesh has no edge of non-zero length")
    l0, l1 = l0[ok], l1[ok]
    s = float((l0 @ l1) / (l1 @ l1)) if rescale and (l1 @ l1) > 0 else 1.0
    err = np.abs(s * l1 - l0) / l0
    return {"mean": float(err.mean()), "max": float(err.max()), "scale": s}


def _uniform_laplacian(F: np.ndarray, n: int) -> sp.csr_matrix:
    E = unique_edges(F)
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n)).tocsr()
    deg = np.asarray(A.sum(axis=1)).ravel()
    inv = np.divide(1.0, deg, out=np.zeros(n), where=deg > 0)
    return sp.identity(n, format="csr") - sp.diags(inv) @ A


def laplacian_detail_error(mesh: Mesh, form, *, rescale: bool = True) -> float:
    """Relative change of the differential-coordinate magnitudes (see the module docstring).

    ``rescale=True`` first applies the edge-length scale of
    :func:`edge_length_distortion`, so a form that is a uniformly scaled copy
    scores 0.
    """
    V, X = _pair(mesh, form)
    L = _uniform_laplacian(mesh.faces, len(V))
    d0 = np.linalg.norm(L @ V, axis=1)
    d1 = np.linalg.norm(L @ X, axis=1)
    s = edge_length_distortion(mesh, X, rescale=rescale)["scale"]
    total = d0.sum()
    if total <= 0:
        return 0.0
    return float(np.abs(s * d1 - d0).sum() / total)


def pose_residual(a, b, *, scale: bool = True, reflection: bool = True) -> float:
    """Normalised Procrustes distance between two vertex sets of shared connectivity.

    ``b`` is aligned to ``a`` by the best similarity (``scale=True``) with a
    reflection allowed (``reflection=True``: canonical forms are defined up to
    a mirror image); the RMS residual is divided by the RMS radius of ``a``.
    """
    A, B = _vertices(a), _vertices(b)
    if A.shape != B.shape:
        raise ValueError(f"pose_residual needs shared connectivity, got {A.shape} and {B.shape} vertices")
    return procrustes_residual(A, B, scale=scale, reflection=reflection, normalise=True)
