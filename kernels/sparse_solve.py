"""Sparse symmetric positive-definite solve on a Warp device: Jacobi-preconditioned conjugate gradient.

``A x = b`` for a ``scipy.sparse`` SPD matrix ``A`` (a mesh Laplacian with
one vertex a connected component pinned, in this library), run by Warp's own
solver (:func:`warp.optim.linear.cg`) on a float64 BSR copy of ``A`` with 1x1
blocks and the diagonal (Jacobi) preconditioner
(:func:`warp.optim.linear.preconditioner`, ``"diag"``).  This is what keeps a
whole-mesh Poisson solve on the GPU, where the host's sparse LU would be the
largest stage of a full-resolution form.

Algorithm and tolerances
------------------------
Preconditioned CG (Hestenes & Stiefel 1952) started at ``x0`` (zero unless
given), stopped when the recursively updated residual satisfies
``|b - A x| <= rtol |b|`` (checked every ``check_every`` iterations, so up to
``check_every - 1`` iterations past that point) or after ``maxiter``
iterations.  The true residual ``|b - A x| / |b|`` is then recomputed in
float64 on the host (one sparse product) and returned; it is what
``converged`` tests.  On mesh Laplacians Jacobi-CG needs ``O(sqrt(n))``
iterations a digit (about 450 at 10k and 1,550 at 50k vertices to
``rtol = 1e-10``), and the solution agrees with a sparse LU's to about
``rtol`` relative to its range.

Everything is float64 on the device; the result is deterministic on a given
device (Warp's reductions run in a fixed order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .device import resolve_device, warp

__all__ = ["CgResult", "spd_cg"]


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
        Iterations between convergence checks (each one a small read-back).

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

    wp = warp()
    import warp.optim.linear as wpl
    import warp.sparse as wps

    coo = A.tocoo()
    with wp.ScopedDevice(dev.warp_name):
        Ad = wps.bsr_from_triplets(n, n, wp.array(coo.row.astype(np.int32), dtype=wp.int32),
                                   wp.array(coo.col.astype(np.int32), dtype=wp.int32),
                                   wp.array(coo.data, dtype=wp.float64), prune_numerical_zeros=False)
        bd = wp.array(b, dtype=wp.float64)
        xd = wp.array(np.zeros(n) if x0 is None else x0, dtype=wp.float64)
        M = wpl.preconditioner(Ad, "diag")
        iterations, _, _ = wpl.cg(Ad, bd, xd, tol=rtol, maxiter=maxiter, M=M, check_every=check_every)
        x = xd.numpy()
    residual = float(np.linalg.norm(b - A @ x) / bnorm)
    return CgResult(x, int(iterations), residual, bool(np.isfinite(residual) and residual <= 10 * rtol))
