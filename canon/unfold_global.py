"""Local/global unfolding: the large-scale motion that local constraint sweeps cannot propagate.

Ascending the variance of a closed triangle mesh under edge-length
constraints with the Jacobi sweeps of :mod:`canonforms.kernels.unfold` moves
the surface only locally: the variance gradient is a pure dilation, the sweeps
undo it edge by edge, and the rotation of a whole limb about its joint (the
motion that unfolds a pose) has to diffuse through ``O((length/h)^2)`` sweeps;
moreover a closed triangulated surface is generically rigid in 3-D (Gluck
1975), so exact edge lengths admit no unfolding at all.  This module does
the large-scale step the way projective dynamics / as-rigid-as-possible
solvers do (Bouaziz et al. 2014; Sorkine & Alexa 2007): alternate

* a **local step**: per element, the closest rest-shaped target (an edge of
  its rest length along its current direction, or the best rotation of a
  vertex's 1-ring, by SVD), and
* a **global step**: one prefactored sparse solve
  ``(S + Q - mu I) X = b(targets)`` with ``S`` the graph/cotangent Laplacian of
  the elements, ``Q`` an optional PSD detail penalty (Liu's LLE term) and
  ``mu`` the weight of the spread ``sum_i |x_i - c|^2`` that pushes the
  vertices apart.

``mu = kappa * lambda_2`` with ``lambda_2`` the smallest non-zero eigenvalue
of ``S + Q``: ``kappa < 1`` keeps the system positive definite on centred
configurations, so every global step has a unique minimiser; the constant
(translation) mode is removed by re-centring.  The result is a smooth
unfolded pose with edge lengths kept approximately; the methods then hand it
to the projected-gradient kernel, which restores the constraints to its
stated tolerance.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .operators import cotan_laplacian, symmetric_factor
from .quality import unique_edges

__all__ = ["fiedler_value", "best_rotations", "distance_local_global", "arap_local_global", "arap_edges_local_global"]

#: squarings of the shifted Horn matrix: the power ``2**_SQUARINGS`` it is raised to
_SQUARINGS = 8


def best_rotations(S: np.ndarray, q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``R_i`` maximising ``tr(R_i^T S_i)`` (the ARAP local step), by Horn's quaternion method.

    Horn (1987): the unit quaternion of the best rotation is the top
    eigenvector of a symmetric 4 x 4 matrix ``N(S)``.  It is found by raising
    ``N + sigma I`` (``sigma = 2 ||S||_F`` makes it positive semi-definite,
    so the top eigenvalue dominates) to the power ``2**8`` by repeated
    squaring with renormalisation, applied to a start quaternion: vectorised
    over all vertices, and always a proper rotation (no reflection case).
    Where the two top eigenvalues of ``N`` nearly coincide (the rotation is
    then nearly undetermined), the result leans toward the start ``q0``.

    Parameters
    ----------
    S : (n, 3, 3) float64
        ``S_i = sum_j w_ij (x_i - x_j)(v_i - v_j)^T`` (current times rest).
    q0 : (n, 4) float64, optional
        Start quaternions ``(w, x, y, z)`` (default the identity), e.g. the
        previous local step's.

    Returns
    -------
    R : (n, 3, 3) float64
    q : (n, 4) float64
        Unit quaternions of ``R``.
    """
    M = np.swapaxes(S, 1, 2)  # Horn's sums are rest times current
    (xx, xy, xz), (yx, yy, yz), (zx, zy, zz) = ((M[:, a, 0], M[:, a, 1], M[:, a, 2]) for a in range(3))
    N = np.stack([np.stack([xx + yy + zz, yz - zy, zx - xz, xy - yx], -1),
                  np.stack([yz - zy, xx - yy - zz, xy + yx, zx + xz], -1),
                  np.stack([zx - xz, xy + yx, -xx + yy - zz, yz + zy], -1),
                  np.stack([xy - yx, zx + xz, yz + zy, -xx - yy + zz], -1)], -2)
    sigma = 2.0 * np.sqrt(np.sum(S * S, axis=(1, 2)))
    Bm = N + sigma[:, None, None] * np.eye(4)[None]
    for _ in range(_SQUARINGS):
        Bm = Bm @ Bm
        Bm /= np.maximum(np.abs(Bm).max(axis=(1, 2), keepdims=True), 1e-300)
    if q0 is None:
        q0 = np.tile([1.0, 0.0, 0.0, 0.0], (len(S), 1))
    # a small generic component: q0 exactly orthogonal to the top eigenvector would stay there
    q = np.einsum("nab,nb->na", Bm, q0 + 1e-3 * np.array([0.5, 0.3, 0.2, 0.1]))
    nq = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(nq > 0, q / np.where(nq > 0, nq, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    w, x, y, z = q.T
    R = np.stack([np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                  np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1),
                  np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1)], -2)
    return R, q


