"""Heat-method geodesic distances and their exact gradient with respect to vertex positions.

The heat method of Crane, Weischedel & Wardetzky ("Geodesics in Heat", ACM
TOG 32(5), 2013) on a triangle mesh ``V (n, 3) float64``, ``F (m, 3) int64``:

1. heat flow for a short time ``t``: ``(M + t L) u = delta_s``;
2. normalised negative gradient per face: ``X = -grad u / |grad u|``;
3. Poisson equation ``L phi = div X`` (integrated divergence ``G^T A_f X``);
4. shift: ``d = phi - phi(s)`` so that the source is at distance 0.

:class:`HeatSolver` factors both systems once (scipy SuperLU, host side,
float64) and solves many sources at once.  :func:`heat_geodesic_gradient`
back-propagates a loss on the distances to the vertex positions through every
step (``L(V)``, ``M(V)``, the heat solve, the per-face normalisation, the
divergence, the Poisson solve, the shift and, with the default ``t``, the
dependence of ``t`` on ``V``) with an explicit adjoint; this is what
metric-preserving learning (LIMP, Cosmo et al. 2020) needs.

Notes
-----
Sign conventions follow :mod:`canonforms.canon.operators`: ``L`` is the
positive semi-definite cotangent stiffness matrix (rows sum to zero), ``M`` the
lumped barycentric mass, so the heat step is ``(M + t L) u = delta_s``
(the paper's ``(A - t L_C) u = delta`` with its negative semi-definite
``L_C``).  The right-hand side is the indicator of the source vertex; its scale
does not matter because step 2 normalises.

Departures from the paper, all small:

* the shift puts the *source* at 0 (the paper shifts the smallest value to
  0; the two differ where the heat method dips below the source's value);
* the Poisson system is solved exactly with one pinned vertex per connected
  component (potpourri3d/geometry-central regularise it instead, which moves
  far distances by up to about 1e-3 of the diameter);
* factorizations are SuperLU LU with a symmetric (minimum-degree) ordering and
  no pivoting rather than Cholesky: the same solution, somewhat more fill;
* ``boundary="mean"`` averages the Neumann and Dirichlet heat as the paper
  suggests; the default is Neumann (potpourri3d's choice), and a source on
  the boundary always uses Neumann heat.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from ..kernels._symmetrize import symmetrize_inplace
from .mesh import as_mesh_arrays, unique_edges
from .operators import cotan_laplacian, face_gradient_operator, mass_matrix, symmetric_factor

__all__ = [
    "HeatSolver",
    "heat_geodesic_gradient",
    "heat_geodesics_with_grad",
    "heat_geodesics_torch",
    "mesh_components",
]

_BOUNDARY_MODES = ("neumann", "dirichlet", "mean")

#: bytes one batch of right-hand sides may take (the (3m, b) face-gradient
#: block dominates); bounds memory for all-pairs runs on large meshes
_BATCH_BYTES = 64 * 2**20
#: right-hand sides a SuperLU multi-RHS solve takes at once (it works column block by column
#: block; 8-64 columns are equally fast)
_SOLVE_BLOCK = 32


# ----------------------------------------------------------------------------- helpers

def mesh_components(F: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """Connected components of the vertex graph of ``F``.

    Parameters
    ----------
    F : (m, 3) int64
    n : int
        Number of vertices; a vertex in no face is a component of its own.

    Returns
    -------
    n_components : int
    labels : (n,) int64
        Component of each vertex, numbered in order of their lowest vertex.
    """
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.csr_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    k, labels = csgraph.connected_components(A, directed=False)
    return int(k), labels.astype(np.int64)


def _boundary_vertices(F: np.ndarray, n: int) -> np.ndarray:
    """``(n,) bool``: vertices on an edge that belongs to exactly one face."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E.sort(axis=1)
    E = E[E[:, 0] != E[:, 1]]
    uniq, count = np.unique(E, axis=0, return_counts=True)
    on = np.zeros(n, dtype=bool)
    on[uniq[count == 1].ravel()] = True
    return on


