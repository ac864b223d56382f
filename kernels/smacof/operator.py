"""Metric SMACOF resident on a device: :class:`GuttmanOperator`, the shared iteration loop.

SMACOF (de Leeuw 1977; Borg & Groenen, "Modern Multidimensional Scaling",
2nd ed., Springer 2005, ch. 8) minimises the raw stress
``sum_{i<j} w_ij (delta_ij - d_ij(X))^2`` by iterating the Guttman transform
``X <- V+ B(X) X``, which never increases the stress. The operator uploads
``D`` (and ``W``, ``V+``) once and runs the passes of :mod:`.passes` through a
:class:`~.backend.SmacofBackend`; the host reads the stopping state only every
``check_every`` passes. Kernels do not allocate or validate; the operators do.
"""

from __future__ import annotations

import numpy as np

from ..device import resolve_device
from .backend import backend_for
from .tuning import SmacofTuning

__all__ = ["GuttmanOperator", "guttman_step", "run_passes", "check_square", "check_config", "check_tuning"]


def check_tuning(tuning) -> SmacofTuning:
    """``tuning``, or the default :class:`SmacofTuning` for None; ValueError for anything else."""
    if tuning is None:
        return SmacofTuning()
    if not isinstance(tuning, SmacofTuning):
        raise ValueError(f"tuning must be a SmacofTuning, got {type(tuning).__name__}")
    return tuning


def check_square(name, A, n=None):
    A = np.asarray(A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"{name} must be a square (n, n) matrix, got shape {A.shape}")
    if n is not None and A.shape[0] != n:
        raise ValueError(f"{name} must be ({n}, {n}), got shape {A.shape}")
    if A.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be real, got dtype {A.dtype}")
    A32 = np.ascontiguousarray(A, dtype=np.float32)
    if not np.all(np.isfinite(A32)):
        raise ValueError(f"{name} contains NaN/inf (or values beyond float32 range)")
    return A32


def check_config(X, n):
    X = np.asarray(X)
    if X.ndim != 2 or X.shape != (n, 3):
        raise ValueError(f"configuration X must be ({n}, 3), got shape {X.shape}")
    X32 = np.ascontiguousarray(X, dtype=np.float32)
    if not np.all(np.isfinite(X32)):
        raise ValueError("configuration X contains NaN/inf")
    return X32


