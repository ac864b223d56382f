"""Non-metric SMACOF resident on a device: the sorted pairs, the operator, isotonic regression.

Kruskal's non-metric MDS (Kruskal 1964; Borg & Groenen 2005, ch. 9)
alternates an isotonic regression of the current distances on the
dissimilarity order (the disparities ``dhat``, normalised so that
``sum_{i<j} dhat^2 = n (n - 1) / 2``) with a Guttman transform against
``dhat``; the stopping rule is applied to Stress-1. The kernels are in
:mod:`.nonmetric_kernels`; the device work goes through a
:class:`~.backend.SmacofBackend`.
"""

from __future__ import annotations

import functools
import types

import numpy as np

from ..device import resolve_device
from .backend import backend_for
from .operator import check_config, check_square, check_tuning, run_passes
from .tuning import SmacofTuning

__all__ = ["SortedPairs", "NonmetricOperator", "isotonic_regression"]


#: the largest n whose pairs fit the 32-bit packing (i << 16 | j) and int32 pair indices
MAX_PAIRS_N = 65536


def _host_rows(D):
    """``(i, row i as float32)`` for ``i < n - 1``: from a host matrix, or from device tiles one
    tile copied to the host at a time (never the whole matrix)."""
    from ..tiles import DeviceDistances

    n = D.shape[0]
    if isinstance(D, DeviceDistances):
        for a, t in zip(D.row_starts[:-1], D.tiles):
            H = t.numpy()
            for r in range(H.shape[0]):
                if a + r < n - 1:
                    yield int(a + r), H[r]
        return
    for i in range(n - 1):
        yield i, D[i]