def _mean_edge_length(V: np.ndarray, F: np.ndarray) -> tuple[float, np.ndarray]:
    """Mean length over unique edges (as ``Mesh.mean_edge_length``) and those edges."""
    E = unique_edges(F)
    if len(E) == 0:
        return 0.0, E
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()), E


def _single_thread_blas():
    """Context limiting BLAS to one thread (threadpoolctl when installed, else a no-op).

    SuperLU's triangular solves call many tiny BLAS kernels; a multi-threaded
    OpenBLAS spins its threads up for each, which makes the solves several
    times slower on a machine with few cores.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: the GPU box may lack it
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def _factor(A: sp.spmatrix, what: str):
    """SuperLU factor of a symmetric positive definite matrix, or a clear ValueError."""
    try:
        # minimum degree on A^T + A: 30% less fill than COLAMD on an icosphere, faster solves
        return symmetric_factor(A, ordering="MMD_AT_PLUS_A")
    except RuntimeError as exc:  # "Factor is exactly singular"
        raise ValueError(
            f"the {what} matrix is singular ({exc}); the mesh probably has a component"
            " whose faces all have zero area"
        ) from exc


def _solve(lu, R: np.ndarray) -> np.ndarray:
    """``lu^{-1} R`` for ``R (n, b)``, in column blocks (SuperLU is fastest that way)."""
    out = np.empty_like(R)
    for j in range(0, R.shape[1], _SOLVE_BLOCK):
        out[:, j:j + _SOLVE_BLOCK] = lu.solve(np.ascontiguousarray(R[:, j:j + _SOLVE_BLOCK]))
    return out


def _as_sources(sources, n: int) -> np.ndarray:
    s = np.asarray(sources)
    if s.ndim == 0:
        s = s.reshape(1)
    if s.ndim != 1:
        raise ValueError(f"sources must be an int or a (k,) int array, got shape {s.shape}")
    if s.size == 0:
        raise ValueError("sources is empty: give at least one vertex index")
    if s.dtype.kind == "f":
        if not np.all(np.isfinite(s)) or not np.all(s == np.round(s)):
            raise ValueError(f"sources must be integer vertex indices, got {s.dtype} values")
    elif s.dtype.kind not in "iu" or s.dtype == np.bool_:
        raise ValueError(f"sources must be integer vertex indices, got dtype {s.dtype}")
    s = s.astype(np.int64)
    lo, hi = int(s.min()), int(s.max())
    if lo < 0 or hi >= n:
        raise ValueError(f"sources out of range [0, {n}): min {lo}, max {hi}")
    return s


# ----------------------------------------------------------------------------- the solver

@dataclass
class _Batch:
    """Intermediate values of one forward batch, kept for the adjoint."""

    S: np.ndarray        # (b,) source vertices
    U: np.ndarray        # (n, b) heat after the blend of boundary conditions
    UN: np.ndarray       # (n, b) Neumann heat
    UD: np.ndarray | None  # (n, b) Dirichlet heat (zero on the boundary), or None
    wN: np.ndarray       # (b,) weight of the Neumann solution in U
    Gu: np.ndarray       # (m, 3, b) per-face gradient of U
    gnorm: np.ndarray    # (m, b) |grad u|
    X: np.ndarray        # (m, 3, b) normalised field -grad u / |grad u|
    phi: np.ndarray      # (n, b) pinned Poisson solution (before the shift)
    D: np.ndarray        # (b, n) distances (+inf across components)


class HeatSolver:
    """Heat-method geodesic distances with both factorizations done once.

    Parameters
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles.  The mesh need not be manifold or connected, but the
        method is only accurate on reasonably shaped triangles (see Notes).
    t : float, optional
        Heat time.  Default ``h**2`` with ``h`` the mean edge length (over
        unique edges): the paper's ``t = m h^2`` with ``m = 1``.
    boundary : {"neumann", "dirichlet", "mean"}
        Boundary condition of the heat step on meshes with boundary.
        ``"neumann"`` (default; the natural condition of the cotangent
        Laplacian, as in potpourri3d) or ``"dirichlet"`` (``u = 0`` on the
        boundary) or ``"mean"``, the average of both that the paper
        recommends for meshes with boundary.  Closed meshes: all three are the same.
        A source *on* the boundary always uses the Neumann solution, since the
        Dirichlet one would be identically zero.
    device : None or str
        Accepted for API symmetry with :class:`GeodesicSolver` and validated,
        but the heat method runs on the host: sparse factorization and
        triangular solves in scipy (SuperLU), float64.

    Attributes
    ----------
    t : float
    n_components : int
    labels : (n,) int64
        Connected component of each vertex.
    L : (n, n) scipy.sparse.csr_matrix
        PSD cotangent Laplacian.
    M : (n, n) scipy.sparse.dia_matrix
        Lumped mass.

    Notes
    -----
    * Disconnected meshes: ``L`` is singular once per component; the Poisson
      system pins the lowest-index vertex of each component to 0 (the
      divergence right-hand side sums to zero per component, so the pinned
      system is exact), and the shift makes ``d(source) = 0`` within the
      source's component.  Distances to vertices in *other* components are
      ``+inf``.  A vertex in no face is a component of its own (distance 0 to
      itself, ``inf`` to the rest).
    * Distances are not clipped: the heat method can give small negative
      values near a source on poor meshes.
    * The heat method is an approximation of the geodesic distance. Measured
      mean relative error at the default ``t`` (bench/bench_heat.py): 1.04%
      (icosphere, n = 2,562) and 0.75% (n = 10,242) against great circles;
      2.4% (bent tube, n = 2,003) and 1.3% (n = 9,986) against exact
      geodesics; more on sliver triangles (clamped cotangents, ``TOL.max_cot``).
      Degenerate (zero-area) faces get a zero gradient and no mass.
    * Rows of :meth:`distances` are not symmetric (``d_s(v) != d_v(s)``);
      :meth:`all_pairs` symmetrises by the mean.
    """

    def __init__(self, V, F, *, t: float | None = None, boundary: str = "neumann",
                 device=None):
        V, F = as_mesh_arrays(V, F)
        if boundary not in _BOUNDARY_MODES:
            raise ValueError(f"boundary must be one of {_BOUNDARY_MODES}, got {boundary!r}")
        if device is not None:
            from ..kernels.device import resolve_device

            self.device = resolve_device(device).name
        else:
            self.device = "cpu"
        self.V, self.F = V, F
        n = self.n = V.shape[0]
        self.m = F.shape[0]
        self.boundary = boundary

        h, _ = _mean_edge_length(V, F)
        self.t_is_default = t is None
        if t is None:
            t = h * h
        t = float(t)
        if not np.isfinite(t) or t <= 0:
            raise ValueError(f"t must be a positive finite number, got {t!r}")
        self.t = t
        self.mean_edge_length = h

        self.n_components, self.labels = mesh_components(F, n)
        used = np.zeros(n, dtype=bool)
        used[F.ravel()] = True
        self._isolated = ~used

        self.L = cotan_laplacian(V, F)
        self.M = mass_matrix(V, F)
        self.G = face_gradient_operator(V, F)  # (3m, n)
        self.face_areas = 0.5 * np.linalg.norm(
            np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
        # a vertex in no face has a zero row in M + tL and in L: an identity
        # row keeps both systems regular and leaves that vertex at 0
        iso = sp.diags(self._isolated.astype(np.float64))

        A = (self.M + t * self.L + iso).tocsc()
        self._heatN = _factor(A, "heat (M + tL)")

        self.on_boundary = _boundary_vertices(F, n)
        self._interior = None
        self._heatD = None
        if boundary != "neumann" and self.on_boundary.any():
            self._interior = np.flatnonzero(~self.on_boundary)
            if self._interior.size:
                AD = A[self._interior][:, self._interior]
                self._heatD = _factor(AD, "Dirichlet heat")

        # Poisson: pin the lowest vertex of each component
        first = np.full(self.n_components, n, dtype=np.int64)
        np.minimum.at(first, self.labels, np.arange(n))
        self.pins = first
        # the pinned rows and columns are replaced by the identity (rather than
        # removed), so the solve needs no gather/scatter of the right-hand side
        free = np.ones(n, dtype=bool)
        free[first] = False
        Pf = sp.diags(free.astype(np.float64))
        K = (Pf @ self.L @ Pf + sp.diags((~free).astype(np.float64))).tocsc()
        self._poisson = _factor(K, "pinned Laplacian")

    # -- batching -----------------------------------------------------------
    def _batch_size(self, batch_size: int | None) -> int:
        if batch_size is not None:
            b = int(batch_size)
            if b < 1:
                raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
            return b
        # about 12 float64 values per face-coordinate and vertex per column
        per_col = 8 * (4 * 3 * self.m + 6 * self.n)
        return int(max(1, min(1024, _BATCH_BYTES // per_col)))

    # -- the four steps -----------------------------------------------------
    def _heat(self, S: np.ndarray):
        n, b = self.n, len(S)
        R = np.zeros((n, b))
        R[S, np.arange(b)] = 1.0
        UN = _solve(self._heatN, R)
        wN = np.ones(b)
        UD = None
        if self._heatD is not None:
            interior = self._interior
            UD = np.zeros((n, b))
            UD[interior] = _solve(self._heatD, R[interior])
            if self.boundary == "dirichlet":
                wN = np.where(self.on_boundary[S], 1.0, 0.0)
            else:
                wN = np.where(self.on_boundary[S], 1.0, 0.5)
            U = UN * wN + UD * (1.0 - wN)
        else:
            U = UN
        return U, UN, UD, wN

    def _pinned_solve(self, R: np.ndarray) -> np.ndarray:
        """``phi = L^+ R`` with ``phi = 0`` at each component's pin (``R`` is overwritten)."""
        R[self.pins] = 0.0
        out = _solve(self._poisson, R)
        out[self.pins] = 0.0
        return out

    def _forward(self, S: np.ndarray, keep: bool = True) -> _Batch:
        """Distances of one batch; ``keep=False`` skips what only the adjoint needs."""
        m, b = self.m, len(S)
        U, UN, UD, wN = self._heat(S)
        Gu = (self.G @ U).reshape(m, 3, b)
        gnorm = np.sqrt(np.einsum("mxb,mxb->mb", Gu, Gu))
        # a face where u is constant (far beyond underflow, or degenerate) has
        # no direction: give it a zero field instead of 0/0
        inv = np.divide(-1.0, gnorm, out=np.zeros_like(gnorm), where=gnorm > 0)
        if keep:
            X = Gu * inv[:, None, :]
            XA = X * self.face_areas[:, None, None]
        else:  # one buffer: X scaled by the face area, in place of grad u
            X = None
            inv *= self.face_areas[:, None]
            XA = Gu
            XA *= inv[:, None, :]
        div = self.G.T @ XA.reshape(3 * m, b)  # (n, b)
        phi = self._pinned_solve(div)
        D = (phi - phi[S, np.arange(b)][None, :]).T  # (b, n), a view
        if self.n_components > 1:
            D = D.copy()
            D[self.labels[None, :] != self.labels[S][:, None]] = np.inf
        if not keep:
            return _Batch(S, None, None, None, wN, None, None, None, None, D)
        return _Batch(S, U, UN, UD, wN, Gu, gnorm, X, phi, D)

    # -- public -------------------------------------------------------------
    def distances(self, sources, *, batch_size: int | None = None) -> np.ndarray:
        """Heat-method distances from each source to every vertex.

        Parameters
        ----------
        sources : int or (k,) int array
            Source vertices; each gives one row (not a multi-source set).
        batch_size : int, optional
            Sources solved together; default bounds the work arrays to about
            64 MiB.

        Returns
        -------
        D : (k, n) float64
            ``D[i, v]`` approximates the geodesic distance from ``sources[i]``
            to ``v``; ``D[i, sources[i]] == 0``; ``+inf`` across components.
        """
        S = _as_sources(sources, self.n)
        b = self._batch_size(batch_size)
        out = np.empty((len(S), self.n))
        with _single_thread_blas():
            for j in range(0, len(S), b):
                out[j:j + b] = self._forward(S[j:j + b], keep=False).D
        return out

    def all_pairs(self, *, symmetrize: bool = True, batch_size: int | None = None,
                  dtype=np.float64) -> np.ndarray:
        """The ``(n, n)`` heat distance matrix.

        Parameters
        ----------
        symmetrize : bool
            The heat matrix is not symmetric (``max |D - D^T|`` of 0.01–0.12
            on good meshes); with ``True`` (default) it is replaced by the
            mean ``(D + D^T) / 2``, which keeps the zero diagonal.
        batch_size : int, optional
            See :meth:`distances`.
        dtype : numpy dtype
            Of the returned matrix (``float32`` halves the memory at large n).

        Returns
        -------
        D : (n, n) dtype
        """
        n = self.n
        b = self._batch_size(batch_size)
        D = np.empty((n, n), dtype=dtype)
        with _single_thread_blas():
            for j in range(0, n, b):
                S = np.arange(j, min(n, j + b))
                D[j:j + len(S)] = self._forward(S, keep=False).D
        if symmetrize:
            symmetrize_inplace(D, "mean")
        return D


