"""As-rigid-as-possible (ARAP) surface deformation with hard and soft handle constraints.

Works on a triangle mesh ``V (n, 3) float64``, ``F (m, 3) int64`` (the rest
shape) and a set of handle vertices with target positions.  It finds the
deformed vertices ``P (n, 3)`` that minimise Sorkine & Alexa's energy
("As-rigid-as-possible surface modeling", SGP 2007)::

    E(P, R) = 1/2 sum_i sum_{j in N(i)} w_ij |(p_i - p_j) - R_i (v_i - v_j)|^2
              + sum_{h in soft handles} c_h |p_h - t_h|^2

over the positions ``P`` and one rotation ``R_i`` a vertex (its one-ring
"cell"), with hard handles held at their targets exactly.  The solver
alternates

* the **local step**: for fixed ``P``, each ``R_i`` is the rotation closest
  to the cell's covariance ``S_i = sum_j w_ij e_ij e'_ij^T`` (``e`` rest,
  ``e'`` deformed edges): ``S_i = U S V^T``, ``R_i = V U^T``, with the sign of
  the column of ``U`` of the smallest singular value flipped when
  ``det(V U^T) < 0`` (a proper rotation, never a reflection).  All ``n``
  3 x 3 SVDs run as one batched numpy call on the host (no device kernel is
  offered: the global step's sparse solve is host-side, so a device local
  step would add two transfers an iteration);
* the **global step**: for fixed rotations, ``P`` solves the sparse system
  ``(L + C) P = b + C T`` with ``b_i = 1/2 sum_j w_ij (R_i + R_j)(v_i - v_j)``
  (``L`` the weighted graph Laplacian of the ``w_ij``, ``C`` the diagonal of
  soft-handle weights).  Hard handles are eliminated (their rows and columns
  removed, their known positions moved to the right-hand side).  The matrix
  does not depend on the iteration: it is factorised once (sparse LU) and
  every iteration, every step and every coordinate reuse the factor.

Each step minimises ``E`` exactly over one block of variables, so the energy
of the current positions with their best rotations never increases from one
iteration to the next (for fixed targets).  It is returned per iteration.

Weights
-------
``w_ij = 1/2 (cot a_ij + cot b_ij)`` (the cotangent weights of
:func:`canonforms.canon.operators.cotan_laplacian`, which is ``L`` with the
PSD sign convention), clipped below at ``min_weight`` times the mean
absolute weight: a pair of obtuse opposite angles gives a negative cotangent
weight, which makes the per-cell rotation fit ill-posed and, on sliver
triangles of noisy meshes, makes the system badly conditioned.  Clipping
keeps ``L`` a graph Laplacian with positive weights (symmetric positive
semi-definite, null space the constants of each connected component).
``weights="uniform"`` uses ``w_ij = 1``.

Soft-handle weights ``c_h`` are given relative to the mean diagonal of
``L`` (dimensionless): ``c_h = soft_weight_h * mean(diag L)``.

Far targets
-----------
Snapping handles straight onto far targets flips cells (the first
rotation fit sees a torn mesh).  :meth:`ARAP.deform` moves the targets in
``n_steps`` equal stages from the handles' rest positions (linear
interpolation), warm-starting each stage from the previous result.

Scope
-----
Surface ARAP only: the cells are vertex one-rings of the triangle mesh.  No
volumetric (tetrahedral) variant is offered.  A volumetric energy is needed
when a large deformation must also keep a thin part's *volume* (a surface
energy lets a tube flatten or fold inward at a sharp bend, since only the
surface's edges resist); the canonical-form rows here move near-rigid parts
with handles spread over the whole surface, where the surface energy keeps
details.  Non-manifold and disconnected meshes are accepted: a connected
component without any handle gets one vertex softly pinned to its position in
the initial guess (documented fallback, so that the system stays
non-singular).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .mesh import as_mesh_arrays
from .operators import cotangents, symmetric_factor
from .procrustes import procrustes
from .quality import unique_edges
from .tolerances import TOL, Tolerances

__all__ = ["ARAP", "ARAPResult", "arap_deform", "best_rotations"]


@dataclass(frozen=True)
class ARAPResult:
    """What :meth:`ARAP.deform` returns.

    Attributes
    ----------
    vertices : (n, 3) float64
        The deformed positions.
    rotations : (n, 3, 3) float64
        The best rotation of each vertex cell for ``vertices``.
    energy : list of (k,) float64 arrays
        One array a step: the energy after each iteration of that step (the
        positions with their best rotations, soft-handle penalty included).
    n_iter : int
        Iterations run over all steps.
    """

    vertices: np.ndarray
    rotations: np.ndarray
    energy: list = field(default_factory=list)
    n_iter: int = 0


def best_rotations(S: np.ndarray) -> np.ndarray:
    """Closest rotations ``R (k, 3, 3)`` to covariances ``S (k, 3, 3)`` (maximise ``trace(R S)``).

    ``S = U diag(s) V^T`` gives ``R = V U^T``; when that is a reflection the
    column of ``U`` belonging to the smallest singular value changes sign, so
    ``det R = +1`` always.  A zero ``S`` (an isolated vertex) gives the
    identity.
    """
    S = np.asarray(S, dtype=np.float64)
    if S.ndim != 3 or S.shape[1:] != (3, 3):
        raise ValueError(f"S must be (k, 3, 3), got shape {S.shape}")
    U, _, Vt = np.linalg.svd(S)
    R = np.matmul(np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2))
    flip = np.linalg.det(R) < 0
    if np.any(flip):
        U = U.copy()
        U[flip, :, 2] *= -1.0  # singular values come sorted: column 2 is the smallest
        R[flip] = np.matmul(np.swapaxes(Vt[flip], 1, 2), np.swapaxes(U[flip], 1, 2))
    return R


class ARAP:
    """ARAP deformer of one rest mesh and one handle set; the factorisation is built once.

    Parameters
    ----------
    V : (n, 3) float64
        Rest positions.
    F : (m, 3) int64
        Triangles.
    handles : (h,) int array
        Handle vertex indices (distinct).
    soft_weight : None, float or (h,) float array
        ``None`` (default): hard handles, held exactly at their targets.
        A positive value (or one a handle): soft handles with penalty
        ``c_h |p_h - t_h|^2``, ``c_h = soft_weight_h * mean(diag L)``.
    weights : {"cotan", "uniform"}
        Edge weights (see the module Notes).
    min_weight : float
        Cotangent weights are clipped below at this fraction of their mean
        absolute value (default 1e-3).
    tol : Tolerances

    Raises
    ------
    ValueError
        Bad shapes, NaN, out-of-range or repeated handles, non-positive soft
        weights, a mesh without edges.
    """

    def __init__(self, V, F, handles, *, soft_weight=None, weights: str = "cotan", min_weight: float = 1e-3,
                 tol: Tolerances = TOL):
        V, F = as_mesh_arrays(V, F)
        n = V.shape[0]
        if weights not in ("cotan", "uniform"):
            raise ValueError(f"weights must be 'cotan' or 'uniform', got {weights!r}")
        if not (np.isfinite(min_weight) and 0 < min_weight <= 1):
            raise ValueError(f"min_weight must be in (0, 1], got {min_weight!r}")
        h = np.asarray(handles)
        if h.ndim != 1 or (h.size and h.dtype.kind not in "iu"):
            raise ValueError(f"handles must be a 1-D int array, got shape {h.shape} dtype {h.dtype}")
        h = h.astype(np.int64)
        if h.size and (h.min() < 0 or h.max() >= n):
            raise ValueError(f"handle indices must be in [0, {n}), got range [{h.min()}, {h.max()}]")
        if np.unique(h).size != h.size:
            raise ValueError("handles must be distinct vertex indices")
        E = unique_edges(F)
        if len(E) == 0:
            raise ValueError("ARAP needs a mesh with at least one edge")
        self.V, self.F, self.n, self.handles = V, F, n, h
        self.edges = E  # (e, 2)
        self.w = self._edge_weights(V, F, E, weights, min_weight, tol)  # (e,)
        self.rest_edges = V[E[:, 0]] - V[E[:, 1]]  # (e, 3)
        i, j = E[:, 0], E[:, 1]
        self.L = sp.csr_matrix(
            (np.r_[-self.w, -self.w, self.w, self.w], (np.r_[i, j, i, j], np.r_[j, i, i, j])), shape=(n, n))
        # incidence with signs: b = B @ (per-edge vector) adds +t at i and -t at j
        e = len(E)
        self._B = sp.csr_matrix((np.r_[np.ones(e), -np.ones(e)], (np.r_[i, j], np.r_[np.arange(e), np.arange(e)])),
                                shape=(n, e))
        # unsigned incidence for the covariances: S_i = sum over incident edges of w e e'^T
        self._A = abs(self._B).tocsr()
        self.hard = soft_weight is None
        if self.hard:
            self.c = None
        else:
            c = np.asarray(soft_weight, dtype=np.float64)
            if c.ndim > 1 or (c.ndim == 1 and c.shape != h.shape):
                raise ValueError(f"soft_weight must be a scalar or ({h.size},), got shape {c.shape}")
            c = np.broadcast_to(c, h.shape).copy()
            if not np.all(np.isfinite(c)) or np.any(c <= 0):
                raise ValueError("soft_weight must be positive and finite")
            self.c = c * float(self.L.diagonal().mean())
        self._factor()

    @staticmethod
    def _edge_weights(V, F, E, weights, min_weight, tol):
        if weights == "uniform":
            return np.ones(len(E))
        C = cotangents(V, F, tol)  # (m, 3): corner k faces the edge (k+1, k+2)
        pairs = np.concatenate([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]])
        pairs.sort(axis=1)
        vals = 0.5 * np.concatenate([C[:, 0], C[:, 1], C[:, 2]])
        ok = pairs[:, 0] != pairs[:, 1]
        pairs, vals = pairs[ok], vals[ok]
        n = len(V)
        key = pairs[:, 0] * n + pairs[:, 1]
        ekey = E[:, 0] * n + E[:, 1]
        pos = np.searchsorted(ekey, key)  # unique_edges is sorted lexicographically
        w = np.bincount(pos, weights=vals, minlength=len(E))
        floor = min_weight * max(float(np.abs(w).mean()), np.finfo(float).tiny)
        return np.maximum(w, floor)

    def _factor(self):
        from scipy.sparse.csgraph import connected_components

        n, h = self.n, self.handles
        n_comp, label = connected_components(self.L, directed=False)
        has = np.zeros(n_comp, dtype=bool)
        has[label[h]] = True
        # fallback: a component without a handle keeps its placement in the initial guess
        self._pins = np.array([np.flatnonzero(label == k)[0] for k in np.flatnonzero(~has)], dtype=np.int64)
        pin_w = float(self.L.diagonal().mean()) if n else 1.0
        self._pin_w = pin_w
        self._pin_pos = self.V[self._pins].copy()  # reset by deform() to the initial guess
        diag = np.zeros(n)
        diag[self._pins] += pin_w
        if self.hard:
            free = np.ones(n, dtype=bool)
            free[h] = False
            self._free = np.flatnonzero(free)
            M = self.L + sp.diags(diag)
            self._Lfh = M[self._free][:, h]
            Mff = M[self._free][:, self._free].tocsc()
        else:
            diag[h] += self.c
            self._free = np.arange(n)
            Mff = (self.L + sp.diags(diag)).tocsc()
        self._lu = symmetric_factor(Mff, ordering="MMD_AT_PLUS_A") if Mff.shape[0] else None

    # ------------------------------------------------------------------ steps

    def rotations(self, P: np.ndarray) -> np.ndarray:
        """Local step: the best rotation of each cell for deformed positions ``P (n, 3)``."""
        d = P[self.edges[:, 0]] - P[self.edges[:, 1]]  # (e, 3)
        outer = (self.w[:, None, None] * self.rest_edges[:, :, None] * d[:, None, :]).reshape(-1, 9)
        S = np.asarray(self._A @ outer).reshape(self.n, 3, 3)
        return best_rotations(S)

    def energy(self, P: np.ndarray, R: np.ndarray, targets: np.ndarray) -> float:
        """``E(P, R)`` of the module docstring (soft penalty and fallback pins included)."""
        i, j = self.edges[:, 0], self.edges[:, 1]
        d = P[i] - P[j]
        ri = np.einsum("eab,eb->ea", R[i], self.rest_edges)
        rj = np.einsum("eab,eb->ea", R[j], self.rest_edges)
        # each undirected edge appears in the cells of both ends; the 1/2 of the energy cancels the pair
        e = 0.5 * float((self.w * (((d - ri) ** 2).sum(1) + ((d - rj) ** 2).sum(1))).sum())
        if not self.hard:
            e += float((self.c * ((P[self.handles] - targets) ** 2).sum(1)).sum())
        if self._pins.size:
            e += self._pin_w * float(((P[self._pins] - self._pin_pos) ** 2).sum())
        return e

    def global_step(self, R: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Global step: the positions ``P (n, 3)`` minimising ``E(., R)`` for rotations ``R (n, 3, 3)``."""
        i, j = self.edges[:, 0], self.edges[:, 1]
        t = 0.5 * self.w[:, None] * np.einsum("eab,eb->ea", R[i] + R[j], self.rest_edges)
        b = np.asarray(self._B @ t)  # (n, 3)
        if self._pins.size:
            b[self._pins] += self._pin_w * self._pin_pos
        P = np.empty((self.n, 3))
        if self.hard:
            P[self.handles] = targets
            if self._lu is not None:
                rhs = b[self._free] - self._Lfh @ targets
                P[self._free] = self._lu.solve(np.asfortranarray(rhs))
        else:
            b[self.handles] += self.c[:, None] * targets
            P[:] = self._lu.solve(np.asfortranarray(b))
        return P

    # ------------------------------------------------------------------ driver

    def rigid_guess(self, targets) -> np.ndarray:
        """The rest positions moved by the best rigid motion of the handles onto ``targets``.

        Kabsch fit (:func:`canonforms.canon.procrustes.procrustes`, no
        reflection) with three handles or more; with one or two, the mean
        translation; with none, the rest positions.  When every handle moves
        by one rigid motion, this guess is already the ARAP minimum (energy 0).
        """
        h = self.handles
        T = np.asarray(targets, dtype=np.float64)
        if h.size >= 3:
            return procrustes(T, self.V[h]).apply(self.V)
        if h.size:
            return self.V + (T - self.V[h]).mean(axis=0)
        return self.V.copy()

    def deform(self, targets, *, init=None, n_steps: int = 1, max_iter: int = 20, rtol: float = 1e-4
               ) -> ARAPResult:
        """Deform the rest mesh so that the handles reach ``targets``.

        Parameters
        ----------
        targets : (h, 3) float array
            Final handle positions (row ``k`` for ``handles[k]``).
        init : (n, 3) float array, optional
            Initial guess of the deformed positions (default:
            :meth:`rigid_guess`, the rest mesh moved by the rigid motion that
            best carries the handles onto their targets).  It also fixes
            where a component without a handle stays (see the module Notes).
        n_steps : int
            Stages over which the targets move from the handles' positions in
            ``init`` to ``targets`` (linearly); each runs up to ``max_iter``
            iterations warm-started from the previous stage.
        max_iter : int
            Iterations a stage (local + global step each).
        rtol : float
            A stage stops when an iteration lowers the energy by less than
            ``rtol`` times its value (or reaches exactly zero energy).

        Returns
        -------
        ARAPResult
        """
        T = np.asarray(targets, dtype=np.float64)
        if T.shape != (self.handles.size, 3):
            raise ValueError(f"targets must be ({self.handles.size}, 3), got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("targets contain NaN or inf")
        for name, val in (("n_steps", n_steps), ("max_iter", max_iter)):
            if isinstance(val, (bool, np.bool_)) or not isinstance(val, (int, np.integer)) or val < 1:
                raise ValueError(f"{name} must be a positive int, got {val!r}")
        if not (np.isfinite(rtol) and rtol >= 0):
            raise ValueError(f"rtol must be finite and >= 0, got {rtol!r}")
        P = self.rigid_guess(T) if init is None else np.array(init, dtype=np.float64)
        if P.shape != (self.n, 3) or not np.all(np.isfinite(P)):
            raise ValueError(f"init must be a finite ({self.n}, 3) array, got shape {P.shape}")
        self._pin_pos = P[self._pins].copy()
        start = P[self.handles].copy()
        energies, total = [], 0
        R = self.rotations(P)
        for s in range(1, n_steps + 1):
            Ts = start + (T - start) * (s / n_steps)
            hist = []
            # the initial guess need not meet the stage's constraints: the first iteration is not compared
            prev = np.inf
            for _ in range(max_iter):
                P = self.global_step(R, Ts)
                R = self.rotations(P)
                e = self.energy(P, R, Ts)
                hist.append(e)
                total += 1
                if e <= 0 or (prev < np.inf and prev - e <= rtol * prev):
                    break
                prev = e
            energies.append(np.asarray(hist))
        return ARAPResult(vertices=P, rotations=R, energy=energies, n_iter=total)


def arap_deform(V, F, handles, targets, *, soft_weight=None, init=None, n_steps: int = 1, max_iter: int = 20,
                rtol: float = 1e-4, weights: str = "cotan") -> ARAPResult:
    """One-shot :class:`ARAP` deformation (see the class and :meth:`ARAP.deform` for the parameters)."""
    solver = ARAP(V, F, handles, soft_weight=soft_weight, weights=weights)
    return solver.deform(targets, init=init, n_steps=n_steps, max_iter=max_iter, rtol=rtol)
