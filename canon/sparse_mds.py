"""SMACOF with sparse weights: only a given pair list carries weight (Euclidean canonical forms).

Minimises the raw stress ``sigma(X) = sum_{(i,j) in pairs} w_ij (delta_ij -
||x_i - x_j||)^2`` by Guttman iterations ``V X_{k+1} = B(X_k) X_k`` (de Leeuw
1977; Borg & Groenen, *Modern Multidimensional Scaling*, ch. 8), ``V`` the
weight Laplacian.  ``B(X) X`` and the stress come from one O(pairs) device pass
(:mod:`canonforms.kernels.sparse_smacof`); the linear system is solved

* ``solver="factor"`` (every device): on the host, by a sparse LU of ``V``
  with one vertex a connected component of the pair graph pinned, factored
  once (:class:`LaplacianSolver`); the result is centred per component, which
  makes it equal to ``V+ B(X) X`` (the Moore-Penrose step of the dense
  algorithm) -- never a dense pseudo-inverse;
* ``solver="cg"`` (Warp devices): a Jacobi-preconditioned conjugate gradient
  on the device, ``cg_iters`` iterations a step warm-started at the current
  configuration (an inexact majorisation step: the stress still never
  increases, see the kernel module);
* ``solver="auto"`` (default): ``"cg"`` on CUDA devices (the whole run stays
  on the GPU, one small read-back a step), ``"factor"`` on host devices (the
  exact step; the Warp CPU runs the CG kernels on one thread).

Stopping rule (Pickup et al.; TOSCA): stop when ``stress(k-1) / stress(k) - 1 <
rtol`` or after ``max_iter`` steps, or when the stress is exactly 0.  The
stress is invariant under a translation of each pair-graph component, so
several components are independent problems solved together; each comes back
with zero mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _graph_components

from .operators import symmetric_factor
from ..kernels.sparse_pairs import SPARSE_SMACOF_DEFAULT, PairCSR, SparseSmacofTuning, check_points

__all__ = ["LaplacianSolver", "SparseSmacofResult", "sparse_smacof", "sparse_guttman_step", "weight_laplacian"]

SOLVERS = ("auto", "factor", "cg")

#: default drop of the preconditioned residual that ends a CG step (sparse_smacof's cg_tol)
CG_TOL = 0.03


def weight_laplacian(csr: PairCSR) -> sp.csr_matrix:
    """``V (n, n)``: ``V_ij = -sum of w over the pairs (i, j)``, ``V_ii = sum_j w_ij`` (PSD, rows sum to 0)."""
    n = csr.n
    P, w = csr.pairs, csr.pair_weight
    W = sp.coo_matrix((np.r_[w, w], (np.r_[P[:, 0], P[:, 1]], np.r_[P[:, 1], P[:, 0]])), shape=(n, n)).tocsr()
    return (sp.diags(csr.wsum) - W).tocsr()


class LaplacianSolver:
    """``Y = V+ B`` for the weight Laplacian ``V`` of a pair list, by one sparse factorisation.

    One vertex of every connected component of the pair graph is pinned
    (its row and column removed: the reduced matrix is positive definite),
    the reduced ``V`` is factored once by ``scipy.sparse.linalg.splu``
    (COLAMD ordering, diagonal pivots:
    :func:`canonforms.canon.operators.symmetric_factor`), and each solution is
    shifted to zero mean on each component.  Because ``B``'s columns sum to zero on
    each component (true of ``B(X) X``), that is exactly ``V+ B``.

    Attributes
    ----------
    labels : (n,) int
        Pair-graph component of each vertex.
    pinned : (n,) bool
    """

    def __init__(self, csr: PairCSR):
        n = csr.n
        V = weight_laplacian(csr)
        self.n_components, self.labels = _graph_components(V, directed=False)
        self.pinned = np.zeros(n, dtype=bool)
        self.pinned[np.unique(self.labels, return_index=True)[1]] = True
        self._keep = np.flatnonzero(~self.pinned)
        self._count = np.bincount(self.labels, minlength=self.n_components).astype(np.float64)
        self._lu = None
        if len(self._keep):
            Vr = V[self._keep][:, self._keep].tocsc()
            self._lu = symmetric_factor(Vr)

    def center(self, Y: np.ndarray) -> np.ndarray:
        """``Y`` shifted to zero mean on every component (in place, returned)."""
        for c in range(Y.shape[1]):
            mean = np.bincount(self.labels, weights=Y[:, c], minlength=self.n_components) / self._count
            Y[:, c] -= mean[self.labels]
        return Y

    def solve(self, B: np.ndarray) -> np.ndarray:
        """``V+ B`` for ``B (n, k)`` whose columns sum to zero on every component."""
        Y = np.zeros_like(B, dtype=np.float64)
        if self._lu is not None:
            Y[self._keep] = self._lu.solve(np.ascontiguousarray(B[self._keep], dtype=np.float64))
        return self.center(Y)


@dataclass
class SparseSmacofResult:
    """What :func:`sparse_smacof` returns.

    Attributes
    ----------
    X : (n, 3) float64, the final configuration (zero mean on each pair-graph component)
    stress : float, raw stress of ``X``
    history : list of float, raw stress of every configuration visited (``history[0]``: the start)
    n_iter : int, Guttman steps taken
    stress1 : float, Kruskal's normalised Stress-1 ``sqrt(stress / sum w d_ij(X)^2)`` (a property)
    timings : dict, seconds spent in ``setup`` (CSR, upload, factorisation) and ``iterations``
    solver : str, the solver used (``"auto"`` resolved)
    csr : PairCSR, the pair list it was fitted to
    """

    X: np.ndarray
    stress: float
    history: list
    n_iter: int
    timings: dict = field(default_factory=dict)
    solver: str = "factor"
    csr: PairCSR | None = field(default=None, repr=False)

    @property
    def stress1(self) -> float:
        """Kruskal's Stress-1 of ``X`` (computed on demand: one pass over the pairs on the host)."""
        return _stress1(self.csr, self.X, self.stress)