# ----------------------------------------------------------------------------- adjoint
#
# Per face f with corners p0, p1, p2 (rows of V[F[f]]):
#   e_k = edge opposite corner k:  e0 = p2 - p1, e1 = p0 - p2, e2 = p1 - p0
#   N   = (p1 - p0) x (p2 - p0)     (|N| = 2 area)
#   for vertex values a: w_a = sum_k a_k e_k,  grad a = N x w_a / |N|^2
#   dw_a / dp_j = s_j(a) I with s_j = a_{j+1} - a_{j+2}
#   for a scalar f(N):  df/dp_j = (df/dN) x e_j
# The cotangent form is a^T L b = sum_f w_a . w_b / (2 |N|), the mass form
# a^T M b = sum_f |N|/6 sum_k a_k b_k, the divergence form
# a^T G^T A_f X = sum_f X . (N x w_a) / (2 |N|).


class _FaceGeometry:
    def __init__(self, V: np.ndarray, F: np.ndarray):
        P = V[F]  # (m, 3 corners, 3)
        self.F = F
        self.e = np.stack([P[:, 2] - P[:, 1], P[:, 0] - P[:, 2], P[:, 1] - P[:, 0]], axis=1)
        self.N = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])  # (m, 3)
        self.nN = np.linalg.norm(self.N, axis=1)  # (m,)
        ok = self.nN > 0  # degenerate faces carry no gradient (as in the forward)
        self.inv = np.divide(1.0, self.nN, out=np.zeros_like(self.nN), where=ok)
        self.grad = np.zeros((len(F), 3, 3))  # (m, corner, xyz) accumulated dLoss/dp

    def coeffs(self, a: np.ndarray):
        """``w_a (m, 3, b)`` and ``s(a) (m, 3 corners, b)`` for vertex values ``a (n, b)``."""
        af = a[self.F]  # (m, 3, b)
        w = np.einsum("mkb,mkx->mxb", af, self.e)
        s = np.roll(af, -1, axis=1) - np.roll(af, -2, axis=1)
        return w, s

    def _add_N(self, Nbar: np.ndarray):
        """Chain a per-face ``dLoss/dN (m, 3)`` to the corners."""
        self.grad += np.cross(Nbar[:, None, :], self.e)

    def add_cotan_form(self, a: np.ndarray, b: np.ndarray, scale: float):
        """Accumulate ``d/dV [scale * sum_cols a^T L(V) b]`` with ``a, b`` fixed."""
        wa, sa = self.coeffs(a)
        wb, sb = self.coeffs(b)
        h = 0.5 * self.inv
        Q = np.einsum("mxb,mxb->m", wa, wb) * h  # sum over columns
        self.grad += scale * h[:, None, None] * (
            np.einsum("mkb,mxb->mkx", sa, wb) + np.einsum("mkb,mxb->mkx", sb, wa))
        self._add_N(-scale * (Q * self.inv * self.inv)[:, None] * self.N)

    def add_mass_form(self, a: np.ndarray, b: np.ndarray, scale: float):
        """Accumulate ``d/dV [scale * sum_cols a^T M(V) b]`` (lumped mass)."""
        alpha = np.einsum("mkb,mkb->m", a[self.F], b[self.F]) / 6.0  # d/d|N|
        self._add_N(scale * (alpha * self.inv)[:, None] * self.N)

    def add_grad_form(self, c: np.ndarray, a: np.ndarray, power: int, scale: float):
        """Accumulate ``d/dV [scale * sum_cols c . (N x w_a) / |N|^power]``, ``c (m, 3, b)`` fixed."""
        wa, sa = self.coeffs(a)
        invp = self.inv ** power
        cxN = np.cross(c, self.N[:, :, None], axis=1)  # (m, 3, b)
        R = np.einsum("mxb,mxb->m", c, np.cross(self.N[:, :, None], wa, axis=1)) * invp
        self.grad += scale * invp[:, None, None] * np.einsum("mkb,mxb->mkx", sa, cxN)
        Nbar = np.cross(wa, c, axis=1).sum(axis=2) * invp[:, None]
        Nbar -= (power * R * self.inv * self.inv)[:, None] * self.N
        self._add_N(scale * Nbar)

    def vertex_gradient(self, n: int) -> np.ndarray:
        out = np.zeros((n, 3))
        for k in range(3):
            np.add.at(out, self.F[:, k], self.grad[:, k])
        return out