class SortedPairs:
    """The upper-triangle pairs of a dissimilarity matrix sorted once by dissimilarity (host arrays).

    Built with compact dtypes: each pair is packed into one ``uint64`` key
    (the float32 bit pattern of the dissimilarity above ``i << 16 | j``;
    non-negative floats order like their bit patterns) and the keys are
    sorted in place with ``numpy.sort``: no ``int64`` index arrays, no
    ``argsort`` and no gather.  Ties in the *float32* dissimilarity form
    one group (pairs whose float64 values agree to float32 precision, 6e-8
    relative, count as tied).

    Attributes
    ----------
    n : int
    ij : (m, ) uint32
        ``i << 16 | j`` (``i < j``) of every pair, sorted by dissimilarity
        (ties by ``(i, j)``); the zero dissimilarities (missing values) come first.
    starts : (G + 1, ) int32 or None
        Group ``g`` holds ``ij[starts[g]:starts[g + 1]]``; None when every
        pair is its own group (no ties, no zeros).
    g_first : int
        1 when group 0 holds the zero dissimilarities (their disparity stays 0), else 0.
    group_delta : (G, ) float32
        The dissimilarity of each group.
    """

    def __init__(self, D32):
        n = D32.shape[0]
        if n > MAX_PAIRS_N:
            raise ValueError(
                f"non-metric SMACOF packs a pair into 32 bits (i << 16 | j) and indexes the "
                f"n (n - 1) / 2 pairs with int32: n must be <= {MAX_PAIRS_N:,}, got {n:,}. Alternatives: "
                "simplify the mesh (simplify_to=), metric MDS (ls_mds, classic_mds), or the "
                "landmark methods (accelerated_mds_10/20, fast_mds)")
        m = n * (n - 1) // 2
        key = np.empty(m, np.uint64)
        off = 0
        for i, full in _host_rows(D32):
            # + 0.0 turns -0.0 into +0.0, so that bit patterns order like the values
            row = full[i + 1:] + np.float32(0.0)
            L = row.size
            key[off:off + L] = row.view(np.uint32).astype(np.uint64) << np.uint64(32)
            key[off:off + L] |= np.uint64(i << 16) | np.arange(i + 1, n, dtype=np.uint64)
            off += L
        key.sort()
        self.n = n
        self.n_all_pairs = m
        self.ij = (key & np.uint64(0xFFFFFFFF)).astype(np.uint32)
        bits = (key >> np.uint64(32)).astype(np.uint32)
        del key
        n_zero = int(np.searchsorted(bits, np.uint32(1)))
        if n_zero == m:
            raise ValueError("non-metric SMACOF needs at least one non-zero dissimilarity")
        brk = np.flatnonzero(bits[1:] != bits[:-1]) + 1  # first pair of every group but the first
        if brk.size == m - 1:
            self.starts = None  # no ties and no zeros: one pair a group
            self.g_first = 0
            self.group_delta = bits.view(np.float32)
        else:
            self.starts = np.concatenate([[0], brk, [m]]).astype(np.int32)
            self.g_first = int(n_zero > 0)
            self.group_delta = bits[self.starts[:-1]].view(np.float32)

    @property
    def n_pairs(self) -> int:
        return int(self.ij.size)

    @property
    def n_groups(self) -> int:
        return int(self.group_delta.size)

    def counts(self) -> np.ndarray:
        """``(G,) int64`` pairs per group."""
        if self.starts is None:
            return np.ones(self.n_groups, np.int64)
        return np.diff(self.starts).astype(np.int64)

    def pair_indices(self):
        """``(I, J)``, ``(m,) int64`` each: the pairs in sorted order."""
        return (self.ij >> 16).astype(np.int64), (self.ij & 0xFFFF).astype(np.int64)

    @functools.cached_property
    def fit_weights(self):
        """``(G - g_first,) float64`` pairs per fitted group, or None when every group is one pair
        (the unweighted fit)."""
        c = self.counts()[self.g_first:]
        return None if bool((c == 1).all()) else c.astype(np.float64)

    def normalise(self, gfit: np.ndarray) -> np.ndarray:
        """Scale per-group disparities so that ``sum over pairs of dhat^2 = n (n - 1) / 2`` (scikit-learn)."""
        g = np.asarray(gfit, np.float64)
        gf = g[self.g_first:]
        w = self.fit_weights
        ss = float(np.dot(w, gf * gf)) if w is not None else float(np.dot(gf, gf))
        out = g * np.sqrt(self.n_all_pairs / ss) if ss > 0 else g.copy()
        out[: self.g_first] = 0.0
        return out

    def initial_disparities(self) -> np.ndarray:
        """``(G,) float32``: the normalised dissimilarities (the first update's disparities)."""
        return self.normalise(self.group_delta).astype(np.float32)

    def host_isotonic(self, gsum: np.ndarray) -> np.ndarray:
        """Normalised per-group isotonic fit of the group distance sums, with scipy (the host path)."""
        from scipy.optimize import isotonic_regression as _scipy_iso

        w = self.fit_weights
        y = np.asarray(gsum)[self.g_first:].astype(np.float64)  # a copy: divided in place
        if w is not None:
            np.divide(y, w, out=y)
        fit = np.zeros(self.n_groups)
        fit[self.g_first:] = _scipy_iso(y, weights=w).x
        return self.normalise(fit)