def _check_start(X0, n):
    return np.array(check_points(X0, n, "X0"), dtype=np.float64)


def _stress1(csr: PairCSR, X: np.ndarray, stress: float) -> float:
    P = csr.pairs
    e = X[P[:, 0]] - X[P[:, 1]]
    d2 = np.einsum("ij,ij->i", e, e)
    den = float(np.dot(csr.pair_weight, d2))
    return float(np.sqrt(stress / den)) if den > 0 else 0.0


def sparse_guttman_step(pairs, delta, weights, X, *, device=None, tuning: SparseSmacofTuning = SPARSE_SMACOF_DEFAULT):
    """One Guttman step ``V+ B(X) X`` and the stress of ``X`` (factorisation solver).

    Parameters
    ----------
    pairs : (p, 2) int, delta : (p,), weights : (p,)
        See :class:`canonforms.kernels.sparse_smacof.PairCSR`.
    X : (n, 3) array_like
    device : None or str
    tuning : SparseSmacofTuning

    Returns
    -------
    X_new : (n, 3) float64 (zero mean on each pair-graph component), stress : float
    """
    X = _check_start(X, len(np.asarray(X)))
    csr = PairCSR(pairs, delta, weights, len(X))
    from ..kernels.sparse_smacof import SparseGuttmanOperator  # loads the device runtime

    op = SparseGuttmanOperator(csr, device=device, tuning=tuning)
    BX, s = op.apply(X)
    return LaplacianSolver(csr).solve(BX), s