def _backward(solver: HeatSolver, fwd: _Batch, Dbar: np.ndarray, geo: _FaceGeometry) -> float:
    """Accumulate ``dLoss/dV`` of one batch into ``geo``; return ``dLoss/dt``."""
    S, b = fwd.S, len(fwd.S)
    cols = np.arange(b)
    # shift: d = phi - phi[s] on the source's component
    phibar = Dbar.T.copy()  # (n, b)
    phibar[S, cols] -= Dbar.sum(axis=1)
    # Poisson: phi = K^{-1} div (pinned); K symmetric
    lam = solver._pinned_solve(phibar)  # overwrites phibar at the pins (unused after)
    geo.add_cotan_form(lam, fwd.phi, -1.0)
    # divergence: div = G^T A_f X
    geo.add_grad_form(fwd.X, lam, power=1, scale=0.5)
    Xbar = (solver.G @ lam).reshape(solver.m, 3, b) * solver.face_areas[:, None, None]
    # normalisation: X = -g / |g|
    inv = np.divide(1.0, fwd.gnorm, out=np.zeros_like(fwd.gnorm), where=fwd.gnorm > 0)
    ghat = -fwd.X
    proj = np.einsum("mxb,mxb->mb", ghat, Xbar)
    gbar = -(Xbar - ghat * proj[:, None, :]) * inv[:, None, :]
    # per-face gradient: g = G(V) u
    geo.add_grad_form(gbar, fwd.U, power=2, scale=1.0)
    ubar = solver.G.T @ gbar.reshape(3 * solver.m, b)  # (n, b)
    # heat: (M + tL) u = delta (Neumann), and the Dirichlet restriction
    tbar = 0.0
    solves = [(fwd.UN, _solve(solver._heatN, ubar * fwd.wN))]
    if fwd.UD is not None:
        mu = np.zeros_like(ubar)
        mu[solver._interior] = _solve(solver._heatD, (ubar * (1.0 - fwd.wN))[solver._interior])
        solves.append((fwd.UD, mu))
    for u, mu in solves:
        geo.add_mass_form(mu, u, -1.0)
        geo.add_cotan_form(mu, u, -solver.t)
        tbar -= float(np.einsum("nb,nb->", mu, solver.L @ u))
    return tbar


