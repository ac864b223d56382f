"""Multidimensional scaling of dissimilarity matrices: classical, SMACOF, FastMap, Nyström, landmark.

Data: dissimilarities ``D (n, n)`` (geodesic distances between mesh vertices
for the canonical-form methods; symmetric, zero diagonal) and embeddings
``X (n, k)`` (k = 3 for canonical forms).

* :func:`classical_scaling` -- Torgerson-Gower scaling (Elad & Kimmel's classic MDS).
* :func:`smacof` -- stress majorisation, metric and non-metric (Kruskal), on
  the Guttman-transform kernel of :mod:`canonforms.kernels.smacof`.
* :func:`fastmap`, :func:`nystrom_mds`, :func:`landmark_mds` -- MDS from a
  few distance rows (:mod:`canonforms.canon.landmark_mds`, re-exported).

Options are keyword-only and follow scikit-learn's ``smacof`` where the two
overlap (``n_components``, ``metric``, ``init``, ``max_iter``,
``random_state``); :class:`SmacofResult` holds the fitted state in trailing-
underscore attributes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse.linalg

from .landmark_mds import _check_n_components, _fix_signs, fastmap, landmark_mds, nystrom_mds
from .tolerances import TOL, Tolerances

__all__ = [
    "MdsTuning",
    "SmacofResult",
    "classical_scaling",
    "smacof",
    "fastmap",
    "nystrom_mds",
    "landmark_mds",
]

# below this size a dense eigh is as fast as ARPACK and has no convergence caveats
_EIGH_MAX_N = 500
# side of the tiles in which large matrices are checked and streamed
_CHECK_TILE = 2048


# ----------------------------------------------------------------------------- validation


def _as_dissimilarities(D, *, tol: Tolerances, name: str = "dissimilarities D") -> np.ndarray:
    """Check a symmetric, finite, non-negative ``(n, n)`` matrix with a zero diagonal."""
    arr = np.asarray(D)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be a square (n, n) matrix, got shape {arr.shape}")
    if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
        raise ValueError(f"{name} must be real, got dtype {arr.dtype}")
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    n = arr.shape[0]
    if n < 2:
        raise ValueError(f"{name} needs at least 2 points, got n = {n}")
    # checked tile by tile: no (n, n) temporaries (a memory-mapped D stays on disk)
    finite, lo, hi, asym = True, np.inf, 0.0, 0.0
    t = _CHECK_TILE
    for i in range(0, n, t):
        for j in range(i, n, t):
            a = np.asarray(arr[i:i + t, j:j + t])
            finite = finite and bool(np.isfinite(a).all())
            if not finite:
                break
            lo, hi = min(lo, float(a.min())), max(hi, float(a.max()))
            asym = max(asym, float(np.abs(a - np.asarray(arr[j:j + t, i:i + t]).T).max()))
        if not finite:
            break
    if not finite:
        raise ValueError(
            f"{name} contains NaN/inf (disconnected mesh? use canonforms.canon.geodesics.finite_distances)"
        )
    if lo < 0:
        raise ValueError(f"{name} must be non-negative, got min {lo:.3g}")
    scale = hi or 1.0
    if asym > tol.symmetric_rel * scale:
        raise ValueError(
            f"{name} must be symmetric: max |D - D.T| = {asym:.3g} (relative {asym / scale:.2g});"
            " symmetrise heat-method distances first, e.g. (D + D.T) / 2"
        )
    diag = float(np.abs(np.diagonal(arr)).max())
    if diag > tol.symmetric_rel * scale:
        raise ValueError(f"{name} must have a zero diagonal, got max |D_ii| = {diag:.3g}")
    return arr


# ----------------------------------------------------------------------------- classical scaling


def _top_eigh(apply_or_matrix, n, k, dtype):
    """The ``k`` algebraically largest eigenpairs of a symmetric operator, descending."""
    if n <= _EIGH_MAX_N or k >= n - 1:
        M = apply_or_matrix if isinstance(apply_or_matrix, np.ndarray) else apply_or_matrix(np.eye(n))
        w, V = np.linalg.eigh(M)
        return w[::-1][:k], V[:, ::-1][:, :k]
    if isinstance(apply_or_matrix, np.ndarray):
        op = apply_or_matrix
    else:
        op = scipy.sparse.linalg.LinearOperator((n, n), matvec=apply_or_matrix, matmat=apply_or_matrix,
                                                dtype=dtype)
    # a fixed start vector makes ARPACK deterministic
    v0 = np.random.default_rng(0).standard_normal(n)
    w, V = scipy.sparse.linalg.eigsh(op, k=k, which="LA", v0=v0)
    order = np.argsort(w)[::-1]
    return w[order], V[:, order]


@dataclass(frozen=True)
class MdsTuning:
    """How the MDS solvers use a device; passed as ``tuning=``, hashable (part of cache keys).

    Attributes
    ----------
    subspace_on_cuda : bool
        ``solver="auto"`` of :func:`classical_scaling` (and the ``classic_mds``
        row) runs the device subspace solver on CUDA, with the distance
        matrix left on the device (OpenCL devices always do). Off: scipy
        eigsh on the host.
    smacof : canonforms.kernels.smacof.SmacofTuning, optional
        The Guttman pass's tuning (None: its defaults).
    """

    subspace_on_cuda: bool = True
    smacof: object = None

    def subspace_for(self, dev) -> bool:
        """Whether ``solver="auto"`` picks the device subspace solver on the resolved ``dev``."""
        return dev.is_opencl or (dev.is_cuda and self.subspace_on_cuda)


def classical_scaling(D, n_components: int = 3, *, squared: bool = False, device=None, solver: str = "auto",
                      max_iter: int = 500, tol: Tolerances = TOL, tuning: MdsTuning | None = None):
    """Classical (Torgerson-Gower) scaling of a dissimilarity matrix.

    Parameters
    ----------
    D : (n, n) float array or warp.array2d of float32
        Symmetric dissimilarities with a zero diagonal (squared ones if
        ``squared``).  A ``warp.array`` (e.g. from
        ``geodesic_distances(..., dtype=np.float32, out="warp")``) stays on
        its device and is not modified.
    n_components : int
        Embedding dimension ``k``.
    squared : bool
        Whether ``D`` already holds squared dissimilarities.
    device : None or str
        Where the device solver runs (see
        :func:`canonforms.kernels.resolve_device`); None follows ``D``.
    solver : {"auto", "subspace", "eigsh"}
        ``"eigsh"``: the host path (dense ``eigh`` for n <= 500, else scipy
        ``eigsh``).  ``"subspace"``: block subspace iteration with ``D2``
        resident on ``device`` (any device, the Warp CPU included).
        ``"auto"``: ``"subspace"`` when ``device`` (or the device of a
        ``warp.array`` ``D``) is an OpenCL device, or CUDA with
        ``tuning.subspace_on_cuda``, else ``"eigsh"``; ``device=None`` with a
        numpy ``D`` is always the host path.
    max_iter : int
        Subspace solver only: largest number of iterations (one pass over
        ``D2`` each) before :class:`RuntimeError` is raised.
    tol : Tolerances
        ``tol.subspace_rtol`` is the subspace solver's residual tolerance.
    tuning : MdsTuning, optional

    Returns
    -------
    X : (n, k) float64
        ``V_k Lambda_k^(1/2)`` for the ``k`` largest eigenpairs of
        ``B = -1/2 J D2 J`` (``J = I - 11^T / n``).  Columns with a
        non-positive eigenvalue (a matrix far from Euclidean) are zero.

    Raises
    ------
    ValueError
        ``D`` is not a valid dissimilarity matrix, or an unknown ``solver``.
    RuntimeError
        The subspace solver did not reach its tolerance within ``max_iter``.

    Notes
    -----
    Host path: ``scipy.sparse.linalg.eigsh`` (which="LA") on the operator
    ``v -> J D2 J v`` for ``n > 500``, a dense ``numpy.linalg.eigh`` below.
    The paper writes four eigenpairs and drops the first; the three largest
    positive ones of the double-centred matrix are the same subspace.  Signs
    are fixed so that each column's largest-magnitude entry is positive.  A
    float32 ``D`` is squared and multiplied in float32 (half the memory,
    about 1e-6 relative).

    Subspace path (:func:`_subspace_top`): ``D`` is uploaded once as float32
    (a float32 ``warp.array`` is used as it is), squared on the device
    (:class:`canonforms.kernels.dense.DeviceMatrix`), and only ``(n, p)``
    blocks cross to the host: each iteration applies ``B`` to a block of
    ``p = k + 5`` orthonormal vectors (``J`` on the host in float64, one
    device pass ``D2 @ (J V)`` in compensated float32), then Rayleigh-Ritz on
    the ``p x p`` projection and a float64 QR on the host.  It stops when
    every wanted Ritz pair has ``||B v - theta v|| <= tol.subspace_rtol *
    |theta_1|`` (1e-6, about the float32 rounding of ``D2`` itself), which
    bounds each eigenvalue's error by that amount and each eigenvector's
    (or, for close eigenvalues, the subspace's) angle by it divided by the
    gap to the rest of the spectrum.  The result equals the host path to
    that tolerance (tests/test_dense.py).  A warp ``D`` is checked on the
    device for NaN/inf, negative entries and a non-zero diagonal; its
    symmetry is the caller's to ensure (``geodesic_distances`` symmetrises).
    """
    if solver not in ("auto", "subspace", "eigsh"):
        raise ValueError(f"solver must be 'auto', 'subspace' or 'eigsh', got {solver!r}")
    is_warp = _is_warp_array(D)
    if _is_device_tiles(D):
        if solver == "eigsh":
            D = D.to_numpy(np.float32)  # asked for the host path: a float32 host copy
        else:
            return _classical_scaling_device(D, n_components, squared=squared, device=device,
                                             max_iter=max_iter, tol=tol)
    if solver == "auto":
        solver = "eigsh"
        if device is not None or is_warp:
            from ..kernels.device import resolve_device

            dev = resolve_device(device, like=D)
            if (MdsTuning() if tuning is None else tuning).subspace_for(dev):
                solver = "subspace"
    if solver == "subspace":
        return _classical_scaling_device(D, n_components, squared=squared, device=device,
                                         max_iter=max_iter, tol=tol)
    if is_warp:
        D = D.numpy()
    on_disk = isinstance(D, np.memmap)
    D = _as_dissimilarities(D, tol=tol)
    n = D.shape[0]
    k = _check_n_components(n_components, n)
    dtype = D.dtype
    if on_disk and n > _EIGH_MAX_N:
        # disk-backed: apply J D2 J row block by row block, squaring each block as it is read
        return _fix_signs(_streamed_scaling(D, k, squared))
    D2 = D if squared else D * D  # (n, n), a copy either way below
    if squared:
        D2 = D2.copy()
    row_mean = D2.mean(axis=1, dtype=np.float64)
    total_mean = float(row_mean.mean())

    def apply(v):
        # J D2 J v = D2 c - 1 (mean of D2 c) with c = v - mean(v): D2 is never double-centred in place
        v = np.asarray(v, dtype=np.float64)
        c = v - v.mean(axis=0)
        y = (D2 @ c.astype(dtype, copy=False)).astype(np.float64)
        return -0.5 * (y - y.mean(axis=0))

    if n <= _EIGH_MAX_N:
        B = -0.5 * (D2 - row_mean[:, None] - row_mean[None, :] + total_mean)
        w, V = _top_eigh(B.astype(np.float64), n, k, np.float64)
    else:
        w, V = _top_eigh(apply, n, k, np.float64)
    X = V * np.sqrt(np.clip(w, 0.0, None))[None, :]
    return _fix_signs(X)


def _streamed_scaling(D: np.memmap, k: int, squared: bool) -> np.ndarray:
    """Classical scaling of a memory-mapped ``D``: eigsh on ``v -> J D2 J v`` streamed in row blocks.

    Only a block of rows (about 256 MiB) is in memory at a time; every
    operator application reads ``D`` once from the page cache or the disk.
    """
    n = D.shape[0]
    rows = max(1, (256 * 2 ** 20) // (8 * n))

    def apply(v):
        v = np.asarray(v, dtype=np.float64)
        c = v - v.mean(axis=0)
        y = np.empty((n,) + c.shape[1:])
        for i in range(0, n, rows):
            blk = np.asarray(D[i:i + rows], dtype=np.float64)
            if not squared:
                blk = blk * blk
            y[i:i + rows] = blk @ c
        return -0.5 * (y - y.mean(axis=0))

    w, V = _top_eigh(apply, n, k, np.float64)
    return V * np.sqrt(np.clip(w, 0.0, None))[None, :]


def _is_device_tiles(D) -> bool:
    """Whether ``D`` is a :class:`canonforms.kernels.tiles.DeviceDistances` (only looked up if imported)."""
    import sys

    mod = sys.modules.get("canonforms.kernels.tiles")
    return mod is not None and isinstance(D, mod.DeviceDistances)


class _SquaredTiles:
    """``D * D`` of device tiles as a matmul-able operator (entries squared as they are read)."""

    def __init__(self, D, squared: bool):
        self.D, self.squared, self.shape = D, squared, D.shape

    def matmul(self, X):
        return self.D.matmul(X, squared=not self.squared)


def _is_warp_array(D) -> bool:
    # only look if Warp is already imported: a numpy caller must not pay for importing it
    import sys

    wp = sys.modules.get("warp")
    return wp is not None and isinstance(D, wp.array)


#: extra vectors in the subspace block beyond the k wanted (faster convergence, safety against
#: large negative eigenvalues of non-Euclidean B taking slots)
_SUBSPACE_EXTRA = 5


def _classical_scaling_device(D, n_components, *, squared, device, max_iter, tol):
    """Classical scaling with ``D2`` resident on a device: see :func:`classical_scaling`."""
    from ..kernels.dense import DeviceMatrix

    if _is_device_tiles(D):
        if device is not None:
            from ..kernels.device import resolve_device

            if resolve_device(device).name != D.device.name:
                raise ValueError(f"D's tiles live on {D.device.name}, device is {resolve_device(device).name}")
        return _tiles_scaling(D, n_components, squared=squared, max_iter=max_iter, tol=tol)
    if _is_warp_array(D):
        M = DeviceMatrix(D, device=device)
        if M.shape[0] != M.shape[1]:
            raise ValueError(f"dissimilarities D must be a square (n, n) matrix, got shape {M.shape}")
    else:
        M = DeviceMatrix(_as_dissimilarities(D, tol=tol), device=device)
    n = M.shape[0]
    if n < 2:
        raise ValueError(f"dissimilarities D needs at least 2 points, got n = {n}")
    k = _check_n_components(n_components, n)
    if not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    if not squared:
        # square on the device (in place only when the buffer is ours), checking the entries on the way
        M2, n_bad, diag = M.square_()
    elif not M.owned:
        # a caller's squared warp matrix: the squaring pass into a scratch copy only checks its entries
        _, n_bad, diag = M.square_(in_place=False)
        M2, diag = M, float(np.sqrt(diag))
    else:
        M2, n_bad, diag = M, 0, 0.0  # a host array: _as_dissimilarities checked it
    if n_bad:
        raise ValueError(f"dissimilarities D has {n_bad} NaN/inf/negative entries"
                         " (disconnected mesh? use canonforms.canon.geodesics.finite_distances)")
    # the RMS dissimilarity (<= max D, so this diagonal test is no looser than the host one)
    rms = float(np.sqrt(max(M2.matmul(np.ones(n)).sum() / n / n, 0.0)))
    if diag > tol.symmetric_rel * rms:
        raise ValueError(f"dissimilarities D must have a zero diagonal, got max |D_ii| = {diag:.3g}"
                         f" (RMS dissimilarity {rms:.3g})")

    return _scaling_from_squared(M2, n, k, max_iter=max_iter, tol=tol)


def _tiles_scaling(D, n_components, *, squared, max_iter, tol):
    """Classical scaling of device tiles read in place: ``B v = -1/2 J (D * D) J v`` a tile at a time.

    The tiles are checked on the device (NaN/inf/negative entries, the
    diagonal); ``D * D`` is never stored: each product squares the float32
    entries as it reads them, the same values the squared copy of the
    one-matrix path holds, so the result equals that path's.
    """
    n = D.n
    if n < 2:
        raise ValueError(f"dissimilarities D needs at least 2 points, got n = {n}")
    k = _check_n_components(n_components, n)
    if not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    n_bad, diag = D.check()
    if n_bad:
        raise ValueError(f"dissimilarities D has {n_bad} NaN/inf/negative entries"
                         " (disconnected mesh? use canonforms.canon.geodesics.finite_distances)")
    M2 = _SquaredTiles(D, squared)
    if squared:
        diag = float(np.sqrt(diag))
    rms = float(np.sqrt(max(M2.matmul(np.ones(n)).sum() / n / n, 0.0)))
    if diag > tol.symmetric_rel * rms:
        raise ValueError(f"dissimilarities D must have a zero diagonal, got max |D_ii| = {diag:.3g}"
                         f" (RMS dissimilarity {rms:.3g})")
    return _scaling_from_squared(M2, n, k, max_iter=max_iter, tol=tol)


def _scaling_from_squared(M2, n, k, *, max_iter, tol):
    """Top ``k`` pairs of ``B = -1/2 J M2 J`` (``M2.matmul`` the device product), scaled and sign-fixed."""

    def apply(V):
        C = V - V.mean(axis=0)
        Y = M2.matmul(C)
        return -0.5 * (Y - Y.mean(axis=0))

    p = min(n, k + _SUBSPACE_EXTRA)
    if p >= n - 1:
        # tiny problem: the block would be the whole space; form B from n products
        B = apply(np.eye(n))
        w, V = np.linalg.eigh(0.5 * (B + B.T))
        w, V = w[::-1][:k], V[:, ::-1][:, :k]
    else:
        w, V, _ = _subspace_top(apply, n, k, p, rtol=tol.subspace_rtol, max_iter=int(max_iter))
    X = V * np.sqrt(np.clip(w, 0.0, None))[None, :]
    return _fix_signs(X)


def _subspace_top(apply, n, k, p, *, rtol, max_iter, seed=0):
    """The ``k`` algebraically largest eigenpairs of a symmetric operator by block subspace iteration.

    Parameters
    ----------
    apply : callable
        ``apply(V (n, p) float64) -> (n, p) float64``, the operator applied to a block.
    n, k, p : int
        Order, wanted pairs, block size (``k < p < n``).
    rtol : float
        Stop when every wanted Ritz pair has ``||A v - theta v|| <= rtol * max |theta|``.
    max_iter : int
    seed : int
        Seeds the (fixed, hence deterministic) random start block.

    Returns
    -------
    w : (k,) float64, descending
    V : (n, k) float64, orthonormal columns
    n_iter : int
        Operator applications made.

    Raises
    ------
    RuntimeError
        Not converged within ``max_iter``: the largest relative residual is reported.
    """
    V = np.random.default_rng(seed).standard_normal((n, p))
    V, _ = np.linalg.qr(V)
    worst = np.inf
    for it in range(1, max_iter + 1):
        W = apply(V)  # (n, p), one pass over the device matrix
        H = V.T @ W
        theta, S = np.linalg.eigh(0.5 * (H + H.T))
        order = np.argsort(theta)[::-1]
        theta, S = theta[order], S[:, order]
        Vr = V @ S
        Wr = W @ S
        res = np.linalg.norm(Wr[:, :k] - Vr[:, :k] * theta[None, :k], axis=0)
        ref = float(np.abs(theta).max())
        worst = float(res.max() / ref) if ref > 0 else 0.0
        if worst <= rtol:
            return theta[:k], Vr[:, :k], it
        # next block: the Ritz-rotated product, re-orthonormalised in float64
        V, _ = np.linalg.qr(Wr)
    raise RuntimeError(
        f"classical scaling (subspace iteration) did not converge in {max_iter} iterations:"
        f" largest relative Ritz residual {worst:.3g} > {rtol:.3g}; raise max_iter or use solver='eigsh'"
    )


# ----------------------------------------------------------------------------- SMACOF


@dataclass(frozen=True)
class SmacofResult:
    """Fitted state of a SMACOF run.

    Attributes
    ----------
    embedding_ : (n, n_components) float64
        The final configuration.
    stress_ : float
        Raw stress ``sum_{i<j} w_ij (dhat_ij - d_ij(X))^2`` of ``embedding_``
        (``dhat = D`` in metric MDS; the normalised disparities in non-metric MDS).
    stress1_ : float
        Kruskal's normalised Stress-1, ``sqrt(stress_ / sum_{i<j} w_ij d_ij(X)^2)``
        (scikit-learn's ``normalized_stress=True``).
    n_iter_ : int
        Guttman updates applied to reach ``embedding_``.
    history_ : (n_iter_ + 1, 2) float64
        Raw stress and Stress-1 of every iterate ``X_0 .. X_{n_iter_}``.
    converged_ : bool
        Whether the stopping rule fired before ``max_iter``.
    """

    embedding_: np.ndarray
    stress_: float
    stress1_: float
    n_iter_: int
    history_: np.ndarray
    converged_: bool


def _initial_configuration(D, init, n, n_components, random_state, tol, device=None, tuning=None):
    if init is None:
        # scikit-learn's random start: uniform in the unit cube
        rs = random_state if isinstance(random_state, np.random.RandomState) else np.random.RandomState(random_state)
        return rs.uniform(size=n * n_components).reshape(n, n_components)
    if isinstance(init, str):
        if init != "classical":
            raise ValueError(f"init must be None, 'classical' or an (n, k) array, got {init!r}")
        # on a GPU the classical start runs there too (D is uploaded for the Guttman passes anyway);
        # on host devices it stays the host eigsh path
        from ..kernels.device import resolve_device

        on_gpu = device is not None and not resolve_device(device).is_cpu
        if _is_device_tiles(D):
            return classical_scaling(D, n_components, tol=tol, tuning=tuning)
        return classical_scaling(D, n_components, device=device if on_gpu else None, tol=tol, tuning=tuning)
    X0 = np.asarray(init, dtype=np.float64)
    if X0.ndim != 2 or X0.shape[0] != n:
        raise ValueError(f"init must be ({n}, n_components), got shape {X0.shape}")
    if not np.all(np.isfinite(X0)):
        raise ValueError("init contains NaN/inf")
    return X0.copy()


def _pad3(X):
    # the kernel works in 3-D: extra zero columns stay zero under the Guttman transform
    if X.shape[1] == 3:
        return X
    return np.hstack([X, np.zeros((X.shape[0], 3 - X.shape[1]))])


def smacof(D, *, n_components: int = 3, metric: bool = True, init=None, weights=None,
           max_iter: int = 100, rtol: float = 1e-3, random_state=None, device=None,
           check_every: int | None = None, tol: Tolerances = TOL, tuning: MdsTuning | None = None) -> SmacofResult:
    """Stress majorisation (SMACOF) of a dissimilarity matrix, metric or non-metric.

    Parameters
    ----------
    D : (n, n) float array or DeviceDistances
        Symmetric non-negative dissimilarities, zero diagonal.  Device row
        tiles (:class:`canonforms.kernels.tiles.DeviceDistances`, e.g.
        ``GeodesicSolver.all_pairs(dtype=numpy.float32, out="device")``) are
        read in place on their device (unit weights; their symmetry is the
        caller's, as ``all_pairs`` symmetrises); the classical start then
        runs on the tiles too.
    n_components : int
        1, 2 or 3 (the kernel embeds in 3-D; lower dimensions are padded with
        zero columns, which the Guttman transform keeps at zero).  Overridden
        by the column count of an ``init`` array.
    metric : bool
        Metric (least-squares) MDS, or Kruskal's non-metric MDS.
    init : None, "classical" or (n, n_components) array
        None: uniform random in the unit cube (scikit-learn's start, drawn
        from ``random_state``); "classical": :func:`classical_scaling` (its
        device subspace solver when ``device`` is a GPU, else the host path).
    weights : (n, n) float array, optional
        Symmetric non-negative weights (metric MDS only); None for unit weights.
    max_iter : int
        Largest number of Guttman updates.
    rtol : float
        Pickup's (TOSCA's) rule: stop at the first iterate ``k`` with
        ``s(k-1) / s(k) - 1 < rtol``, where ``s`` is the raw stress (metric)
        or Stress-1 (non-metric).  ``rtol = 0`` runs until the stress stops
        decreasing or ``max_iter``.
    random_state : None, int or numpy.random.RandomState
        Seeds the random start.
    device : None or str
        Where the Guttman transform runs (see :func:`canonforms.kernels.resolve_device`).
    check_every : int, optional
        Passes between host reads of the on-device stopping flag (default 1
        on host devices, 10 on GPUs; it changes no result).
    tol : Tolerances
    tuning : MdsTuning, optional
        The classical start's solver choice and the Guttman pass's form
        (defaults: the measured choices).

    Returns
    -------
    SmacofResult

    Notes
    -----
    Each update is ``X <- V+ B(X) X`` with ``b_ij = -w_ij dhat_ij / d_ij(X)``
    (0 where ``d_ij = 0``; scikit-learn substitutes ``d_ij = 1e-5`` instead,
    which matters only for coinciding points), ``V+ B X = B X / n`` for unit
    weights; the kernel streams ``D`` in float32 with compensated sums (see
    :mod:`canonforms.kernels.smacof` for the measured error).

    Non-metric MDS follows scikit-learn >= 1.8 (``_smacof_single``): the
    first update uses the dissimilarities themselves; afterwards the
    disparities are the isotonic regression of the current distances on the
    dissimilarities, normalised so that ``sum_{i<j} dhat^2 = n (n - 1) / 2``.
    It runs in :class:`canonforms.kernels.smacof.NonmetricOperator`: the
    pairs are sorted once (by their float32 dissimilarity, so pairs equal to
    float32 precision count as tied), tied dissimilarities share one
    disparity (scikit-learn's secondary approach), and every update --
    distances in sorted order, pool-adjacent-violators, normalisation,
    Guttman transform, stress and stopping rule -- stays on the device.
    Zero off-diagonal dissimilarities are missing values: they keep
    disparity 0, as in scikit-learn.  The stress recorded for iterate
    ``X_k`` is taken against the disparities fitted *to* ``X_k``;
    scikit-learn reports it against the previous iteration's disparities,
    which is never lower.
    """
    from ..kernels.device import resolve_device
    from ..kernels.smacof import GuttmanOperator, NonmetricOperator

    if _is_device_tiles(D):
        # read in place on its device: entries checked there (in the operator), the diagonal here
        if device is None:
            device = D.device.name
        n_bad, diag = D.check()
        if n_bad:
            raise ValueError(f"dissimilarities D has {n_bad} NaN/inf/negative entries"
                             " (disconnected mesh? use canonforms.canon.geodesics.finite_distances)")
        if diag > 0:
            # the host check's tolerance, against the RMS dissimilarity (one pass over the tiles)
            rms = float(np.sqrt(max(D.matmul(np.ones(D.n), squared=True).sum() / D.n / D.n, 0.0)))
            if diag > tol.symmetric_rel * rms:
                raise ValueError(f"dissimilarities D must have a zero diagonal, got max |D_ii| = {diag:.3g}"
                                 f" (RMS dissimilarity {rms:.3g})")
    else:
        D = _as_dissimilarities(D, tol=tol)
    n = D.shape[0]
    if not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
        raise ValueError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    if not np.isfinite(rtol):
        raise ValueError(f"rtol must be finite, got {rtol}")
    X0 = None
    if init is not None and not isinstance(init, str):
        X0 = _initial_configuration(D, init, n, None, random_state, tol)
        n_components = X0.shape[1]
    k = _check_n_components(n_components, n)
    if k > 3:
        raise ValueError(f"smacof embeds in at most 3 dimensions, got n_components = {k}")
    if X0 is None:
        X0 = _initial_configuration(D, init, n, k, random_state, tol, device, tuning)
    if weights is not None and not metric:
        raise ValueError("weights are supported for metric MDS only")
    dev = resolve_device(device)
    if check_every is None:
        check_every = 1 if dev.is_cpu else 10

    st = None if tuning is None else tuning.smacof
    if metric:
        op = GuttmanOperator(D, weights=weights, device=dev, max_iter=int(max_iter), tuning=st)
    else:
        op = NonmetricOperator(D, device=dev, max_iter=int(max_iter), tuning=st)
    X, hist, n_iter = op.run(_pad3(X0), max_iter=int(max_iter), rtol=float(rtol), check_every=int(check_every))
    raw = hist[:, 0]
    ss = hist[:, 1]
    s1 = np.sqrt(np.divide(raw, ss, out=np.zeros_like(raw), where=ss > 0))
    history = np.column_stack([raw, s1])
    crit = raw if metric else s1
    converged = n_iter < max_iter or (
        n_iter >= 1 and (crit[-1] <= 0 or crit[-2] / crit[-1] - 1 < rtol)
    )
    return SmacofResult(
        embedding_=X[:, :k].copy(),
        stress_=float(raw[-1]),
        stress1_=float(s1[-1]),
        n_iter_=int(n_iter),
        history_=history,
        converged_=bool(converged),
    )
