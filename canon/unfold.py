"""Variance unfolding in coordinates: constraints, regularisers and the projected-gradient driver.

Maximum variance unfolding (Weinberger & Saul 2006) maximises the spread
``sum_{i<j} |x_i - x_j|^2 = n sum_i |x_i - c|^2`` of the vertices subject to
distance constraints.  As a semidefinite programme it does not scale past a
few hundred vertices; here it is solved directly in 3-D coordinates by
projected gradient ascent (the kernel of :mod:`canonforms.kernels.unfold`):

    repeat ``iterations`` times (or until the variance stalls):
        ``X <- X + eta (a (X - c) - A X + B)``          (ascent on the objective)
        ``sweeps`` Jacobi sweeps projecting onto the distance constraints
    ``settle`` more Jacobi sweeps onto all the constraints (springs and bounds included);
    then the **polish**: Chebyshev-accelerated Jacobi sweeps onto the hard
    equality constraints alone (stiffness 1, ``lo = hi``: the mesh edges)
    until each holds to ``tol`` (relative) or ``max_polish`` sweeps ran.

The polish leaves the springs and one-sided bounds out on purpose: a spring
(stiffness below 1) pulls toward its own rest length, so under averaged
Jacobi sweeps a spring that disagrees with the edges is a permanent
compromise and the edges never reach ``tol``; a 2-ring lower bound on a
compressed region is the same.  Plain averaged sweeps are a diffusion and
remove a limb-long stretch only in ``O((length/h)^2)`` sweeps, hence the
Chebyshev semi-iteration (:mod:`canonforms.kernels.unfold`).  A closed
surface is generically rigid (Gluck 1975): when the start is an unfolded
pose that no exact-length surface is near, the polish converges to a
least-squares state in which a few edges keep several per cent of error
(the rows report ``violation`` and ``mean_violation``).

The two canonical-form rows (:mod:`canonforms.canon.methods.liu`,
:mod:`canonforms.canon.methods.yusuf`) run it after a large-scale
local/global stage (:mod:`canonforms.canon.unfold_global`: the sweeps alone
cannot propagate the motion of a whole limb) and differ in the constraints
and regularisers.  This module builds those pieces: mesh edge constraints, 2-ring
constraints, bending pairs, locally-linear-embedding (LLE) weights and the
quadratic LLE penalty; and :func:`unfold` runs the loop on a device (float32
kernels; Warp CPU, CUDA or OpenCL) or, on request, on the host (float64
numpy/scipy, ``UnfoldTuning(host_on_cpu=True)``; the tests' reference).  Both paths run the same arithmetic in the same order; results agree
to float32 rounding (grown by the iterations).

Notes
-----
Sign convention of the objective:
``f(X) = a/2 sum_i |x_i - c|^2 - 1/2 tr(X^T A X) + tr(B^T X)``, ascended.
``A`` is positive semi-definite for a regulariser (a penalty), negative
semi-definite for a spread of given pairs (minus a graph Laplacian).
Constraint violation is ``|(|d| - clamp(|d|, lo, hi))| / lo`` (relative to the
lower bound, which is the rest length for an equality constraint).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .quality import unique_edges

__all__ = [
    "DistanceConstraints",
    "UnfoldResult",
    "edge_constraints",
    "two_ring_pairs",
    "bending_pairs",
    "lle_weights",
    "lle_penalty",
    "pair_spread_matrix",
    "normalise_rms",
    "edge_scale",
    "host_step",
    "host_sweep",
    "host_chebyshev",
    "hard_equalities",
    "polish_sweeps",
    "unfold",
]

#: pairs closer than this have no direction and are skipped by a sweep (as in the kernel)
_MIN_LENGTH = 1e-20
#: ascent iterations between two variance checks of the early stop (part of the algorithm, not tuning)
_VARIANCE_WINDOW = 16


@dataclass(frozen=True)
class DistanceConstraints:
    """Pair distance constraints ``lo_k <= |x_i - x_j| <= hi_k`` with stiffness ``w_k``.

    Attributes
    ----------
    pairs : (p, 2) int64
        Vertex pairs, each once.
    lo, hi : (p,) float64
        ``lo > 0``; ``hi >= lo`` (``inf``: a lower bound only).
    w : (p,) float64
        Stiffness in ``(0, 1]``: the fraction of the violation one sweep
        corrects (1: hard, below 1: a spring).
    """

    pairs: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    w: np.ndarray

    def __post_init__(self):
        p = len(self.pairs)
        if self.pairs.shape != (p, 2):
            raise ValueError(f"pairs must be (p, 2), got {self.pairs.shape}")
        for name in ("lo", "hi", "w"):
            if getattr(self, name).shape != (p,):
                raise ValueError(f"{name} must be ({p},), got {getattr(self, name).shape}")
        if p and (np.any(~np.isfinite(self.lo)) or self.lo.min() <= 0):
            raise ValueError("constraint lower bounds must be finite and > 0")
        if p and (np.any(np.isnan(self.hi)) or np.any(self.hi < self.lo)):
            raise ValueError("constraint upper bounds must be >= the lower bounds")
        if p and (self.w.min() <= 0 or self.w.max() > 1):
            raise ValueError("constraint stiffness must lie in (0, 1]")
        if p and np.any(self.pairs[:, 0] == self.pairs[:, 1]):
            raise ValueError("a constraint joins a vertex to itself")

    @classmethod
    def from_lengths(cls, pairs, lengths, *, lower_only: bool = False, stiffness: float = 1.0):
        """Constraints keeping (or, ``lower_only``, not undercutting) ``lengths``; zero lengths dropped."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        L = np.asarray(lengths, dtype=np.float64)
        keep = L > 0
        pairs, L = pairs[keep], L[keep]
        hi = np.full_like(L, np.inf) if lower_only else L.copy()
        return cls(pairs, L, hi, np.full_like(L, float(stiffness)))

    @staticmethod
    def concat(*cs: "DistanceConstraints") -> "DistanceConstraints":
        return DistanceConstraints(*(np.concatenate([getattr(c, a) for c in cs])
                                     for a in ("pairs", "lo", "hi", "w")))

    def csr(self, n: int):
        """Symmetric CSR (each pair in both rows): ``rowptr (n+1,), nbr, lo, hi, w``."""
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        rows = np.concatenate([i, j])
        order = np.argsort(rows, kind="stable")
        rowptr = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(rows, minlength=n), out=rowptr[1:])
        nbr = np.concatenate([j, i])[order]
        rep = lambda a: np.concatenate([a, a])[order]  # noqa: E731
        return rowptr, nbr, rep(self.lo), rep(self.hi), rep(self.w)

    def violation(self, X: np.ndarray) -> np.ndarray:
        """``(p,)`` relative violations ``|excess| / lo`` at positions ``X``."""
        L = np.linalg.norm(X[self.pairs[:, 1]] - X[self.pairs[:, 0]], axis=1)
        return np.abs(L - np.clip(L, self.lo, self.hi)) / self.lo