def _t_gradient(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``d t / dV`` for ``t = h^2``, ``h`` the mean unique-edge length."""
    h, E = _mean_edge_length(V, F)
    d = V[E[:, 1]] - V[E[:, 0]]
    ln = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.divide(d, ln, out=np.zeros_like(d), where=ln > 0) / len(E)
    dh = np.zeros_like(V)
    np.add.at(dh, E[:, 1], u)
    np.add.at(dh, E[:, 0], -u)
    return 2.0 * h * dh


def _gradient(solver: HeatSolver, S: np.ndarray, dL_dD: np.ndarray,
              batch_size: int | None) -> np.ndarray:
    Dbar = np.asarray(dL_dD, dtype=np.float64)
    if Dbar.shape != (len(S), solver.n):
        raise ValueError(f"dL_dD must be (k, n) = {(len(S), solver.n)}, got {Dbar.shape}")
    # entries across components (D = inf) do not depend on V: drop them
    # before checking, so that a loss giving NaN there is still accepted
    same = solver.labels[None, :] == solver.labels[S][:, None]
    Dbar = np.where(same, Dbar, 0.0)
    if not np.all(np.isfinite(Dbar)):
        bad = int(np.count_nonzero(~np.isfinite(Dbar)))
        raise ValueError(f"dL_dD has {bad} NaN/inf value(s) where the distance is finite")
    geo = _FaceGeometry(solver.V, solver.F)
    b = solver._batch_size(batch_size)
    tbar = 0.0
    with _single_thread_blas():
        for j in range(0, len(S), b):
            fwd = solver._forward(S[j:j + b])
            tbar += _backward(solver, fwd, Dbar[j:j + b], geo)
    grad = geo.vertex_gradient(solver.n)
    if solver.t_is_default:
        grad += tbar * _t_gradient(solver.V, solver.F)
    return grad


def heat_geodesic_gradient(V, F, sources, dL_dD, *, t: float | None = None,
                           boundary: str = "neumann", batch_size: int | None = None,
                           solver: HeatSolver | None = None) -> np.ndarray:
    """Gradient of a loss on heat-method distances with respect to the vertex positions.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    sources : int or (k,) int array
    dL_dD : (k, n) float64
        ``dLoss/dD`` for ``D = HeatSolver(V, F, t=t).distances(sources)``.
        Entries where ``D`` is ``+inf`` (other components) are ignored.
    t : float, optional
        ``None`` (default): ``t = h(V)^2`` and its dependence on ``V`` is
        differentiated too; a number: ``t`` held fixed.
    boundary : {"neumann", "dirichlet", "mean"}
        As in :class:`HeatSolver`.
    batch_size : int, optional
    solver : HeatSolver, optional
        A solver already built for ``(V, F, t, boundary)``; saves the factorizations.

    Returns
    -------
    dL_dV : (n, 3) float64

    Notes
    -----
    An explicit adjoint (reverse mode) through every step: the heat solve
    (``mu = (M + tL)^{-1} ubar``, contributing ``-mu^T d(M + tL) u``), the
    per-face gradient ``G(V) u``, the normalisation ``X = -g/|g|``, the
    divergence ``G(V)^T A_f(V) X``, the pinned Poisson solve
    (``-lambda^T dL phi``) and the shift ``phi - phi(s)``.  It costs two
    forward and two adjoint solves per source.  The derivative is that of the
    unclamped cotangent formula: on faces where ``TOL.max_cot`` clamps a
    cotangent (near-degenerate triangles) it is not the derivative of the
    clamped forward.  ``X`` is not differentiable where ``grad u = 0`` (such a
    face contributes nothing).
    """
    if solver is None:
        solver = HeatSolver(V, F, t=t, boundary=boundary)
    else:
        _check_solver(solver, V, F, t)
    S = _as_sources(sources, solver.n)
    return _gradient(solver, S, dL_dD, batch_size)


def _check_solver(solver: HeatSolver, V, F, t) -> None:
    V, F = as_mesh_arrays(V, F)
    if solver.V.shape != V.shape or not np.array_equal(solver.V, V) or not np.array_equal(solver.F, F):
        raise ValueError("solver was built for a different mesh than (V, F)")
    if (t is None) != solver.t_is_default or (t is not None and float(t) != solver.t):
        raise ValueError(f"solver was built with t={solver.t} (default: {solver.t_is_default}), got t={t!r}")


def heat_geodesics_with_grad(V, F, sources, loss_fn: Callable[[np.ndarray], tuple[float, np.ndarray]],
                             *, t: float | None = None, boundary: str = "neumann",
                             batch_size: int | None = None):
    """Heat distances, a loss on them and its gradient with respect to ``V``, in one call.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    sources : int or (k,) int array
    loss_fn : callable
        ``loss_fn(D) -> (loss, dloss_dD)`` with ``D (k, n)`` the distances and
        ``dloss_dD (k, n)`` its gradient (ignored where ``D`` is inf).
    t, boundary, batch_size :
        As in :func:`heat_geodesic_gradient`.

    Returns
    -------
    loss : float
    D : (k, n) float64
    dL_dV : (n, 3) float64
    """
    solver = HeatSolver(V, F, t=t, boundary=boundary)
    S = _as_sources(sources, solver.n)
    D = solver.distances(S, batch_size=batch_size)
    loss, dbar = loss_fn(D)
    return float(loss), D, _gradient(solver, S, dbar, batch_size)


# ----------------------------------------------------------------------------- torch

@functools.cache
def _torch_function():
    """The ``torch.autograd.Function`` of :func:`heat_geodesics_torch`, built on first use.

    Built lazily so that importing this module does not import torch; cached
    because the class is the same every time (no state, nothing it switches).
    """
    import torch

    class _HeatGeodesics(torch.autograd.Function):
        @staticmethod
        def forward(ctx, V, F_np, S_np, t, boundary):
            Vn = V.detach().cpu().numpy().astype(np.float64)
            solver = HeatSolver(Vn, F_np, t=t, boundary=boundary)
            D = solver.distances(S_np)
            ctx.solver, ctx.S = solver, S_np
            return torch.as_tensor(D, dtype=V.dtype, device=V.device)

        @staticmethod
        def backward(ctx, grad_out):
            g = grad_out.detach().cpu().numpy().astype(np.float64)
            grad = _gradient(ctx.solver, ctx.S, g, None)
            return (torch.as_tensor(grad, dtype=grad_out.dtype, device=grad_out.device),
                    None, None, None, None)

    return _HeatGeodesics


def heat_geodesics_torch(V, F, sources, *, t: float | None = None, boundary: str = "neumann"):
    """Heat distances as a differentiable ``torch`` operation (needs torch).

    Parameters
    ----------
    V : (n, 3) torch.Tensor
        Positions; the gradient flows back to it.
    F : (m, 3) int array or tensor
    sources : int or (k,) int array or tensor
    t, boundary :
        As in :func:`heat_geodesic_gradient` (``t=None`` differentiates ``t(V)``).

    Returns
    -------
    D : (k, n) torch.Tensor
        Same dtype and device as ``V``.  The solve runs on the host in
        float64 (the tensor is copied there and back); entries across
        components are ``+inf`` and get no gradient.
    """
    fn = _torch_function()
    F_np = np.asarray(F.detach().cpu().numpy() if hasattr(F, "detach") else F)
    S_np = np.asarray(sources.detach().cpu().numpy() if hasattr(sources, "detach") else sources)
    S_np = _as_sources(S_np, int(V.shape[0]))
    return fn.apply(V, F_np, S_np, t, boundary)
