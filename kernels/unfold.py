"""Variance-unfolding projected gradients (NVIDIA Warp + OpenCL twin).

One iteration of the unfolding solver on vertex positions ``X (n, 3) float32``:

1. **ascent step** on the objective
   ``f(X) = a/2 sum_i |x_i - c|^2 - 1/2 tr(X^T A X) + tr(B^T X)``
   (``c`` the centroid, ``A (n, n)`` a sparse symmetric matrix, ``B (n, 3)``):
   ``x_i <- x_i + eta * (a (x_i - c) - (A X)_i + b_i)``.  The first term is
   the total variance (``n sum_i |x_i - c|^2 = sum_{i<j} |x_i - x_j|^2``, the
   spread of all pairs); a spread of given pairs ``sum w_ij |x_i - x_j|^2``
   enters ``A`` as minus its graph Laplacian; a quadratic regulariser (the
   LLE error ``|(I - W) X|^2`` of Liu et al. 2017) enters ``A`` as
   ``2 alpha (I - W)^T (I - W)``.  The caller assembles ``A`` and ``B``.
2. **constraint projection**, one sweep of Jacobi with averaging over the
   distance constraints ``lo_k <= |x_i - x_j| <= hi_k`` (equality when
   ``lo = hi``, a lower bound when ``hi = inf``), each with a stiffness
   ``w_k`` in ``(0, 1]``: for every constraint touching vertex ``i``,
   ``delta_k = w_k/2 (|d| - clamp(|d|, lo, hi)) d / |d|`` with
   ``d = x_j - x_i``, then ``x_i <- x_i + omega * sum_k delta_k / n_i`` with
   ``n_i`` the number of constraints at ``i`` (Macklin et al.'s averaging).
   Each vertex gathers over its own row of a symmetric CSR (every pair
   stored at both ends), so a sweep is deterministic: no atomics, the same
   order on every run.  A pair closer than ``1e-20`` (coincident vertices)
   has no direction and is skipped.
3. **Chebyshev-accelerated projection** (Wang 2015, "A Chebyshev
   semi-iterative approach for accelerating projective and position-based
   dynamics"): the same sweep ``xhat = J(X_k)`` followed by
   ``X_{k+1} = w_k (xhat - X_{k-1}) + X_{k-1}`` (fused into the sweep),
   ``w_k = 1`` for the first ``CHEB_DELAY`` sweeps, then
   ``w = 2 / (2 - rho^2)`` and ``w <- 4 / (4 - rho^2 w)`` for an estimated
   spectral radius ``rho`` of the plain sweep.  Used by
   :meth:`UnfoldKernel.project_until` for the final projection onto the hard
   constraints: the averaged Jacobi sweep is a diffusion whose slowest modes
   (a limb-long stretch) decay by ``1 - O((h/length)^2)`` a sweep, which the
   semi-iteration turns into ``1 - O(h/length)``.
4. **violation**: per vertex ``max_k |(|d| - clamp(|d|, lo, hi))| / lo_k``
   (``lo_k > 0``; the caller drops zero-length constraints), reduced on the host.

The centroid is a deterministic one-block reduction (fixed strides, a tile
tree on CUDA; one thread walks all vertices on the Warp CPU).  Kernels run
in float32; a sweep's result matches a float64 numpy sweep to about
``1e-6`` of the coordinates' magnitude (tests/test_unfold.py).

On CUDA, runs of ``tuning.check_every`` sweeps (plain or Chebyshev) are
captured once as a CUDA graph and replayed; the Chebyshev weights then come
from a device array read through a device counter, so the replayed graph
needs no new arguments.  The launches are the same as without the graph and
so is the result.

Kernels do not allocate or validate; :class:`UnfoldKernel` does.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from ._mesh_input import check_csr
from .device import opencl_context, opencl_program, resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["UnfoldTuning", "UnfoldKernel", "warp_cpu_compiles", "chebyshev_sequence", "chebyshev_weights",
           "CHEB_DELAY"]

#: plain sweeps before the Chebyshev weights start (Wang 2015 waits for the iteration to settle)
CHEB_DELAY = 10


def chebyshev_sequence(rho: float):
    """The weights ``w_0, w_1, ...`` of a Chebyshev semi-iteration, as an endless iterator.

    ``w_k = 1`` for ``k < CHEB_DELAY``; ``w = 2 / (2 - rho^2)`` at ``k = CHEB_DELAY``;
    then ``w <- 4 / (4 - rho^2 w)`` (tends to ``2 / (1 + sqrt(1 - rho^2))``).
    ``rho = 0`` gives all ones (plain sweeps).  A solver that checks its
    residual every few sweeps takes the next weights from one iterator, so
    the sequence is computed once, however long the run.
    """
    if not 0.0 <= rho < 1.0:
        raise ValueError(f"rho must lie in [0, 1), got {rho}")
    return _chebyshev(float(rho))


def _chebyshev(rho: float):
    yield from itertools.repeat(1.0, CHEB_DELAY)
    w = 2.0 / (2.0 - rho * rho)
    while True:
        yield w
        w = 4.0 / (4.0 - rho * rho * w)


def chebyshev_weights(count: int, rho: float) -> np.ndarray:
    """The first ``count`` weights of :func:`chebyshev_sequence`, ``(count,) float64``."""
    return np.fromiter(itertools.islice(chebyshev_sequence(rho), count), dtype=np.float64, count=count)


def warp_cpu_compiles() -> bool:
    """Whether this Warp can build CPU kernels (a Warp build for GPU boxes may ship without its CPU compiler)."""
    wp.init()
    return bool(wp.is_cpu_available())


@dataclass(frozen=True)
class UnfoldTuning:
    """Non-algorithmic knobs of the unfolding solver.

    Attributes
    ----------
    block_dim : int
        Threads of the centroid reduction block (work-items in OpenCL; a power of two).
    check_every : int
        Projection sweeps between two violation checks (each check copies
        ``n`` floats back to the host).
    host_on_cpu : bool
        For ``device="cpu"``, run the vectorised float64 numpy/scipy host path
        of :mod:`canonforms.canon.unfold` instead of the Warp CPU kernels (the
        same algorithm).  Off by default: the compiled single-threaded Warp
        sweep beats the numpy one (docs/perf_unfold.md).  Where Warp cannot
        compile CPU kernels, ``device="cpu"`` uses the host path whatever
        this says.
    """

    block_dim: int = 256
    check_every: int = 16
    host_on_cpu: bool = False

    def __post_init__(self):
        if self.block_dim < 1 or self.block_dim & (self.block_dim - 1):
            raise ValueError(f"block_dim must be a power of two, got {self.block_dim}")
        if self.check_every < 1:
            raise ValueError(f"check_every must be >= 1, got {self.check_every}")


@wp.kernel
def _centroid(X: wp.array(dtype=wp.vec3), c: wp.array(dtype=wp.vec3)):
    # c[0] = mean of X: fixed strided partial sums, then a tile tree (deterministic)
    blk, lane = wp.tid()
    n = X.shape[0]
    s = wp.vec3(0.0, 0.0, 0.0)
    j = lane
    while j < n:
        s = s + X[j]
        j += wp.block_dim()
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        c[0] = wp.tile_extract(t, 0) / wp.float32(n)


@wp.kernel
def _ascent(X: wp.array(dtype=wp.vec3), c: wp.array(dtype=wp.vec3), rowptr: wp.array(dtype=wp.int32),
            col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float32), B: wp.array(dtype=wp.vec3),
            a: wp.float32, eta: wp.float32, Y: wp.array(dtype=wp.vec3)):
    # Y = X + eta * (a (X - c) - A X + B)
    i = wp.tid()
    xi = X[i]
    g = a * (xi - c[0]) + B[i]
    for k in range(rowptr[i], rowptr[i + 1]):
        g = g - val[k] * X[col[k]]
    Y[i] = xi + eta * g


@wp.func
def _excess(L: wp.float32, lo: wp.float32, hi: wp.float32):
    # signed distance of L to the interval [lo, hi]
    return L - wp.clamp(L, lo, hi)


@wp.func
def _jacobi_point(X: wp.array(dtype=wp.vec3), rowptr: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32),
                  lo: wp.array(dtype=wp.float32), hi: wp.array(dtype=wp.float32), w: wp.array(dtype=wp.float32),
                  omega: wp.float32, i: int):
    # vertex i after one Jacobi sweep with averaging: X_i + omega * mean_k delta_k
    xi = X[i]
    acc = wp.vec3(0.0, 0.0, 0.0)
    k0 = rowptr[i]
    k1 = rowptr[i + 1]
    for k in range(k0, k1):
        d = X[nbr[k]] - xi
        L = wp.length(d)
        if L > 1.0e-20:
            acc = acc + (0.5 * w[k] * _excess(L, lo[k], hi[k]) / L) * d
    if k1 > k0:
        xi = xi + (omega / wp.float32(k1 - k0)) * acc
    return xi


@wp.kernel
def _project(X: wp.array(dtype=wp.vec3), rowptr: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32),
             lo: wp.array(dtype=wp.float32), hi: wp.array(dtype=wp.float32), w: wp.array(dtype=wp.float32),
             omega: wp.float32, Y: wp.array(dtype=wp.vec3)):
    # one Jacobi sweep with averaging: Y_i = X_i + omega * mean_k delta_k
    i = wp.tid()
    Y[i] = _jacobi_point(X, rowptr, nbr, lo, hi, w, omega, i)


@wp.kernel
def _project_cheb(X: wp.array(dtype=wp.vec3), P: wp.array(dtype=wp.vec3), rowptr: wp.array(dtype=wp.int32),
                  nbr: wp.array(dtype=wp.int32), lo: wp.array(dtype=wp.float32), hi: wp.array(dtype=wp.float32),
                  w: wp.array(dtype=wp.float32), omega: wp.float32, wc: wp.float32, Y: wp.array(dtype=wp.vec3)):
    # one Jacobi sweep xhat of X, then Y_i = wc (xhat_i - P_i) + P_i (P: the positions before X)
    i = wp.tid()
    xi = _jacobi_point(X, rowptr, nbr, lo, hi, w, omega, i)
    p = P[i]
    Y[i] = p + wc * (xi - p)


@wp.kernel
def _project_cheb_seq(X: wp.array(dtype=wp.vec3), P: wp.array(dtype=wp.vec3), rowptr: wp.array(dtype=wp.int32),
                      nbr: wp.array(dtype=wp.int32), lo: wp.array(dtype=wp.float32), hi: wp.array(dtype=wp.float32),
                      w: wp.array(dtype=wp.float32), omega: wp.float32, wcs: wp.array(dtype=wp.float32),
                      at: wp.array(dtype=wp.int32), Y: wp.array(dtype=wp.vec3)):
    # _project_cheb with the weight wcs[at[0]] read on the device (a CUDA graph replays it unchanged)
    i = wp.tid()
    xi = _jacobi_point(X, rowptr, nbr, lo, hi, w, omega, i)
    p = P[i]
    Y[i] = p + wcs[at[0]] * (xi - p)


@wp.kernel
def _advance(at: wp.array(dtype=wp.int32)):
    at[0] = at[0] + 1


@wp.kernel
def _violation(X: wp.array(dtype=wp.vec3), rowptr: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32),
               lo: wp.array(dtype=wp.float32), hi: wp.array(dtype=wp.float32), out: wp.array(dtype=wp.float32)):
    # out_i = max_k |excess_k| / lo_k over the constraints of vertex i
    i = wp.tid()
    xi = X[i]
    m = wp.float32(0.0)
    for k in range(rowptr[i], rowptr[i + 1]):
        L = wp.length(X[nbr[k]] - xi)
        m = wp.max(m, wp.abs(_excess(L, lo[k], hi[k])) / lo[k])
    out[i] = m


# ----------------------------------------------------------------------------- launcher


@functools.lru_cache(maxsize=None)
def _cl_kernels(index: int, wg: int) -> dict:
    import pyopencl as cl

    prg = opencl_program(index, "unfold.cl", MAX_WG=wg)
    return {name: cl.Kernel(prg, name) for name in ("centroid", "ascent", "project", "project_cheb", "violation")}


def _f32(a, shape, what: str) -> np.ndarray:
    a = np.asarray(a)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    if a.dtype.kind not in "fiu" or a.dtype == np.bool_:
        raise ValueError(f"{what} must be real, got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.float32)


class UnfoldKernel:
    """A variance-unfolding problem resident on one device; see the module docstring.

    Parameters
    ----------
    X : (n, 3) array_like
        Start positions (copied to the device as float32).
    A : (n, n) scipy.sparse matrix
        The quadratic term of the objective (symmetric; any sparsity).
    B : (n, 3) array_like or None
        The linear term (zero when None).
    rowptr, nbr : (n + 1,), (K,) int
        Symmetric CSR of the distance constraints: row ``i`` lists every
        constraint touching vertex ``i`` (each pair appears in both rows).
    lo, hi, w : (K,) float
        Per entry of ``nbr``: the interval ``[lo, hi]`` the distance must lie
        in (``lo > 0``; ``hi`` may be ``inf``) and the stiffness in ``(0, 1]``.
    device : None or str
        ``"cpu"`` / ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``.
    tuning : UnfoldTuning, optional

    Notes
    -----
    Positions live in three device buffers (current, output, and the
    previous positions a Chebyshev sweep needs): each launch reads one and
    writes another, so a step or sweep never reads a half-updated vertex.
    """

    def __init__(self, X, A, B, rowptr, nbr, lo, hi, w, *, device=None, tuning: UnfoldTuning | None = None):
        import scipy.sparse as sp

        self.tuning = tuning or UnfoldTuning()
        self.device = dev = resolve_device(device)
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"X must be (n, 3), got shape {X.shape}")
        X = _f32(X, X.shape, "X")
        n = self.n = X.shape[0]
        if n < 1:
            raise ValueError("X must hold at least one vertex")
        if not np.all(np.isfinite(X)):
            raise ValueError("X contains NaN/inf")
        if not sp.issparse(A) or A.shape != (n, n):
            raise ValueError(f"A must be a scipy.sparse ({n}, {n}) matrix, got {type(A).__name__} {getattr(A, 'shape', None)}")
        A = sp.csr_matrix(A)
        A.sort_indices()
        if not np.all(np.isfinite(A.data)):
            raise ValueError("A contains NaN/inf")
        arp, acol = check_csr(A.indptr, A.indices, n, "A")
        aval = A.data.astype(np.float32)
        B = np.zeros((n, 3), np.float32) if B is None else _f32(B, (n, 3), "B")
        if not np.all(np.isfinite(B)):
            raise ValueError("B contains NaN/inf")
        crp, cnbr = check_csr(rowptr, nbr, n, "constraints")
        K = len(cnbr)
        lo, hi, w = (_f32(v, (K,), name) for v, name in ((lo, "lo"), (hi, "hi"), (w, "w")))
        if K and (not np.all(np.isfinite(lo)) or lo.min() <= 0):
            raise ValueError("lo must be finite and > 0 (drop zero-length constraints)")
        if K and (np.any(np.isnan(hi)) or np.any(hi < lo)):
            raise ValueError("hi must be >= lo (inf allowed)")
        if K and (not np.all(np.isfinite(w)) or w.min() <= 0 or w.max() > 1):
            raise ValueError("stiffness w must lie in (0, 1]")
        hi = np.minimum(hi, np.float32(3.0e38))
        self.K = K
        if dev.is_warp:
            d = dev.warp_name
            self._X = [wp.array(X, dtype=wp.vec3, device=d), wp.empty(n, dtype=wp.vec3, device=d),
                       wp.empty(n, dtype=wp.vec3, device=d)]
            self._c = wp.zeros(1, dtype=wp.vec3, device=d)
            self._A = [wp.array(v, device=d) for v in (arp, acol, aval)]
            self._B = wp.array(B, dtype=wp.vec3, device=d)
            self._C = [wp.array(v, device=d) for v in (crp, cnbr, lo, hi, w)]
            self._viol = wp.empty(n, dtype=wp.float32, device=d)
            self._cheb_cmds = {}
            self._graphs = {}
        else:
            import pyopencl as cl

            ctx, self._queue, cdev = opencl_context(dev.index)
            self._wg = 1 << (int(min(self.tuning.block_dim, cdev.max_work_group_size)).bit_length() - 1)
            self._k = _cl_kernels(dev.index, self._wg)
            mf = cl.mem_flags

            def buf(a, flags=mf.READ_ONLY):
                a = np.ascontiguousarray(a)
                return cl.Buffer(ctx, flags | mf.COPY_HOST_PTR, hostbuf=a if a.size else np.zeros(1, a.dtype))

            self._X = [buf(X, mf.READ_WRITE), cl.Buffer(ctx, mf.READ_WRITE, size=max(X.nbytes, 4)),
                       cl.Buffer(ctx, mf.READ_WRITE, size=max(X.nbytes, 4))]
            self._c = cl.Buffer(ctx, mf.READ_WRITE, size=16)
            self._A = [buf(v) for v in (arp, acol, aval)]
            self._B = buf(B)
            self._C = [buf(v) for v in (crp, cnbr, lo, hi, w)]
            self._viol = cl.Buffer(ctx, mf.READ_WRITE, size=4 * n)

    def _swap(self):
        self._X[0], self._X[1] = self._X[1], self._X[0]

    def step(self, eta: float, a: float) -> None:
        """One ascent step ``X <- X + eta (a (X - c) - A X + B)`` (``c`` recomputed first)."""
        dev, n = self.device, self.n
        if dev.is_warp:
            d = dev.warp_name
            wp.launch_tiled(_centroid, dim=[1], inputs=[self._X[0], self._c], block_dim=self.tuning.block_dim, device=d)
            wp.launch(_ascent, dim=n, inputs=[self._X[0], self._c, *self._A, self._B, float(a), float(eta), self._X[1]],
                      device=d)
        else:
            q, k = self._queue, self._k
            k["centroid"](q, (self._wg,), (self._wg,), self._X[0], self._c, np.int32(n))
            k["ascent"](q, (n,), None, self._X[0], self._c, *self._A, self._B, np.float32(a), np.float32(eta),
                        self._X[1], np.int32(n))
        self._swap()

    @property
    def _cuda(self) -> bool:
        return self.device.is_warp and not self.device.is_cpu

    def _replay(self, key, record) -> None:
        """Run ``record()`` (launches that also rotate the position buffers) as a CUDA graph.

        Captured once per ``key`` and starting buffers, then replayed; the
        buffer rotation the launches made is applied again on every replay.
        """
        start = tuple(id(b) for b in self._X)
        entry = self._graphs.get((key, start))
        if entry is None:
            with wp.ScopedCapture(device=self.device.warp_name) as cap:
                record()
            entry = self._graphs[(key, start)] = (cap.graph, list(self._X))
        wp.capture_launch(entry[0])
        self._X = list(entry[1])

    def _sweep_plain(self, omega: float) -> None:
        dev, n = self.device, self.n
        if dev.is_warp:
            wp.launch(_project, dim=n, inputs=[self._X[0], *self._C, float(omega), self._X[1]], device=dev.warp_name)
        else:
            self._k["project"](self._queue, (n,), None, self._X[0], *self._C, np.float32(omega), self._X[1],
                               np.int32(n))
        self._swap()

    def project(self, sweeps: int, omega: float) -> None:
        """``sweeps`` Jacobi sweeps of the constraint projection with relaxation ``omega``.

        On CUDA, runs of ``tuning.check_every`` sweeps are replayed as one
        CUDA graph (the same launches: the result is unchanged).
        """
        left = int(sweeps)
        chunk = self.tuning.check_every
        while self._cuda and left >= chunk:
            self._replay(("plain", float(omega), chunk), lambda: [self._sweep_plain(omega) for _ in range(chunk)])
            left -= chunk
        for _ in range(left):
            self._sweep_plain(omega)

    def violation(self) -> float:
        """Largest relative constraint violation ``|excess| / lo`` (0 without constraints)."""
        if self.K == 0:
            return 0.0
        dev, n = self.device, self.n
        if dev.is_warp:
            wp.launch(_violation, dim=n, inputs=[self._X[0], *self._C[:4], self._viol], device=dev.warp_name)
            return float(self._viol.numpy().max())
        import pyopencl as cl

        self._k["violation"](self._queue, (n,), None, self._X[0], *self._C[:4], self._viol, np.int32(n))
        out = np.empty(n, np.float32)
        cl.enqueue_copy(self._queue, out, self._viol)
        self._queue.finish()
        return float(out.max())

    def _sweep_cheb(self, omega: float, wc: float) -> None:
        # X[2] holds the positions before X[0]; the result goes to X[1]; then (prev, cur) <- (cur, new)
        dev, n = self.device, self.n
        if dev.is_warp:
            # the buffers cycle with period 3: one recorded launch a phase, only wc set per sweep
            key = (id(self._X[0]), id(self._X[2]), float(omega))
            cmd = self._cheb_cmds.get(key)
            if cmd is None:
                cmd = wp.launch(_project_cheb, dim=n, inputs=[self._X[0], self._X[2], *self._C, float(omega), 1.0,
                                                              self._X[1]], device=dev.warp_name, record_cmd=True)
                self._cheb_cmds[key] = cmd
            cmd.set_param_by_name("wc", float(wc))
            cmd.launch()
        else:
            self._k["project_cheb"](self._queue, (n,), None, self._X[0], self._X[2], *self._C, np.float32(omega),
                                    np.float32(wc), self._X[1], np.int32(n))
        self._X = [self._X[1], self._X[2], self._X[0]]

    def project_until(self, tol: float, max_sweeps: int, omega: float, rho: float = 0.0) -> tuple[int, float]:
        """Sweep until the violation is ``<= tol`` or ``max_sweeps`` sweeps ran.

        ``rho > 0``: Chebyshev-accelerated sweeps (module docstring, item 3)
        with that spectral-radius estimate; ``rho = 0``: plain sweeps.

        Returns
        -------
        sweeps : int
            Sweeps run (a multiple of ``tuning.check_every`` unless capped).
        violation : float
            The violation at return.
        """
        done, v = 0, self.violation()
        seq = None
        if rho > 0 and v > tol and max_sweeps > 0:
            self._copy_current_to_prev()
            weights = chebyshev_sequence(rho)
            if self._cuda:
                # the weights on the device, read through a device counter: a graph of check_every sweeps
                # replays for every run of them
                d = self.device.warp_name
                seq = (wp.array(chebyshev_weights(max_sweeps, rho).astype(np.float32), dtype=wp.float32, device=d),
                       wp.zeros(1, dtype=wp.int32, device=d))
        chunk = self.tuning.check_every
        while v > tol and done < max_sweeps:
            s = min(chunk, max_sweeps - done)
            if seq is not None:
                if s == chunk:
                    self._replay(("cheb", float(omega), chunk, id(seq[0])),
                                 lambda: [self._sweep_cheb_seq(omega, seq) for _ in range(chunk)])
                else:
                    for _ in range(s):
                        self._sweep_cheb_seq(omega, seq)
            elif rho > 0:
                for wc in itertools.islice(weights, s):
                    self._sweep_cheb(omega, wc)
            else:
                self.project(s, omega)
            done += s
            v = self.violation()
        if seq is not None:
            self._graphs = {k: g for k, g in self._graphs.items() if k[0][0] != "cheb"}  # tied to this call's arrays
        return done, v

    def _sweep_cheb_seq(self, omega: float, seq) -> None:
        d, n = self.device.warp_name, self.n
        wp.launch(_project_cheb_seq, dim=n, inputs=[self._X[0], self._X[2], *self._C, float(omega), seq[0], seq[1],
                                                    self._X[1]], device=d)
        wp.launch(_advance, dim=1, inputs=[seq[1]], device=d)
        self._X = [self._X[1], self._X[2], self._X[0]]

    def _copy_current_to_prev(self):
        if self.device.is_warp:
            wp.copy(self._X[2], self._X[0])
        else:
            import pyopencl as cl

            cl.enqueue_copy(self._queue, self._X[2], self._X[0])

    def positions(self) -> np.ndarray:
        """The current positions, ``(n, 3) float64`` (synchronises)."""
        if self.device.is_warp:
            return self._X[0].numpy().astype(np.float64)
        import pyopencl as cl

        out = np.empty((self.n, 3), np.float32)
        cl.enqueue_copy(self._queue, out, self._X[0])
        self._queue.finish()
        return out.astype(np.float64)