def fiedler_value(S: sp.spmatrix) -> float:
    """Smallest non-zero eigenvalue of a PSD matrix whose null space is the constants.

    Computed by shift-invert Lanczos just below zero (two eigenpairs: the
    constant one and the next), the shifted matrix factored once by
    :func:`~canonforms.canon.operators.symmetric_factor` (positive definite:
    diagonal pivots); ``ValueError`` when the graph is disconnected (a
    second zero eigenvalue).
    """
    n = S.shape[0]
    v0 = np.random.default_rng(0).uniform(-1.0, 1.0, n)
    scale = float(abs(S.diagonal()).mean()) or 1.0
    sigma = -1e-6 * scale
    try:
        lu = symmetric_factor(S - sigma * sp.identity(n), ordering="MMD_AT_PLUS_A")
        inv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
        ev = spla.eigsh(S, k=2, sigma=sigma, which="LM", v0=v0, OPinv=inv, return_eigenvectors=False)
    except (spla.ArpackNoConvergence, RuntimeError):
        import scipy.linalg as la

        ev = la.eigh(S.toarray(), eigvals_only=True, subset_by_index=[0, 1])
    lam = float(np.max(ev))
    if lam <= 1e-10 * scale:
        raise ValueError("the element graph is disconnected (a second zero eigenvalue); unfold each component")
    return lam


def _factor(S: sp.spmatrix, mu: float):
    # S - mu I has one negative eigenvalue (-mu, the constants): diagonal pivots unless tiny
    return symmetric_factor(S - mu * sp.identity(S.shape[0]), ordering="MMD_AT_PLUS_A", pivot_threshold=0.1)