def edge_constraints(V: np.ndarray, F: np.ndarray, *, stiffness: float = 1.0) -> DistanceConstraints:
    """Every mesh edge keeps its length (zero-length edges dropped)."""
    E = unique_edges(F)
    return DistanceConstraints.from_lengths(E, np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1),
                                            stiffness=stiffness)


def _adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    E = unique_edges(F)
    A = sp.coo_matrix((np.ones(2 * len(E), np.int32), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsr()
    A.sum_duplicates()
    return A


def two_ring_pairs(F: np.ndarray, n: int) -> np.ndarray:
    """``(p, 2)`` pairs ``i < j`` at graph distance exactly 2 on the edge graph."""
    A = _adjacency(F, n)
    A2 = (A @ A).tocoo()
    i, j = A2.row, A2.col
    keep = i < j
    i, j = i[keep], j[keep]
    one = A[i, j].A1 != 0 if len(i) else np.zeros(0, bool)
    return np.stack([i[~one], j[~one]], axis=1).astype(np.int64)


def bending_pairs(F: np.ndarray) -> np.ndarray:
    """``(p, 2)`` pairs of vertices opposite an interior edge (the two triangles' third vertices).

    The distance between them fixes the dihedral angle at that edge: the
    bending spring of mass-spring cloth models.  Boundary and non-manifold
    edges (not exactly two faces) give no pair.
    """
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    H = np.concatenate([F[:, [0, 1, 2]], F[:, [1, 2, 0]], F[:, [2, 0, 1]]])  # (3m, 3): edge (a, b), opposite o
    key = np.sort(H[:, :2], axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, opp = key[order], H[order, 2]
    same = np.all(key[1:] == key[:-1], axis=1)
    start = np.flatnonzero(np.r_[True, ~same])
    count = np.diff(np.r_[start, 3 * m])
    s = start[count == 2]
    P = np.stack([opp[s], opp[s + 1]], axis=1)
    P = P[P[:, 0] != P[:, 1]]
    P.sort(axis=1)
    return np.unique(P, axis=0) if len(P) else P.reshape(0, 2)


def lle_weights(V: np.ndarray, F: np.ndarray, *, reg: float = 1e-3) -> sp.csr_matrix:
    """Locally-linear-embedding weights over each vertex's 1-ring (Roweis & Saul 2000).

    For vertex ``i`` with neighbours ``N(i)`` (``k`` of them): the Gram
    matrix ``G_jl = (x_j - x_i) . (x_l - x_i)`` is regularised,
    ``G + reg * tr(G) / k * I`` (needed: ``G`` has rank at most 3 while
    ``k`` is 5-7 on a triangle mesh), ``G w = 1`` is solved and ``w`` scaled
    to sum to 1.  The weights are invariant to rotation, translation and
    uniform scale of the 1-ring.

    Returns
    -------
    W : (n, n) csr_matrix
        Row ``i`` holds ``w`` on ``N(i)``; a vertex without neighbours has an empty row.
    """
    n = len(V)
    A = _adjacency(F, n)
    A.sort_indices()
    deg = np.diff(A.indptr)
    data = np.zeros(A.nnz)
    for k in np.unique(deg[deg > 0]):
        rows = np.flatnonzero(deg == k)
        idx = A.indptr[rows][:, None] + np.arange(k)[None, :]  # (g, k)
        Z = V[A.indices[idx]] - V[rows][:, None, :]  # (g, k, 3)
        G = Z @ Z.transpose(0, 2, 1)  # (g, k, k)
        tr = np.trace(G, axis1=1, axis2=2)
        tr = np.where(tr > 0, tr, 1.0)
        G = G + (reg * tr / k)[:, None, None] * np.eye(k)[None]
        w = np.linalg.solve(G, np.ones((len(rows), k, 1)))[..., 0]
        s = w.sum(axis=1, keepdims=True)
        w = np.where(np.abs(s) > 0, w / np.where(s == 0, 1.0, s), 1.0 / k)
        data[idx] = w
    return sp.csr_matrix((data, A.indices, A.indptr), shape=(n, n))


def lle_penalty(W: sp.spmatrix, alpha: float) -> sp.csr_matrix:
    """``A = 2 alpha (I - W)^T (I - W)``: the Hessian of ``alpha |(I - W) X|^2`` (PSD)."""
    n = W.shape[0]
    R = sp.identity(n, format="csr") - sp.csr_matrix(W)
    return (2.0 * float(alpha)) * (R.T @ R).tocsr()


def pair_spread_matrix(pairs: np.ndarray, weights: np.ndarray, n: int) -> sp.csr_matrix:
    """``A = -2 L_p`` with ``L_p`` the graph Laplacian of weighted pairs.

    Ascending ``-1/2 tr(X^T A X)`` then ascends the spread
    ``sum_k w_k |x_i - x_j|^2`` of the given pairs.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(weights, dtype=np.float64)
    i, j = pairs[:, 0], pairs[:, 1]
    Wm = sp.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    Lp = sp.diags(np.asarray(Wm.sum(axis=1)).ravel()) - Wm
    return (-2.0 * Lp).tocsr()


def normalise_rms(V: np.ndarray):
    """``(V - c) / r`` and ``r``, the RMS radius about the centroid ``c``; ValueError if all vertices coincide."""
    c = V.mean(axis=0)
    r = float(np.sqrt(np.mean(np.sum((V - c) ** 2, axis=1))))
    if not r > 0:
        raise ValueError("all vertices coincide: nothing to unfold")
    return (V - c) / r, r


def edge_scale(X, E, L0) -> float:
    """Least-squares scale ``s`` matching ``s |x_i - x_j|`` to the rest lengths (undoes the spread's dilation).

    The Jacobi sweeps remove a uniform dilation only slowly (it is their
    slowest mode), so it is removed exactly here before the refinement.
    """
    L = np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1)
    return float((L @ L0) / (L @ L)) if (L @ L) > 0 else 1.0


# ----------------------------------------------------------------------------- host path (numpy reference)


def host_step(X: np.ndarray, A: sp.spmatrix, B: np.ndarray | None, a: float, eta: float) -> np.ndarray:
    """The ascent step ``X + eta (a (X - c) - A X + B)`` in float64 (the kernel's reference)."""
    g = a * (X - X.mean(axis=0)) - A @ X
    if B is not None:
        g = g + B
    return X + eta * g


@dataclass
class _HostProjector:
    """Incidence form of the constraints for vectorised Jacobi sweeps."""

    c: DistanceConstraints
    n: int
    inc: sp.csr_matrix = field(init=False)
    inv_count: np.ndarray = field(init=False)

    def __post_init__(self):
        p = len(self.c.pairs)
        i, j = self.c.pairs[:, 0], self.c.pairs[:, 1]
        self.inc = sp.csr_matrix((np.r_[np.ones(p), -np.ones(p)], (np.r_[i, j], np.r_[np.arange(p), np.arange(p)])),
                                 shape=(self.n, p))
        cnt = np.bincount(np.r_[i, j], minlength=self.n).astype(np.float64)
        self.inv_count = np.divide(1.0, cnt, out=np.zeros(self.n), where=cnt > 0)[:, None]

    def sweep(self, X: np.ndarray, omega: float) -> np.ndarray:
        c = self.c
        d = X[c.pairs[:, 1]]
        d -= X[c.pairs[:, 0]]
        L = np.sqrt(np.einsum("ij,ij->i", d, d))
        f = np.where(L > _MIN_LENGTH, 0.5 * c.w * (L - np.minimum(np.maximum(L, c.lo), c.hi)) / np.maximum(L, _MIN_LENGTH), 0.0)
        d *= f[:, None]
        return X + omega * (self.inc @ d) * self.inv_count

    def violation(self, X: np.ndarray) -> float:
        return float(self.c.violation(X).max()) if len(self.c.pairs) else 0.0


def host_sweep(X: np.ndarray, constraints: DistanceConstraints, omega: float) -> np.ndarray:
    """One Jacobi-with-averaging sweep in float64 (the kernel's reference)."""
    return _HostProjector(constraints, len(X)).sweep(X, omega)


def host_chebyshev(X: np.ndarray, constraints: DistanceConstraints, omega: float, rho: float,
                   sweeps: int) -> np.ndarray:
    """``sweeps`` Chebyshev-accelerated Jacobi sweeps in float64 (the kernel's reference; Wang 2015)."""
    from ..kernels.unfold import chebyshev_weights

    proj = _HostProjector(constraints, len(X))
    prev = X = np.array(X, dtype=np.float64)
    for wc in chebyshev_weights(sweeps, rho):
        prev, X = X, prev + wc * (proj.sweep(X, omega) - prev)
    return X


def polish_sweeps(n: int) -> int:
    """The rows' default polish cap: 1,000 sweeps per 2,000 vertices (at least 1,000).

    The stretch the polish removes spans a limb, whose length in edges grows
    with the resolution; at a fixed cap the edge error grew from about 1 %
    at 2,000 vertices to about 4 % at 5,000 (docs/perf_unfold.md).
    """
    return int(1000 * max(1.0, n / 2000.0))


def hard_equalities(c: DistanceConstraints) -> DistanceConstraints:
    """The constraints of ``c`` with stiffness 1 and ``lo == hi`` (the polish's; see the module docstring)."""
    k = (c.w == 1.0) & (c.lo == c.hi)
    return DistanceConstraints(c.pairs[k], c.lo[k], c.hi[k], c.w[k])


# ----------------------------------------------------------------------------- driver


@dataclass
class UnfoldResult:
    """Output of :func:`unfold`.

    Attributes
    ----------
    X : (n, 3) float64
    violation : float
        Largest relative violation of the polish's constraints (the hard
        equalities) at the end.
    mean_violation : float
        Their mean relative violation.
    n_iter : int
        Ascent iterations run.
    polish_sweeps : int
        Projection sweeps of the final polish.
    variance : float
        ``sum_i |x_i - c|^2 / n`` at the end.
    converged : bool
        Whether ``violation <= tol``.
    """

    X: np.ndarray
    violation: float
    mean_violation: float
    n_iter: int
    polish_sweeps: int
    variance: float
    converged: bool


def _variance(X: np.ndarray) -> float:
    return float(np.mean(np.sum((X - X.mean(axis=0)) ** 2, axis=1)))


def unfold(X0, constraints: DistanceConstraints, *, A: sp.spmatrix | None = None, B=None, a: float = 1.0,
           eta: float = 0.02, iterations: int = 400, sweeps: int = 4, omega: float = 1.5, settle: int = 0,
           tol: float = 1e-3, max_polish: int = 2000, rho: float = 0.995, rtol: float = 1e-5, device=None,
           tuning=None) -> UnfoldResult:
    """Projected gradient ascent of the unfolding objective (see the module docstring).

    Parameters
    ----------
    X0 : (n, 3) array_like
        Start positions.
    constraints : DistanceConstraints
    A : (n, n) sparse, optional
        Quadratic term (zero when None).
    B : (n, 3) array_like, optional
        Linear term.
    a : float
        Weight of the total-variance term (default 1).
    eta : float
        Ascent step (default 0.02: each step stretches the shape by about 2 %
        before the projection pulls the constraints back; stable while
        ``eta * ||A||`` stays below about 1).
    iterations : int
        Most ascent iterations (default 400).
    sweeps : int
        Projection sweeps after each ascent step (default 4).
    omega : float
        Over-relaxation of the averaged Jacobi sweeps, in ``(0, 2)`` (default
        1.5; the polish uses 1: the Chebyshev weights do the over-relaxation).
    settle : int
        Plain sweeps onto all the constraints after the ascent (default 0).
    tol : float
        Polish target: largest relative violation of the hard equality
        constraints (default 1e-3), checked every ``tuning.check_every``
        sweeps (so the polish may run up to that many sweeps past the first
        one that meets it).
    max_polish : int
        Most sweeps of the polish (default 2000).
    rho : float
        Spectral-radius estimate of the polish's Chebyshev semi-iteration,
        in ``[0, 1)`` (default 0.995; 0: plain sweeps with ``omega``; 0.999 overshoots
        into another configuration from a strip folded by 150 degrees).
    rtol : float
        Stop the ascent early when the variance grew by less than
        ``rtol`` (relative) over 16 iterations (default 1e-5; negative: never).
    device : None or str
    tuning : UnfoldTuning, optional

    Returns
    -------
    UnfoldResult
    """
    from ..kernels.device import resolve_device
    from ..kernels.unfold import UnfoldKernel, UnfoldTuning, warp_cpu_compiles

    tuning = tuning or UnfoldTuning()
    X = np.array(X0, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"X0 must be (n, 3), got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("X0 contains NaN/inf")
    n = len(X)
    if not 0 < omega < 2:
        raise ValueError(f"omega must lie in (0, 2), got {omega}")
    if eta < 0 or iterations < 0 or sweeps < 0 or settle < 0 or max_polish < 0 or tol <= 0:
        raise ValueError("eta, iterations, sweeps, settle and max_polish must be >= 0 and tol > 0")
    if not 0 <= rho < 1:
        raise ValueError(f"rho must lie in [0, 1), got {rho}")
    if len(constraints.pairs) and constraints.pairs.max() >= n:
        raise ValueError(f"a constraint names vertex {int(constraints.pairs.max())} of a {n}-vertex shape")
    A = sp.csr_matrix((n, n)) if A is None else sp.csr_matrix(A)
    dev = resolve_device(device)
    every = tuning.check_every
    hard = hard_equalities(constraints)
    w_pol = 1.0 if rho > 0 else omega
    if dev.is_warp and dev.name == "cpu" and (tuning.host_on_cpu or not warp_cpu_compiles()):
        proj = _HostProjector(constraints, n)
        Bh = None if B is None else np.asarray(B, dtype=np.float64)
        it, last = 0, _variance(X)
        while it < iterations:
            X = host_step(X, A, Bh, a, eta)
            for _ in range(sweeps):
                X = proj.sweep(X, omega)
            it += 1
            if it % _VARIANCE_WINDOW == 0:
                v = _variance(X)
                if v - last <= rtol * abs(last):
                    break
                last = v
        for _ in range(settle):
            X = proj.sweep(X, omega)
        from ..kernels.unfold import chebyshev_sequence

        pol = _HostProjector(hard, n)
        done, viol, prev = 0, pol.violation(X), X
        weights = chebyshev_sequence(rho) if rho > 0 else itertools.repeat(1.0)
        while viol > tol and done < max_polish:
            s = min(every, max_polish - done)
            for wc in itertools.islice(weights, s):
                prev, X = X, prev + wc * (pol.sweep(X, w_pol) - prev)
            done += s
            viol = pol.violation(X)
        return _result(X, hard, viol, it, done, tol)
    K = UnfoldKernel(X, A, B, *constraints.csr(n), device=dev, tuning=tuning)
    it, last = 0, _variance(X)
    while it < iterations:
        K.step(eta, a)
        K.project(sweeps, omega)
        it += 1
        if it % _VARIANCE_WINDOW == 0:
            v = _variance(K.positions())
            if v - last <= rtol * abs(last):
                break
            last = v
    K.project(settle, omega)
    if len(hard.pairs) != len(constraints.pairs):
        K = UnfoldKernel(K.positions(), sp.csr_matrix((n, n)), None, *hard.csr(n), device=dev, tuning=tuning)
    done, viol = K.project_until(tol, max_polish, w_pol, rho)
    return _result(K.positions(), hard, viol, it, done, tol)


def _result(X, hard: DistanceConstraints, viol: float, it: int, done: int, tol: float) -> UnfoldResult:
    mean = float(hard.violation(X).mean()) if len(hard.pairs) else 0.0
    return UnfoldResult(X, viol, mean, it, done, _variance(X), viol <= tol)