class GuttmanOperator:
    """A dense SMACOF problem resident on a device: precompute once, iterate many times.

    Parameters
    ----------
    D : (n, n) array_like or DeviceDistances
        Symmetric dissimilarities (copied to the device as float32), or the
        row tiles of :class:`canonforms.kernels.tiles.DeviceDistances` on a
        Warp device, read in place (checked there for NaN/inf/negative
        entries; unit weights).
    weights : (n, n) array_like, optional
        Symmetric non-negative weights; None means unit weights.
    device : None or str
        ``"cpu"`` / ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``.
    max_iter : int
        Largest number of Guttman updates a :meth:`run` may take (sizes the
        on-device stress history).
    tuning : SmacofTuning, optional
        Compile-time form of the CUDA pass (default :class:`SmacofTuning()`).

    Notes
    -----
    With weights, the Guttman transform needs ``V+``, the Moore-Penrose
    inverse of the weight Laplacian ``V = diag(W 1) - W``.  It is computed
    here once, on the host in float64 (``numpy.linalg.pinv`` with
    ``hermitian=True``: O(n^3) time, an n x n float32 copy on the device), and
    each update is then two streaming passes, ``Y = B(X) X`` and ``X = V+ Y``.
    """

    def __init__(self, D, *, weights=None, device=None, max_iter: int = 300, tuning: SmacofTuning | None = None):
        from ..tiles import DeviceDistances

        tiles = isinstance(D, DeviceDistances)
        if tiles:
            self.device = resolve_device(device) if device is not None else D.device
            if self.device.name != D.device.name:
                raise ValueError(f"D's tiles live on {D.device.name}, device is {self.device.name}")
            if weights is not None:
                raise ValueError("weights need a dense (n, n) D; device tiles run unit weights only")
            n_bad, _ = D.check()
            if n_bad:
                raise ValueError(f"dissimilarities D has {n_bad} NaN/inf/negative entries")
            D32 = None
            n = D.n
        else:
            self.device = resolve_device(device, like=D)
            D32 = check_square("dissimilarities D", D)
            n = D32.shape[0]
        self.n = n
        if n < 2:
            raise ValueError(f"SMACOF needs at least 2 points, got n = {n}")
        if max_iter < 0:
            raise ValueError(f"max_iter must be >= 0, got {max_iter}")
        self.max_iter = int(max_iter)
        self.tuning = check_tuning(tuning)
        self._impl = backend_for(self.device, n, self.tuning)
        self._impl.scratch(self.max_iter + 2)
        # device tiles are read in place (one Guttman launch a tile), a host matrix is uploaded once
        self._D = D if tiles else self._impl.matrix(D32)
        self._W = self._Vp = None
        if weights is not None:
            W32 = check_square("weights", weights, n)
            if np.any(W32 < 0):
                raise ValueError("weights must be non-negative")
            W64 = np.asarray(weights, dtype=np.float64)
            V = -W64.copy()
            np.fill_diagonal(V, 0.0)
            np.fill_diagonal(V, -V.sum(axis=1))
            Vp = np.linalg.pinv(V, hermitian=True)
            self._W = self._impl.matrix(W32)
            self._Vp = self._impl.matrix(np.ascontiguousarray(Vp, dtype=np.float32))
        self._bufs = [self._impl.config(), self._impl.config()]
        self._Y = self._impl.config() if weights is not None else None
        self._pairs = None

    @property
    def weighted(self) -> bool:
        return self._W is not None

    def _pass(self, src, dst, it, max_iter, rtol):
        im = self._impl
        if self._W is None:
            im.step(self._D, None, src, 1.0 / self.n, dst)
        else:
            im.step(self._D, self._W, src, 1.0, self._Y)
            im.matvec(self._Vp, self._Y, dst)
        im.reduce(it, max_iter, rtol)

    def step(self, X):
        """One Guttman update of ``X (n, 3)``.

        Returns
        -------
        X_new : (n, 3) float64
        stress : float
            Raw stress ``sum_{i<j} w_ij (delta_ij - d_ij(X))^2`` of the *input* X.
        sum_sq : float
            ``sum_{i<j} w_ij d_ij(X)^2`` of the input (Stress-1 is ``sqrt(stress / sum_sq)``).
        """
        X32 = check_config(X, self.n)
        im = self._impl
        im.reset_state()
        src = im.config(X32)
        dst = im.config()
        # a max_iter beyond 0 keeps the stopping rule from firing on this single pass
        self._pass(src, dst, 0, self.max_iter + 1, 0.0)
        im.sync()
        h = im.read_history(1)[0]
        return im.read_config(dst), float(h[0]), float(h[1])

    def run(self, X0, *, max_iter=None, rtol: float = 1e-3, check_every: int = 10):
        """Iterate Guttman updates from ``X0`` on the device until Pickup's rule stops them.

        Pass ``k`` reads ``X_k``, writes ``X_{k+1}`` and records the stress of
        ``X_k``; the run stops at the first ``k >= 1`` with
        ``stress(k-1) / stress(k) - 1 < rtol`` (or ``stress(k) = 0``) or at
        ``k = max_iter``, and returns ``X_k``: ``max_iter`` updates cost
        ``max_iter + 1`` passes, the last one only measuring the stress.

        Returns
        -------
        X : (n, 3) float64
        history : (k + 1, 2) float64
            Per iterate ``X_0 .. X_k``: raw stress and ``sum_{i<j} w_ij d_ij^2``.
        n_iter : int
            ``k``, the number of updates applied.
        """
        return run_passes(self, X0, max_iter, rtol, check_every, self._impl.reset_state)


def run_passes(op, X0, max_iter, rtol, check_every, reset):
    """The device-resident iteration loop shared by the metric and non-metric operators.

    ``op`` provides ``n``, ``max_iter``, ``_impl``, ``_bufs`` (two configuration
    buffers) and ``_pass(src, dst, k, max_iter, rtol)``; the host reads the
    stopping state only every ``check_every`` passes.
    """
    max_iter = op.max_iter if max_iter is None else int(max_iter)
    if not 0 <= max_iter <= op.max_iter:
        raise ValueError(f"max_iter must be in [0, {op.max_iter}], got {max_iter}")
    if check_every < 1:
        raise ValueError(f"check_every must be >= 1, got {check_every}")
    X32 = check_config(X0, op.n)
    im = op._impl
    reset()
    op._bufs[0] = im.config(X32)
    k = 0
    state = -1
    while state < 0:
        for _ in range(check_every):
            if k > max_iter:
                break
            op._pass(op._bufs[k % 2], op._bufs[(k + 1) % 2], k, max_iter, rtol)
            k += 1
        state = im.read_state()
    hist = im.read_history(state + 1)
    return im.read_config(op._bufs[state % 2]), hist, state


def guttman_step(D, X, *, weights=None, device=None):
    """One Guttman update ``X <- V+ B(X) X`` and the stress of ``X``, on ``device``.

    Parameters
    ----------
    D : (n, n) array_like
        Symmetric dissimilarities.
    X : (n, 3) array_like
        Current configuration.
    weights : (n, n) array_like, optional
        Symmetric non-negative weights (unit weights if None).
    device : None or str

    Returns
    -------
    X_new : (n, 3) float64
    stress : float
        Raw stress of the input ``X`` (``sum_{i<j}``).
    sum_sq : float
        ``sum_{i<j} w_ij d_ij(X)^2`` of the input.
    """
    return GuttmanOperator(D, weights=weights, device=device, max_iter=1).step(X)