def distance_local_global(X0, pairs, lengths, weights, *, lower=None, Q=None, kappa: float = 0.5,
                          iterations: int = 30) -> np.ndarray:
    """Push vertices apart while keeping pair distances (projective dynamics for distance constraints).

    Minimises ``sum_k w_k |x_i - x_j - t_k|^2 + tr(X^T Q X) / 2 - mu sum_i |x_i - c|^2 / 2``
    (the ``1/2`` of the pair term folded into ``w``), with the local target
    ``t_k = l_k (x_i - x_j) / |x_i - x_j|`` (for a lower-bound pair,
    ``max(l_k, |x_i - x_j|)`` along the same direction).

    Parameters
    ----------
    X0 : (n, 3) float64
        Start (and rest) positions.
    pairs : (p, 2) int, lengths : (p,) float, weights : (p,) float
    lower : (p,) bool, optional
        Pairs that are lower bounds only.
    Q : (n, n) sparse PSD, optional
        Detail penalty (rows summing to zero).
    kappa : float
        ``mu = kappa * lambda_2(S + Q)`` (see the module docstring), in ``[0, 1)``.
    iterations : int

    Returns
    -------
    X : (n, 3) float64, centred.
    """
    X = np.array(X0, dtype=np.float64)
    n = len(X)
    pairs = np.asarray(pairs, dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    w = np.asarray(weights, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.float64)
    lower = np.zeros(len(pairs), bool) if lower is None else np.asarray(lower, bool)
    Wm = sp.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    S = (sp.diags(np.asarray(Wm.sum(axis=1)).ravel()) - Wm).tocsr()
    if Q is not None:
        S = (S + sp.csr_matrix(Q)).tocsr()
    lu = _factor(S, kappa * fiedler_value(S))
    D = sp.csr_matrix((np.r_[w, -w], (np.r_[i, j], np.r_[np.arange(len(w)), np.arange(len(w))])), shape=(n, len(w)))
    X -= X.mean(axis=0)
    for _ in range(int(iterations)):
        d = X[i] - X[j]
        L = np.linalg.norm(d, axis=1)
        L = np.where(L > 0, L, 1.0)
        target = np.where(lower, np.maximum(lengths, L), lengths)
        t = d * (target / L)[:, None]
        X = lu.solve(np.asarray(D @ t))
        X -= X.mean(axis=0)
    return X


def arap_local_global(V, F, *, X0=None, kappa: float = 0.3, iterations: int = 30, device=None,
                      tuning=None) -> np.ndarray:
    """Push vertices apart under the as-rigid-as-possible (linear FE) energy of the surface.

    Minimises ``E_arap(X) - mu sum_i |x_i - c|^2 / 2`` where
    ``E_arap = 1/2 sum_i sum_{j in N(i)} w_ij |(x_i - x_j) - R_i (v_i - v_j)|^2``
    with cotangent weights ``w_ij`` (the linear finite-element stiffness of
    the rest surface; negative weights of obtuse triangles are clamped to 0,
    which keeps the system PSD), rotations ``R_i`` of the 1-ring covariance
    by :func:`best_rotations` (warm-started from the previous step).

    Parameters
    ----------
    V : (n, 3) float64
        Rest positions.
    F : (m, 3) int64
    X0 : (n, 3), optional
        Start (default ``V``).
    kappa : float
        ``mu = kappa * lambda_2(L)``, in ``[0, 1)``.
    iterations : int
    device, tuning
        Where the local step runs: see :func:`arap_edges_local_global`.

    Returns
    -------
    X : (n, 3) float64, centred.
    """
    V = np.asarray(V, dtype=np.float64)
    E = unique_edges(F)
    i, j = E[:, 0], E[:, 1]
    Lc = cotan_laplacian(V, F).tocsr()
    w = -np.asarray(Lc[i, j]).ravel()
    return arap_edges_local_global(V, E, w, X0=X0, kappa=kappa, iterations=iterations, device=device, tuning=tuning)


def arap_edges_local_global(V, E, w, *, X0=None, kappa: float = 0.3, iterations: int = 30, device=None,
                            tuning=None) -> np.ndarray:
    """:func:`arap_local_global` over any element graph: edges ``E (e, 2)`` with stiffness weights ``w (e,)``.

    The surface row passes the cotangent weights of the triangles; the
    volumetric one (:mod:`canonforms.canon.tet`) the off-diagonal of the
    linear finite-element stiffness matrix of a tetrahedral mesh.  Negative
    weights are clamped to 0 (zero weights to ``1e-3`` of the mean), which
    keeps the system PSD.

    The local step (rotations and the right-hand side) runs on ``device``
    (:class:`canonforms.kernels.arap_local.ArapLocalStep`, float64); the
    global step's prefactored sparse solve on the host.  On ``"cpu"`` with
    ``tuning.host_on_cpu`` (:class:`canonforms.kernels.unfold.UnfoldTuning`),
    or where Warp cannot compile CPU kernels, the local step is the
    vectorised numpy one (:func:`best_rotations`): the same arithmetic.
    """
    from ..kernels.arap_local import ArapLocalStep
    from ..kernels.device import resolve_device
    from ..kernels.unfold import UnfoldTuning, warp_cpu_compiles

    tuning = tuning or UnfoldTuning()
    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    E = np.asarray(E, dtype=np.int64)
    i, j = E[:, 0], E[:, 1]
    w = np.maximum(np.asarray(w, dtype=np.float64), 0.0)
    w = np.where(w > 0, w, 1e-3 * (w.mean() if w.any() else 1.0))
    Wm = sp.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    S = (sp.diags(np.asarray(Wm.sum(axis=1)).ravel()) - Wm).tocsr()
    lu = _factor(S, kappa * fiedler_value(S))
    X = (V if X0 is None else np.asarray(X0, dtype=np.float64)).copy()
    X -= X.mean(axis=0)
    dev = resolve_device(device)
    if dev.is_warp and dev.name == "cpu" and (tuning.host_on_cpu or not warp_cpu_compiles()):
        local = _HostArapLocal(V, E, w)
    else:
        Wm.sort_indices()
        local = ArapLocalStep(V, Wm.indptr, Wm.indices, Wm.data, device=dev)
    for _ in range(int(iterations)):
        X = lu.solve(local.rhs(X))
        X -= X.mean(axis=0)
    return X


class _HostArapLocal:
    """The ARAP local step in numpy: :func:`best_rotations` of the edge covariances, then the right-hand side."""

    def __init__(self, V, E, w):
        n, ne = len(V), len(E)
        self._i, self._j = E[:, 0], E[:, 1]
        self._w = w
        self._dV = V[self._i] - V[self._j]
        e = np.arange(ne)
        self._both = sp.csr_matrix((np.ones(2 * ne), (np.r_[self._i, self._j], np.r_[e, e])), shape=(n, ne))
        self._signed = sp.csr_matrix((np.r_[np.ones(ne), -np.ones(ne)], (np.r_[self._i, self._j], np.r_[e, e])),
                                     shape=(n, ne))
        self._q = None

    def rhs(self, X: np.ndarray) -> np.ndarray:
        i, j, w, dV = self._i, self._j, self._w, self._dV
        dX = X[i] - X[j]
        P = w[:, None, None] * dX[:, :, None] * dV[:, None, :]  # (e, 3, 3)
        C = np.asarray(self._both @ P.reshape(len(w), 9)).reshape(-1, 3, 3)
        R, self._q = best_rotations(C, self._q)
        be = w[:, None] * np.einsum("eab,eb->ea", 0.5 * (R[i] + R[j]), dV)
        return np.asarray(self._signed @ be)