def sparse_smacof(pairs, delta, weights, X0, *, max_iter: int = 100, rtol: float = 1e-3, solver: str = "auto",
                  cg_iters: int = 10, cg_tol: float | None = CG_TOL, cg_max: int = 1000, device=None,
                  tuning: SparseSmacofTuning = SPARSE_SMACOF_DEFAULT, connected: bool = False) -> SparseSmacofResult:
    """Sparse-weight SMACOF from ``X0`` (see the module docstring).

    Parameters
    ----------
    pairs : (p, 2) array_like of int
        The pairs that carry weight; a repeated pair adds its terms.
    delta : (p,) array_like, >= 0
        Target distances.
    weights : (p,) array_like, >= 0
        Pair weights (0 drops the pair).
    X0 : (n, 3) array_like
        Start configuration (``n`` = number of vertices).
    max_iter : int
        Most Guttman steps (Pickup: 100).
    rtol : float
        Relative stress decrease below which the run stops (Pickup: 1e-3).
    solver : {"auto", "factor", "cg"}
        Host sparse LU (every device), device conjugate gradient (Warp
        devices), or ``"auto"``: CG on CUDA, the LU elsewhere.
    cg_iters : int
        CG iterations between two convergence checks of a step (``solver="cg"`` only; even).
    cg_tol : float or None
        ``solver="cg"``: a step iterates until every column's
        preconditioned residual has fallen by ``cg_tol`` from the step's
        start (:data:`CG_TOL`; at most ``cg_max`` iterations), which makes it
        the exact Guttman step to about that tolerance: the runs take the
        factorisation's steps and end at its stress to about ``1e-5``
        relative (tests/test_sparse_smacof.py).  ``None``: exactly
        ``cg_iters`` iterations a step, an inexact majorisation step -- the
        stress still never increases, but the stopping rule can then fire
        early (a step that moved too little), at a higher stress.
    cg_max : int
    device : None or str
    tuning : SparseSmacofTuning
        Launch shapes (no effect on the result beyond float32 rounding order).
    connected : bool
        The caller knows that the weighted pairs join every vertex into one
        component (a connected mesh's edges are among them): ``solver="cg"``
        then pins vertex 0 without finding the pair graph's components.
        Checked: a vertex without a kept pair raises ``ValueError``.

    Returns
    -------
    SparseSmacofResult
    """
    import time

    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if max_iter < 0:
        raise ValueError(f"max_iter must be >= 0, got {max_iter}")
    if not rtol >= 0:
        raise ValueError(f"rtol must be >= 0, got {rtol}")
    t0 = time.perf_counter()
    X = _check_start(X0, len(np.asarray(X0)))
    n = len(X)
    csr = PairCSR(pairs, delta, weights, n)
    from ..kernels.sparse_smacof import SparseGuttmanOperator  # loads the device runtime

    op = SparseGuttmanOperator(csr, device=device, tuning=tuning)
    if solver == "auto":
        solver = "cg" if op.device.is_warp and not op.device.is_cpu else "factor"
    lin = LaplacianSolver(csr) if solver == "factor" else None
    t1 = time.perf_counter()
    if solver == "cg":
        if not op.device.is_warp:
            raise ValueError(f"solver='cg' needs a Warp device (cpu / cuda), got {op.device.name}; use 'factor'")
        if connected:
            if np.any(csr.wsum <= 0):
                raise ValueError("connected=True, but some vertex has no pair of positive weight")
            n_comp, labels = 1, np.zeros(n, dtype=np.int32)
        else:
            n_comp, labels = _graph_components(sp.csr_matrix((np.ones(len(csr.nbr), dtype=np.int8), csr.nbr,
                                                              csr.offsets), shape=(n, n)), directed=False)
        first = np.unique(labels, return_index=True)[1]
        pinned = np.zeros(n, dtype=bool)
        pinned[first] = True
        X -= X[first][labels]  # each component's pinned vertex at the origin
        X, history = op.cg_run(X, pinned, max_iter=max_iter, rtol=rtol, cg_iters=cg_iters, cg_tol=cg_tol,
                               cg_max=cg_max)
        count = np.bincount(labels, minlength=n_comp).astype(np.float64)
        for c in range(3):
            X[:, c] -= (np.bincount(labels, weights=X[:, c], minlength=n_comp) / count)[labels]
    else:
        history = []
        for it in range(max_iter + 1):
            BX, s = op.apply(X)
            history.append(s)
            if it == max_iter or s <= 0.0 or (it > 0 and history[-2] / s - 1.0 < rtol):
                break
            X = lin.solve(BX)
        if len(history) == 1:
            X = lin.center(X)
    t2 = time.perf_counter()
    return SparseSmacofResult(X, history[-1], history, len(history) - 1, {"setup": t1 - t0, "iterations": t2 - t1},
                              solver, csr)