class NonmetricOperator:
    """Kruskal's non-metric SMACOF resident on a device: sort once, then iterate without the host.

    Parameters
    ----------
    D : (n, n) array_like
        Symmetric non-negative dissimilarities, ``n <= 65536`` (only the
        upper triangle is read; zero off-diagonal entries are missing values,
        as in scikit-learn: disparity 0, no constraint).
    device : None or str
    max_iter : int
        Largest number of updates a :meth:`run` may take.
    form : {"pairs", "matrix"}, optional
        ``"pairs"`` (Warp only, the default on Warp devices): the Guttman
        transform runs over the sorted pair list itself -- each pair adds
        ``dhat / d (x_i - x_j)`` to rows ``i`` and ``j`` (float64
        accumulators; atomics on CUDA) -- so no ``n x n`` matrix is kept;
        it gives the matrix form's Stress-1 to float32 rounding.
        ``"matrix"`` (the default on OpenCL, which has no float atomics):
        the disparities are scattered into an ``n x n`` float32 matrix that
        the dense Guttman kernel streams.
    isotonic : {"device", "host", "parallel"}, optional
        Where the pool-adjacent-violators pass runs: a single-thread device
        kernel, scipy on the host after copying the ``G`` group sums there
        and back (a host synchronisation every update), or (Warp devices)
        the chunked merge-tree kernels of :mod:`.pava_parallel`, equal to
        the others to float32 rounding.  Default: on the device for the CPU
        and OpenCL, ``tuning.isotonic_on_cuda`` on CUDA (one GPU thread
        walking ~10^6 groups is latency-bound).
    pairs : SortedPairs, optional
        The sorted pairs of this ``D`` if already built (the sort is the setup's cost).
    tuning : SmacofTuning, optional

    Notes
    -----
    One update from ``X_k`` (``k >= 1``; the first update uses the
    normalised dissimilarities themselves, as scikit-learn does):

    1. ``_group_distances``: per tie group, the sum of ``d_ij(X_k)`` over its
       pairs (reading ``X`` only; one thread a group).
    2. ``_pava``: weighted pool-adjacent-violators over the groups in
       dissimilarity order (group weight = its pair count, so a tie group
       gets one disparity: the fit of its mean, scikit-learn's secondary
       approach), float64 block sums, then the Stress-1 normalisation
       ``sum_{i<j} dhat^2 = n (n - 1) / 2`` from the block list.
    3. Pairs form: ``_guttman_groups`` + ``_finish_update``; matrix form:
       ``_scatter_groups`` (both ``(i, j)`` and ``(j, i)``) + the dense
       Guttman kernel.
    4. The stress of ``X_k`` against these disparities and the stopping rule
       on Stress-1, recorded on the device (``check_every`` passes between
       host reads of the flag, as in :meth:`GuttmanOperator.run`).

    On host devices (Warp CPU, PoCL) the PAVA thread also writes the fit
    out and, in the pairs form, runs step 3 itself, block by block (no
    per-group disparity array): an update is then two sweeps over the pairs.  Stress and Stress-1 follow
    scikit-learn: sums over *all* pairs, missing ones contributing
    ``d_ij^2``.
    """

    def __init__(self, D, *, device=None, max_iter: int = 300, form: str | None = None,
                 isotonic: str | None = None, pairs: SortedPairs | None = None,
                 tuning: SmacofTuning | None = None):
        from ..tiles import DeviceDistances

        if isinstance(D, DeviceDistances):
            # device tiles: checked there, their pairs sorted from one host tile at a time
            self.device = resolve_device(device) if device is not None else D.device
            if self.device.name != D.device.name:
                raise ValueError(f"D's tiles live on {D.device.name}, device is {self.device.name}")
            if D.check()[0]:
                raise ValueError("dissimilarities D has NaN/inf/negative entries")
            if form == "matrix":
                raise ValueError("device tiles run form='pairs' (the matrix form needs an (n, n) disparity copy)")
            D32 = D
        else:
            self.device = resolve_device(device, like=D)
            D32 = check_square("dissimilarities D", D)
            if D32.min() < 0:
                raise ValueError("dissimilarities must be non-negative")
        self.n = n = D32.shape[0]
        if n < 2:
            raise ValueError(f"SMACOF needs at least 2 points, got n = {n}")
        if max_iter < 0:
            raise ValueError(f"max_iter must be >= 0, got {max_iter}")
        self.max_iter = int(max_iter)
        if form is None:
            # Warp: the pair list (no n x n disparity matrix)
            form = "pairs" if self.device.is_warp else "matrix"
        if form not in ("pairs", "matrix"):
            raise ValueError(f"form must be 'pairs' or 'matrix', got {form!r}")
        if form == "pairs" and not self.device.is_warp:
            raise ValueError("form='pairs' needs float atomics: Warp devices only (use form='matrix' on OpenCL)")
        self.tuning = check_tuning(tuning)
        if isotonic is None:
            isotonic = self.tuning.isotonic_on_cuda if self.device.is_cuda else "device"
        if isotonic not in ("device", "host", "parallel"):
            raise ValueError(f"isotonic must be 'device', 'host' or 'parallel', got {isotonic!r}")
        if isotonic == "parallel" and not self.device.is_warp:
            raise ValueError("isotonic='parallel' runs on Warp devices (cpu / cuda); use 'device' or 'host' on OpenCL")
        self.form, self.isotonic = form, isotonic
        if pairs is not None and (not isinstance(pairs, SortedPairs) or pairs.n != n):
            raise ValueError(f"pairs must be the SortedPairs of this ({n}, {n}) matrix")
        self.pairs = SortedPairs(D32) if pairs is None else pairs
        self._impl = im = backend_for(self.device, n, self.tuning)
        im.scratch(self.max_iter + 2)
        im.nm_setup(self.pairs)
        # host devices write the fit out (or run the pairs-form Guttman pass) in the PAVA thread itself;
        # GPUs use the parallel block-search expansion and Guttman kernels
        self._host_device = self.device.is_cpu
        self._M = None if form == "pairs" else im.empty_matrix()  # zero (missing) pairs stay 0 there
        self._bufs = [im.config(), im.config()]

    def _fit(self, X, first: bool):
        """The disparities of X (or, first, the normalised dissimilarities) in a device buffer (returned)."""
        im = self._impl
        if first:
            return im.gfit0
        im.nm_gather(X)
        if self.isotonic == "host":
            im.sync()
            if im.read_state() < 0:
                im.assign_f32(im.gfit, self.pairs.host_isotonic(im.host_f32(im.gsum)))
        elif self.isotonic == "parallel":
            im.nm_pava_parallel(self.pairs.n_all_pairs, chunk=self.tuning.pava_chunk)
        else:
            im.nm_pava(self.pairs.n_all_pairs, mode=1 if self._host_device else 0)
        return im.gfit

    def _pass(self, src, dst, k, max_iter, rtol):
        im = self._impl
        if self.form == "pairs":
            if k > 0 and self.isotonic == "device" and self._host_device:
                # PAVA, then the Guttman pass block by block in the same thread (mode 2)
                im.nm_gather(src)
                im.nm_pava(self.pairs.n_all_pairs, X=src, mode=2)
            else:
                im.nm_guttman(src, self._fit(src, k == 0))
            im.nm_finish(dst, k, max_iter, rtol)
        else:
            im.nm_scatter(self._fit(src, k == 0), self._M)
            im.step(self._M, None, src, 1.0 / self.n, dst)
            im.reduce(k, max_iter, rtol, stress1=True)

    def _reset(self):
        im = self._impl
        im.reset_state()
        if self.form == "pairs":
            im.nm_reset_pairs()

    def run(self, X0, *, max_iter=None, rtol: float = 1e-3, check_every: int = 10):
        """Non-metric SMACOF from ``X0 (n, 3)``; same contract as :meth:`GuttmanOperator.run`.

        The stopping rule is applied to Stress-1.  Returns ``X (n, 3)
        float64``, ``history (k + 1, 2)`` (raw stress and ``sum_{i<j} d^2``
        per iterate, both against the disparities fitted to that iterate) and
        ``k``.
        """
        return run_passes(self, X0, max_iter, rtol, check_every, self._reset)

    def step(self, X, *, first: bool = False):
        """One update from ``X (n, 3)``: disparities fitted to X (or, ``first``, the dissimilarities), then Guttman.

        Returns ``X_new (n, 3) float64``, the raw stress of X and ``sum_{i<j} d_ij(X)^2``.
        """
        X32 = check_config(X, self.n)
        im = self._impl
        self._reset()
        src, dst = im.config(X32), im.config()
        self._pass(src, dst, 0 if first else 1, self.max_iter + 1, 0.0)
        im.sync()
        h = im.read_history(2)[0 if first else 1]
        return im.read_config(dst), float(h[0]), float(h[1])

    def group_distance_sums(self, X) -> np.ndarray:
        """``(G,) float32``: per tie group the sum of ``d_ij(X)`` (the gather kernel; groups < g_first are 0)."""
        im = self._impl
        self._reset()
        im.assign_f32(im.gsum, np.zeros(self.pairs.n_groups, np.float32))
        im.nm_gather(im.config(check_config(X, self.n)))
        im.sync()
        return im.host_f32(im.gsum)[: self.pairs.n_groups].copy()

    def disparities(self, X) -> np.ndarray:
        """``(G,) float64``: the normalised disparity of each tie group fitted to ``X`` (isotonic + scaling)."""
        im = self._impl
        self._reset()
        gfit = self._fit(im.config(check_config(X, self.n)), False)
        im.sync()
        return im.host_f32(gfit)[: self.pairs.n_groups].astype(np.float64)

    def disparity_matrix(self, X) -> np.ndarray:
        """``(n, n) float32``: the disparities fitted to ``X`` scattered into a symmetric matrix (scatter kernel)."""
        im = self._impl
        self._reset()
        gfit = self._fit(im.config(check_config(X, self.n)), False)
        M = im.empty_matrix()
        im.nm_scatter(gfit, M)
        im.sync()
        return im.host_f32(M).reshape(self.n, self.n) if not self.device.is_warp else M.numpy()


