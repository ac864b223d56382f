"""Sparse symmetric positive-definite solve on a Warp device: Jacobi-preconditioned conjugate gradient.

``A x = b`` for a ``scipy.sparse`` SPD matrix ``A`` (a mesh Laplacian with
one vertex a connected component pinned, in this library), on a float64 CSR
copy of ``A``.  This is what keeps a whole-mesh Poisson solve on the GPU,
where the host's sparse LU would be the largest stage of a full-resolution
form.

Algorithm and tolerances
------------------------
Preconditioned CG (Hestenes & Stiefel 1952) with the diagonal (Jacobi)
preconditioner, started at ``x0`` (zero unless given), stopped when the
recursively updated residual satisfies ``|b - A x| <= rtol |b|`` (checked
every ``check_every`` iterations, so up to ``check_every - 1`` iterations
past that point) or after ``maxiter`` iterations.  The true residual
``|b - A x| / |b|`` is then recomputed in float64 on the host (one sparse
product) and returned; it is what ``converged`` tests.  On mesh Laplacians
Jacobi-CG needs ``O(sqrt(n))`` iterations a digit (about 450 at 10k and
1,550 at 50k vertices to ``rtol = 1e-10``), and the solution agrees with a
sparse LU's to about ``rtol`` relative to its range.

Kernels
-------
Two launches an iteration, each thread walking rows with a grid stride:

1. ``p = z + beta p_old`` and ``q = A p`` with the block sums of ``p . q``;
   ``beta`` is the ratio of the last two ``r . z``.  A row's product needs
   its neighbours' new ``p_j``, which other blocks write in the same launch,
   so each thread forms them itself from ``z_j`` and ``p_old_j`` (the
   directions alternate between two buffers: no thread overwrites what
   another reads).  This is the textbook iteration, not a recurrence for
   ``q``: the same numbers up to rounding order, one launch fewer;
2. ``x += alpha p``, ``r -= alpha q``, ``z = r / diag(A)`` and the block sums
   of ``r . z`` and ``r . r``, ``alpha = (r . z) / (p . q)``.

The start launch sets ``r = b - A x``, ``z = r / diag(A)`` and ``p_old = 0``
(so the first direction is ``z``).  The ``r . z`` block sums are
double-buffered so that a launch never overwrites what it reads.  Each block
adds the (at most :data:`~canonforms.kernels._reduce.CG_BLOCKS`) block sums
it needs by one cooperative tile load and a tree sum in a fixed order, so
there is no separate reduction launch and no atomic.  On CUDA the block size
is the smallest power of two from 128 to 1024 that keeps the blocks within
that count (:func:`~canonforms.kernels._reduce.cg_launch_shape`), and the
``check_every`` iterations between two checks are captured once as a CUDA
graph and replayed.  Everything is float64 on the device; the result is
deterministic on a given device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ._reduce import block_total, cg_launch_shape
from .device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["CgResult", "DeviceSystem", "spd_cg"]

@wp.func
def _row(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
         diag: wp.array(dtype=wp.float64), P: wp.array(dtype=wp.float64), i: int):
    # (A p)_i = diag_i p_i + the off-diagonal entries of row i
    q = diag[i] * P[i]
    for k in range(off[i], off[i + 1]):
        q += val[k] * P[col[k]]
    return q


@wp.kernel
def _cg_apply(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
              diag: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64), Pold: wp.array(dtype=wp.float64),
              P: wp.array(dtype=wp.float64), Q: wp.array(dtype=wp.float64), pq: wp.array2d(dtype=wp.float64),
              rz: wp.array2d(dtype=wp.vec2d), latest: int):
    # p = z + beta p_old and q = A p, every neighbour's p_j formed from z_j and p_old_j here (p_old is the other
    # buffer, so no thread overwrites what another reads); the block's share of p . q
    blk, lane = wp.tid()
    n = Z.shape[0]
    nb = pq.shape[1]
    B = wp.block_dim()
    num = block_total(rz, latest)[0]
    den = block_total(rz, 1 - latest)[0]
    beta = wp.float64(0.0)
    if den > wp.float64(0.0):
        beta = num / den
    s = wp.float64(0.0)
    i = blk * B + lane
    while i < n:
        p = Z[i] + beta * Pold[i]
        q = diag[i] * p
        for k in range(off[i], off[i + 1]):
            j = col[k]
            q += val[k] * (Z[j] + beta * Pold[j])
        P[i] = p
        Q[i] = q
        s += p * q
        i += nb * B
    t = wp.tile_sum(wp.tile(s))
    if lane == 0:
        pq[0, blk] = wp.tile_extract(t, 0)


@wp.kernel
def _cg_update(pq: wp.array2d(dtype=wp.float64), rz: wp.array2d(dtype=wp.vec2d), old: int,
               diag: wp.array(dtype=wp.float64), P: wp.array(dtype=wp.float64), Q: wp.array(dtype=wp.float64),
               X: wp.array(dtype=wp.float64), R: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64)):
    # alpha = (r . z) / (p . q); x += alpha p, r -= alpha q, z = r / diag; the block's (r . z, r . r) into row 1 - old
    blk, lane = wp.tid()
    n = P.shape[0]
    nb = pq.shape[1]
    B = wp.block_dim()
    num = block_total(rz, old)[0]
    den = block_total(pq, 0)
    alpha = wp.float64(0.0)
    if den > wp.float64(0.0):
        alpha = num / den
    s = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    i = blk * B + lane
    while i < n:
        X[i] = X[i] + alpha * P[i]
        r = R[i] - alpha * Q[i]
        z = r / diag[i]
        R[i] = r
        Z[i] = z
        s += wp.vec2d(r * z, r * r)
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        rz[1 - old, blk] = wp.tile_extract(t, 0)


@wp.kernel
def _cg_start(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
              diag: wp.array(dtype=wp.float64), b: wp.array(dtype=wp.float64), X: wp.array(dtype=wp.float64),
              R: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64), Pold: wp.array(dtype=wp.float64),
              rz: wp.array2d(dtype=wp.vec2d)):
    # r = b - A x, z = r / diag, p_old = 0 (the first direction is z whatever beta); the block's (r . z, r . r)
    # into both rows (so the first beta is 1, finite)
    blk, lane = wp.tid()
    n = X.shape[0]
    nb = rz.shape[1]
    B = wp.block_dim()
    s = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    i = blk * B + lane
    while i < n:
        r = b[i] - _row(off, col, val, diag, X, i)
        z = r / diag[i]
        R[i] = r
        Z[i] = z
        Pold[i] = wp.float64(0.0)
        s += wp.vec2d(r * z, r * r)
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        v = wp.tile_extract(t, 0)
        rz[0, blk] = v
        rz[1, blk] = v


@dataclass(frozen=True)
class CgResult:
    """Solution of :func:`spd_cg`.

    Attributes
    ----------
    x : (n,) float64 ndarray, on the host
    iterations : int
        CG iterations run.
    residual : float
        True relative residual ``|b - A x| / |b|`` (float64, host), 0 for ``b = 0``.
    converged : bool
        ``residual <= rtol`` (with a factor-10 allowance for the recursive residual's drift).
    """

    x: np.ndarray
    iterations: int
    residual: float
    converged: bool


def _check(A, b, x0):
    if not sp.issparse(A):
        raise TypeError(f"A must be a scipy.sparse matrix, got {type(A).__name__}")
    n = A.shape[0]
    if A.shape != (n, n) or n == 0:
        raise ValueError(f"A must be a non-empty square matrix, got shape {A.shape}")
    b = np.asarray(b, dtype=np.float64)
    if b.shape != (n,):
        raise ValueError(f"b must have shape ({n},), got {b.shape}")
    A = sp.csr_matrix(A, dtype=np.float64)
    if not (np.all(np.isfinite(A.data)) and np.all(np.isfinite(b))):
        raise ValueError("A and b must be finite")
    d = A.diagonal()
    if np.any(d <= 0):
        raise ValueError(f"A has {int(np.sum(d <= 0))} non-positive diagonal entries: not positive definite "
                         "(pin one vertex of every connected component of a Laplacian)")
    if x0 is not None:
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be ({n},) finite, got shape {x0.shape}")
    return A, b, x0




class DeviceSystem:
    """An SPD matrix on a Warp device as its diagonal and its off-diagonal entries by row (CSR), all float64.

    Parameters
    ----------
    offsets : (n + 1,) wp.array of int32
    columns : wp.array of int32
        Column of every off-diagonal entry (row ``i``: ``offsets[i] .. offsets[i + 1] - 1``).
    values : wp.array of float64
        The off-diagonal entries.
    diag : (n,) wp.array of float64
        The diagonal, positive (the caller checks; a pinned row is ``1`` with no entries).
    device : str
        The Warp device the arrays live on.
    """

    def __init__(self, offsets, columns, values, diag, device: str):
        self.offsets, self.columns, self.values, self.diag = offsets, columns, values, diag
        self.n = diag.shape[0]
        self.device = device

    @classmethod
    def from_scipy(cls, A: sp.csr_matrix, device: str) -> DeviceSystem:
        """Upload a host CSR matrix (diagonal split from the rest)."""
        A = A.tocoo()
        off = A.row != A.col
        n = A.shape[0]
        rows, cols, vals = A.row[off], A.col[off], A.data[off]
        order = np.argsort(rows, kind="stable")
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(np.bincount(rows, minlength=n), out=offsets[1:])
        diag = np.bincount(A.row[~off], weights=A.data[~off], minlength=n)
        return cls(wp.array(offsets, dtype=wp.int32, device=device),
                   wp.array(cols[order].astype(np.int32), dtype=wp.int32, device=device),
                   wp.array(vals[order], dtype=wp.float64, device=device),
                   wp.array(diag, dtype=wp.float64, device=device), device)

    def solve(self, b, x, *, rtol: float, maxiter: int, check_every: int, bnorm: float) -> tuple[int, float]:
        """Run CG on ``A x = b`` (``b``, ``x``: float64 device arrays; ``x`` holds the start and gets the result).

        Returns ``(iterations, true relative residual |b - A x| / bnorm)``, the
        residual recomputed from ``x`` on the device.
        """
        d, n = self.device, self.n
        gpu = not wp.get_device(d).is_cpu
        B, nb = cg_launch_shape(n, gpu)
        f64 = wp.float64
        R, Z, Q = (wp.zeros(n, dtype=f64, device=d) for _ in range(3))
        P = [wp.zeros(n, dtype=f64, device=d) for _ in range(2)]  # iteration k writes P[k % 2], reads the other
        pq = wp.zeros((1, nb), dtype=f64, device=d)
        rz = wp.zeros((2, nb), dtype=wp.vec2d, device=d)
        A = [self.offsets, self.columns, self.values, self.diag]

        def rnorm(buf):
            return float(np.sqrt(abs(np.sum(rz.numpy()[buf, :, 1]))))

        # the two launches of an iteration for either parity, arguments packed once
        kw = {"block_dim": B, "device": d, "record_cmd": True}
        cmds = [[wp.launch_tiled(_cg_apply, dim=[nb], inputs=A + [Z, P[1 - k], P[k], Q, pq, rz, k], **kw),
                 wp.launch_tiled(_cg_update, dim=[nb], inputs=[pq, rz, k, self.diag, P[k], Q, x, R, Z], **kw)]
                for k in (0, 1)]

        def iterations(k0, count):
            for k in range(k0, k0 + count):
                for c in cmds[k % 2]:
                    c.launch()

        start = wp.launch_tiled(_cg_start, dim=[nb], inputs=A + [b, x, R, Z, P[1], rz], **kw)
        start.launch()
        tol = rtol * bnorm
        done = 0
        res = rnorm(0)
        graphs = {}
        while res > tol and np.isfinite(res) and done < maxiter:
            count = min(check_every, maxiter - done)
            if gpu and count == check_every:
                key = done % 2  # the parity of the chunk's first iteration picks the buffers (even chunks: one graph)
                if key not in graphs:
                    with wp.ScopedCapture(device=d) as cap:
                        iterations(done, count)
                    graphs[key] = cap.graph
                wp.capture_launch(graphs[key])
            else:
                iterations(done, count)
            done += count
            res = rnorm(done % 2)
        start.launch()  # the true residual b - A x of the result (R, Z, P are scratch now)
        return done, rnorm(0) / bnorm


def spd_cg(A, b, *, device=None, rtol: float = 1e-10, maxiter: int | None = None, x0=None,
           check_every: int = 25) -> CgResult:
    """Solve ``A x = b`` (``A`` sparse SPD) by Jacobi-preconditioned CG on a Warp device (module docstring).

    Parameters
    ----------
    A : scipy.sparse matrix (n, n)
        Symmetric positive definite (not checked beyond a positive diagonal).
    b : (n,) array_like
    device : None or str
        A Warp device (``"cpu"``, ``"cuda[:i]"``); OpenCL devices are refused.
    rtol : float
        Relative residual to stop at.
    maxiter : int, optional
        Most iterations (default ``n``: CG's exact-arithmetic bound).
    x0 : (n,) array_like, optional
        Start (default 0).
    check_every : int
        Iterations between convergence checks (each one a small read-back;
        on CUDA, the length of the captured graph).

    Returns
    -------
    CgResult
    """
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"rtol must be a positive finite number, got {rtol}")
    if check_every < 1:
        raise ValueError(f"check_every must be >= 1, got {check_every}")
    dev = resolve_device(device)
    if not dev.is_warp:
        raise ValueError(f"spd_cg runs on Warp devices (cpu / cuda), got {dev.name}")
    A, b, x0 = _check(A, b, x0)
    n = A.shape[0]
    maxiter = n if maxiter is None else int(maxiter)
    if maxiter < 1:
        raise ValueError(f"maxiter must be >= 1, got {maxiter}")
    bnorm = float(np.linalg.norm(b))
    if bnorm == 0.0:
        return CgResult(np.zeros(n), 0, 0.0, True)

    d = dev.warp_name
    system = DeviceSystem.from_scipy(A, d)
    X = wp.array(np.zeros(n) if x0 is None else x0, dtype=wp.float64, device=d)
    iterations, _ = system.solve(wp.array(b, dtype=wp.float64, device=d), X, rtol=rtol, maxiter=maxiter,
                                 check_every=check_every, bnorm=bnorm)
    x = X.numpy()
    residual = float(np.linalg.norm(b - A @ x) / bnorm)
    return CgResult(x, iterations, residual, bool(np.isfinite(residual) and residual <= 10 * rtol))
