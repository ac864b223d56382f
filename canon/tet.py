"""Tetrahedral meshes of a surface's volume: fTetWild through ``pytetwild``, FE stiffness, barycentric embedding.

The optional extra ``tet`` (``pip install canonforms[tet]``) brings
``pytetwild`` (MPL-2.0; a wrapper of fTetWild, Hu et al. 2020, "Fast
Tetrahedral Meshing in the Wild") and ``pyvista`` (MIT), which ``pytetwild``
imports at package import.  fTetWild meshes the volume inside an envelope of
the input surface (``epsilon`` of the bounding-box diagonal) and re-meshes
the surface: the input vertices are not tet vertices, so each is embedded in
the tetrahedral mesh by barycentric coordinates (:func:`embed`) and follows
the tet mesh's deformation.

Linear finite elements: per tetrahedron ``t`` with volume ``|t|`` and
barycentric gradients ``g_a`` (``a = 0..3``), the stiffness matrix is
``K_ab = |t| g_a . g_b`` summed over the tets; ``-K_ij`` (``i != j``) is the
weight of edge ``ij`` in the volumetric as-rigid-as-possible energy (the 3-D
analogue of the cotangent weights).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["have_tetwild", "tetrahedralize", "tet_edges_and_weights", "embed"]


def have_tetwild() -> bool:
    """Whether the optional extra ``tet`` (pytetwild) is importable."""
    try:
        import pytetwild  # noqa: F401
    except ImportError:
        return False
    return True


def tetrahedralize(V, F, *, edge_length_fac: float = 0.05, epsilon: float = 1e-3, optimize: bool = True,
                   num_threads: int = 0):
    """Tetrahedral mesh ``(P (m, 3) float64, T (k, 4) int64)`` of the volume inside ``(V, F)`` (fTetWild).

    ``edge_length_fac``: target tet edge length over the bounding-box
    diagonal; ``epsilon``: envelope of the re-meshed surface, same unit.
    ValueError when the extra is missing or fTetWild returns no tetrahedra.
    fTetWild writes a scratch file (``__tracked_surface.stl``) into the
    working directory, so the call runs in a temporary directory (a
    process-wide ``chdir`` for its duration: not for concurrent threads).
    """
    import os
    import tempfile

    try:
        import pytetwild
    except ImportError as exc:
        raise ValueError("volume='tet' needs the optional extra 'tet' (pip install canonforms[tet]:"
                         " pytetwild, MPL-2.0)") from exc
    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="canonforms_tet_") as tmp:
        os.chdir(tmp)
        try:
            P, T = pytetwild.tetrahedralize(np.ascontiguousarray(V, dtype=np.float64),
                                            np.ascontiguousarray(F, dtype=np.int32), edge_length_fac=edge_length_fac,
                                            epsilon=epsilon, optimize=optimize, num_threads=num_threads, quiet=True)
        finally:
            os.chdir(here)
    P, T = np.asarray(P, dtype=np.float64), np.asarray(T, dtype=np.int64)
    if T.ndim != 2 or T.shape[1] != 4 or len(T) == 0:
        raise ValueError("fTetWild returned no tetrahedra (is the surface closed?)")
    return P, T


def _gradients(P, T):
    """Barycentric gradients ``(k, 4, 3)`` and signed volumes ``(k,)`` of the tets."""
    D = np.stack([P[T[:, 1]] - P[T[:, 0]], P[T[:, 2]] - P[T[:, 0]], P[T[:, 3]] - P[T[:, 0]]], axis=1)  # (k, 3, 3)
    vol = np.linalg.det(D) / 6.0
    ok = np.abs(vol) > 1e-300
    G = np.zeros((len(T), 4, 3))
    Dinv = np.linalg.inv(np.where(ok[:, None, None], D, np.eye(3)))  # rows of D^-T: gradients of l1..l3
    G[:, 1:] = np.swapaxes(Dinv, 1, 2)
    G[:, 0] = -G[:, 1:].sum(axis=1)
    G[~ok] = 0.0
    return G, vol


def tet_edges_and_weights(P, T):
    """Unique tet edges ``(e, 2)`` and their FE weights ``-K_ij`` (module docstring)."""
    G, vol = _gradients(P, T)
    Kt = np.abs(vol)[:, None, None] * np.einsum("tac,tbc->tab", G, G)  # (k, 4, 4)
    a, b = np.triu_indices(4, 1)
    i, j = T[:, a].ravel(), T[:, b].ravel()
    val = -Kt[:, a, b].ravel()
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    n = len(P)
    M = sp.coo_matrix((val, (lo, hi)), shape=(n, n)).tocsr()
    M.sum_duplicates()
    M = M.tocoo()
    return np.stack([M.row, M.col], axis=1).astype(np.int64), M.data


def embed(X, P, T, *, candidates: int = 16) -> sp.csr_matrix:
    """Barycentric embedding ``B (len(X), len(P))``: ``B @ P`` reproduces the points ``X``.

    Each point takes the tet, among the ``candidates`` whose centroids are
    nearest, in which its smallest barycentric coordinate is largest (the
    containing tet when there is one; points just outside the re-meshed
    surface, within fTetWild's envelope, take the nearest tet and are
    extrapolated from it, exactly: the affine map of a tet reproduces every
    point of space).
    """
    from scipy.spatial import cKDTree

    X = np.asarray(X, dtype=np.float64)
    C = P[T].mean(axis=1)
    k = min(candidates, len(T))
    _, cand = cKDTree(C).query(X, k=k)
    cand = cand.reshape(len(X), k)
    G, vol = _gradients(P, T)
    # barycentric coordinates of X in every candidate: l_a = g_a . (x - p_0) for a >= 1, l_0 = 1 - sum
    d = X[:, None, :] - P[T[cand, 0]]  # (q, k, 3)
    L = np.einsum("qkac,qkc->qka", G[cand][:, :, 1:], d)
    L = np.concatenate([1.0 - L.sum(axis=2, keepdims=True), L], axis=2)  # (q, k, 4)
    score = np.where(np.abs(vol[cand]) > 1e-300, L.min(axis=2), -np.inf)
    best = np.argmax(score, axis=1)
    q = np.arange(len(X))
    tet = cand[q, best]
    lam = L[q, best]
    return sp.csr_matrix((lam.ravel(), (np.repeat(q, 4), T[tet].ravel())), shape=(len(X), len(P)))