def isotonic_regression(y, *, weights=None, tie_starts=None, device=None) -> np.ndarray:
    """Weighted isotonic (non-decreasing) least-squares regression on ``device`` (the PAVA kernel).

    Parameters
    ----------
    y : (m,) array_like
        Values in the order the fit must be non-decreasing in (stored as float32).
    weights : (m,) array_like, optional
        Positive weights (unit if None).
    tie_starts : (G + 1,) int array, optional
        Tie groups ``[tie_starts[g], tie_starts[g + 1])`` (``tie_starts[0] = 0``,
        ``tie_starts[-1] = m``, increasing): each group gets one fitted value, the
        fit of its weighted mean with its total weight.
    device : None or str

    Returns
    -------
    fit : (m,) float64
        Equal to ``scipy.optimize.isotonic_regression`` (of the group means,
        repeated) up to float32 rounding of the inputs and the output.

    Notes
    -----
    One device thread runs the pool-adjacent-violators pass (float64 block
    sums); group sums and the write-out are parallel kernels.
    """
    y = np.asarray(y)
    if y.ndim != 1 or y.size == 0 or y.dtype.kind not in "fiu":
        raise ValueError(f"y must be a non-empty 1-D real array, got shape {y.shape} dtype {y.dtype}")
    m = y.size
    y32 = np.ascontiguousarray(y, np.float32)
    if not np.all(np.isfinite(y32)):
        raise ValueError("y contains NaN/inf")
    w32 = None
    if weights is not None:
        w32 = np.ascontiguousarray(weights, np.float32)
        if w32.shape != (m,):
            raise ValueError(f"weights must be ({m},), got shape {w32.shape}")
        if not np.all(np.isfinite(w32)) or np.any(w32 <= 0):
            raise ValueError("weights must be finite and positive")
    if tie_starts is not None:
        st = np.asarray(tie_starts)
        if st.ndim != 1 or st.size < 2 or st.dtype.kind not in "iu" or st[0] != 0 or st[-1] != m \
                or np.any(np.diff(st) <= 0):
            raise ValueError(f"tie_starts must be increasing ints from 0 to {m}, got {st!r}")
        st = st.astype(np.int32)
    dev = resolve_device(device, like=y)
    im = backend_for(dev, 1, SmacofTuning())
    im.scratch(1)
    G = m if tie_starts is None else st.size - 1

    # the fields of SortedPairs that the PAVA launcher reads
    im.nm = types.SimpleNamespace(n_groups=G, g_first=0, starts=None if tie_starts is None else st)
    grouped = int(tie_starts is not None)
    im.starts = im.i32(st if grouped else np.zeros(1, np.int32))
    im.nm_scratch(G)
    yd = im.f32(y32)
    wd = None if w32 is None else im.f32(w32)
    gsum, gw, gfit, out = im.empty_f32(G), im.empty_f32(G), im.empty_f32(G), im.empty_f32(m)
    im.group_sums(yd, wd, im.starts, grouped, G, gsum, gw)
    # the kernel's weight of a group: its total weight, or its size when unweighted
    im.nm_pava(0.0, mode=1 if dev.is_cpu else 0, gsum=gsum, gw=gw if w32 is not None else None, gfit=gfit)
    im.ungroup(im.starts, grouped, G, gfit, out)
    im.sync()
    return im.host_f32(out)[:m].astype(np.float64)
