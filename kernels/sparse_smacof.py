"""Sparse-weight Guttman transform (NVIDIA Warp + OpenCL twin) and a device conjugate-gradient solve.

SMACOF with weights on a *given pair list* only (the Euclidean canonical
forms of Pickup et al. 2015: mesh edges plus feature-point pairs; every other
pair has weight 0).  For the stress ``sigma(X) = sum_{pairs} w_ij (delta_ij -
d_ij(X))^2`` the Guttman update is ``V X+ = B(X) X`` with ``V`` the weight
Laplacian (``V_ij = -w_ij``, ``V_ii = sum_j w_ij``) and

``(B(X) X)_i = sum_j w_ij delta_ij / d_ij(X) (x_i - x_j)``

(terms with ``d_ij = 0`` dropped, de Leeuw's convention).  Both ``B(X) X`` and
the stress are O(pairs), computed in one pass (:func:`_guttman_pairs`; OpenCL
``guttman_pairs`` in ``kernels/cl/sparse_smacof.cl``).

Layout and determinism
----------------------
The pairs are stored by vertex (CSR): each pair ``(i, j)`` appears under
``i`` and under ``j``; entries of a vertex keep the order of the input pair
list.  One thread a vertex walks its own entries, so there are no atomics and
a pass is bit-reproducible on a given device.  The per-vertex stress (half of
the vertex's terms: each pair is seen twice) is summed by block reductions in
a fixed order; the host adds the block sums in float64.

Precision: ``X``, targets and weights are float32 on the device; the sums of a
vertex run over its degree only (about 6 for a mesh edge set, up to
``sqrt(n)`` more for a feature point), so the relative error of ``B(X) X`` and
of the stress is a few float32 ulps per term (tests/test_sparse_smacof.py
checks ``1e-5`` relative against float64 numpy on every backend).

Solving ``V X+ = B(X) X``
-------------------------
``V`` is singular: its null space holds the indicator of every connected
component of the pair graph (a translation of that component).  Two solvers:

* host factorisation (:class:`canonforms.canon.sparse_mds.LaplacianSolver`):
  one vertex a component pinned, the rest factored once by sparse LU, the
  result centred per component -- equal to ``V+ B(X) X`` exactly;
* :meth:`SparseGuttmanOperator.cg_run` (Warp devices): Jacobi-preconditioned
  conjugate gradient on the device, warm-started at the current ``X`` (pinned
  vertices kept at 0), a fixed number of iterations a step, so a whole run is
  a queue of launches with one small read-back a step (the stress), or --
  with ``cg_tol`` -- until the step's preconditioned residual has dropped by
  ``cg_tol`` (one more read-back every ``cg_iters`` iterations).  Two
  launches a CG iteration, as in :mod:`canonforms.kernels.sparse_solve`:
  the new direction ``P = Z + beta P_old`` with ``Q = V P`` and the block
  sums of ``P . Q`` (each thread forms its neighbours' ``P_j`` from ``Z_j``
  and ``P_old_j``, the directions alternating between two buffers); the
  ``X, R, Z`` update with the block sums of ``R . Z`` (double-buffered).
  Each block adds the block sums it needs by one tile load and a tree sum
  (fixed order: deterministic), so no reduction launch sits between them.
  A step's launches are recorded once (arguments packed once) and
  replayed.  Any number of CG iterations started at ``X`` lowers the majorising quadratic
  ``tr(Y^T V Y) - 2 tr(Y^T B(X) X)`` (CG minimises it over a growing Krylov
  space containing the start), so the stress still never increases: an
  inexact majorisation step.

Kernels do not allocate or validate; :class:`SparseGuttmanOperator` does.
"""

from __future__ import annotations

import functools

import numpy as np

from ._reduce import block_total, cg_launch_shape
from .device import opencl_context, opencl_program, resolve_device, warp
from .sparse_pairs import SPARSE_SMACOF_DEFAULT, PairCSR, SparseSmacofTuning, check_points

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["SparseSmacofTuning", "SPARSE_SMACOF_DEFAULT", "PairCSR", "SparseGuttmanOperator"]

# ----------------------------------------------------------------------------- kernels


@wp.kernel
def _guttman_pairs(offsets: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32),
                   delta: wp.array(dtype=wp.float32), w: wp.array(dtype=wp.float32),
                   X: wp.array(dtype=wp.vec3), BX: wp.array(dtype=wp.vec3), stress: wp.array(dtype=wp.float32)):
    # one thread a vertex: B(X)X_i and half the vertex's stress terms, in storage order
    i = wp.tid()
    xi = X[i]
    acc = wp.vec3(0.0)
    s = float(0.0)
    for k in range(offsets[i], offsets[i + 1]):
        e = xi - X[nbr[k]]
        d = wp.length(e)
        r = delta[k] - d
        s += w[k] * r * r
        if d > 0.0:
            acc += (w[k] * delta[k] / d) * e
    BX[i] = acc
    stress[i] = 0.5 * s


@wp.kernel
def _sum_partials(a: wp.array(dtype=wp.float32), partial: wp.array(dtype=wp.float64)):
    # block blk sums a[blk*B + lane + t*nb*B] (fixed order), then a tree reduction in the block
    blk, lane = wp.tid()
    n = a.shape[0]
    nb = partial.shape[0]
    B = wp.block_dim()
    s = wp.float64(0.0)
    i = blk * B + lane
    while i < n:
        s += wp.float64(a[i])
        i += nb * B
    t = wp.tile_sum(wp.tile(s))
    if lane == 0:
        partial[blk] = wp.tile_extract(t, 0)


@wp.func
def _lap_row(offsets: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32),
             wsum: float, P: wp.array(dtype=wp.vec3), i: int):
    acc = wsum * P[i]
    for k in range(offsets[i], offsets[i + 1]):
        acc -= w[k] * P[nbr[k]]
    return acc


@wp.func
def _ratio(a: wp.vec3d, b: wp.vec3d):
    # a / b column-wise, 0 where b is 0 (a converged column)
    out = wp.vec3(0.0)
    for c in range(3):
        if b[c] != wp.float64(0.0):
            out[c] = float(a[c] / b[c])
    return out


@wp.kernel
def _cg_start(offsets: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32),
              wsum: wp.array(dtype=wp.float32), pinned: wp.array(dtype=wp.int32), rhs: wp.array(dtype=wp.vec3),
              X: wp.array(dtype=wp.vec3), R: wp.array(dtype=wp.vec3), Z: wp.array(dtype=wp.vec3),
              Pold: wp.array(dtype=wp.vec3), rz: wp.array2d(dtype=wp.vec3d)):
    # R = rhs - V X, Z = R / diag(V) (pinned rows 0 throughout), P_old = 0 (the first direction is Z whatever
    # beta); block sums of r . z into both rows (the first beta is then 1, finite)
    blk, lane = wp.tid()
    n = X.shape[0]
    nb = rz.shape[1]
    B = wp.block_dim()
    s = wp.vec3d(0.0)
    i = blk * B + lane
    while i < n:
        r = wp.vec3(0.0)
        if pinned[i] == 0:
            r = rhs[i] - _lap_row(offsets, nbr, w, wsum[i], X, i)
        z = r / wsum[i]
        R[i] = r
        Z[i] = z
        Pold[i] = wp.vec3(0.0)
        s += wp.vec3d(wp.cw_mul(r, z))
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        v = wp.tile_extract(t, 0)
        rz[0, blk] = v
        rz[1, blk] = v


@wp.kernel
def _cg_apply(offsets: wp.array(dtype=wp.int32), nbr: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32),
              wsum: wp.array(dtype=wp.float32), pinned: wp.array(dtype=wp.int32), Z: wp.array(dtype=wp.vec3),
              Pold: wp.array(dtype=wp.vec3), P: wp.array(dtype=wp.vec3), Q: wp.array(dtype=wp.vec3),
              pq: wp.array2d(dtype=wp.vec3d), rz: wp.array2d(dtype=wp.vec3d), latest: int):
    # P = Z + beta P_old and Q = V P (pinned rows 0), every neighbour's P_j formed here from Z_j and P_old_j
    # (P_old is the other buffer: no thread overwrites what another reads); block sums of p . q
    blk, lane = wp.tid()
    n = Z.shape[0]
    nb = pq.shape[1]
    B = wp.block_dim()
    beta = _ratio(block_total(rz, latest), block_total(rz, 1 - latest))
    s = wp.vec3d(0.0)
    i = blk * B + lane
    while i < n:
        p = Z[i] + wp.cw_mul(beta, Pold[i])
        q = wp.vec3(0.0)
        if pinned[i] == 0:
            q = wsum[i] * p
            for k in range(offsets[i], offsets[i + 1]):
                j = nbr[k]
                q -= w[k] * (Z[j] + wp.cw_mul(beta, Pold[j]))
        P[i] = p
        Q[i] = q
        s += wp.vec3d(wp.cw_mul(p, q))
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        pq[0, blk] = wp.tile_extract(t, 0)


@wp.kernel
def _cg_update(pq: wp.array2d(dtype=wp.vec3d), rz: wp.array2d(dtype=wp.vec3d), old: int,
               wsum: wp.array(dtype=wp.float32), P: wp.array(dtype=wp.vec3), Q: wp.array(dtype=wp.vec3),
               X: wp.array(dtype=wp.vec3), R: wp.array(dtype=wp.vec3), Z: wp.array(dtype=wp.vec3)):
    # alpha = (r . z) / (p . q); X += alpha P, R -= alpha Q, Z = R / diag; block sums of r . z into row 1 - old
    blk, lane = wp.tid()
    n = P.shape[0]
    nb = pq.shape[1]
    B = wp.block_dim()
    alpha = _ratio(block_total(rz, old), block_total(pq, 0))
    s = wp.vec3d(0.0)
    i = blk * B + lane
    while i < n:
        X[i] = X[i] + wp.cw_mul(alpha, P[i])
        r = R[i] - wp.cw_mul(alpha, Q[i])
        z = r / wsum[i]
        R[i] = r
        Z[i] = z
        s += wp.vec3d(wp.cw_mul(r, z))
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        rz[1 - old, blk] = wp.tile_extract(t, 0)


# ----------------------------------------------------------------------------- host side


@functools.lru_cache(maxsize=None)
def _cl_kernel(index: int):
    import pyopencl as cl

    return cl.Kernel(opencl_program(index, "sparse_smacof.cl"), "guttman_pairs")


def _check_X(X, n: int) -> np.ndarray:
    return np.ascontiguousarray(check_points(X, n), dtype=np.float32)


class SparseGuttmanOperator:
    """The sparse Guttman pass ``X -> (B(X) X, stress(X))`` on one device, pair list uploaded once.

    Parameters
    ----------
    csr : PairCSR
    device : None or str
        ``"cpu"`` / ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``.
    tuning : SparseSmacofTuning
    """

    def __init__(self, csr: PairCSR, *, device=None, tuning: SparseSmacofTuning = SPARSE_SMACOF_DEFAULT):
        if not isinstance(csr, PairCSR):
            raise TypeError(f"csr must be a PairCSR, got {type(csr).__name__}")
        self.csr = csr
        self.n = n = csr.n
        self.tuning = tuning
        self.device = dev = resolve_device(device)
        f32 = np.float32
        if dev.is_warp:
            d = self._d = dev.warp_name
            self._off = wp.array(csr.offsets, dtype=wp.int32, device=d)
            self._nbr = wp.array(csr.nbr, dtype=wp.int32, device=d)
            self._delta = wp.array(csr.delta.astype(f32), dtype=wp.float32, device=d)
            self._w = wp.array(csr.weight.astype(f32), dtype=wp.float32, device=d)
            self._X = wp.zeros(n, dtype=wp.vec3, device=d)
            self._BX = wp.zeros(n, dtype=wp.vec3, device=d)
            self._stress = wp.zeros(n, dtype=wp.float32, device=d)
            gpu = not wp.get_device(d).is_cpu
            self._B = max(1, tuning.block_dim) if gpu else 1
            self._nb = int(min(tuning.max_reduce_blocks, max(1, -(-n // self._B))))
            self._partial = wp.zeros(self._nb, dtype=wp.float64, device=d)
        else:
            import pyopencl as cl

            ctx, self._queue, _ = opencl_context(dev.index)
            mf = cl.mem_flags

            def buf(a):
                a = np.ascontiguousarray(a)
                return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a if a.size else np.zeros(1, a.dtype))

            self._off = buf(csr.offsets)
            self._nbr = buf(csr.nbr)
            self._delta = buf(csr.delta.astype(f32))
            self._w = buf(csr.weight.astype(f32))
            self._X = cl.Buffer(ctx, mf.READ_ONLY, size=n * 12)
            self._BX = cl.Buffer(ctx, mf.WRITE_ONLY, size=n * 12)
            self._stress = cl.Buffer(ctx, mf.WRITE_ONLY, size=n * 4)
        self._cg = None

    # -- one pass -------------------------------------------------------------------------

    def _launch_pass(self):
        wp.launch(_guttman_pairs, dim=self.n,
                  inputs=[self._off, self._nbr, self._delta, self._w, self._X, self._BX, self._stress],
                  device=self._d)

    def _stress_sum(self) -> float:
        wp.launch_tiled(_sum_partials, dim=[self._nb], inputs=[self._stress, self._partial],
                        block_dim=self._B, device=self._d)
        return float(np.sum(self._partial.numpy()))

    def apply(self, X) -> tuple[np.ndarray, float]:
        """One pass: ``(B(X) X (n, 3) float64, stress(X) float)`` for a configuration ``X (n, 3)``."""
        X32 = _check_X(X, self.n)
        if self.device.is_warp:
            self._X.assign(wp.array(X32, dtype=wp.vec3, device=self._d))
            self._launch_pass()
            s = self._stress_sum()
            return self._BX.numpy().astype(np.float64), s
        import pyopencl as cl

        q = self._queue
        cl.enqueue_copy(q, self._X, X32)
        wg = self.tuning.block_dim or None
        gsz = self.n if wg is None else -(-self.n // wg) * wg
        _cl_kernel(self.device.index)(q, (gsz,), None if wg is None else (wg,), self._off, self._nbr, self._delta,
                                      self._w, self._X, self._BX, self._stress, np.int32(self.n))
        BX = np.empty((self.n, 3), np.float32)
        st = np.empty(self.n, np.float32)
        cl.enqueue_copy(q, BX, self._BX)
        cl.enqueue_copy(q, st, self._stress)
        q.finish()
        return BX.astype(np.float64), float(np.sum(st, dtype=np.float64))

    # -- device conjugate gradient ----------------------------------------------------------

    def cg_run(self, X0, pinned, *, max_iter: int, rtol: float, cg_iters: int, cg_tol: float | None = None,
               cg_max: int = 0):
        """SMACOF entirely on a Warp device: pass, then ``cg_iters`` Jacobi-PCG iterations a step.

        Parameters
        ----------
        X0 : (n, 3) array_like
            Start; rows of ``pinned`` vertices must be 0 (the caller
            translates every pair-graph component so that its pinned vertex
            sits at the origin) and stay 0.
        pinned : (n,) bool
            One vertex of every connected component of the pair graph.
        max_iter, rtol : the stopping rule ``stress(k-1) / stress(k) - 1 < rtol``
        cg_iters : int
            CG iterations a SMACOF step (warm-started at the current ``X``),
            or with ``cg_tol`` the size of a chunk (even).
        cg_tol : float or None
            ``None``: exactly ``cg_iters`` iterations a step (an inexact
            majorisation step).  Else further chunks of ``cg_iters``
            iterations until every column's preconditioned residual
            ``r . z`` has dropped by ``cg_tol^2`` from the step's start (one
            small read-back a chunk), at most ``cg_max`` iterations.
        cg_max : int

        Returns
        -------
        X : (n, 3) float64, history : list of float (stress of every configuration visited)
        """
        if not self.device.is_warp:
            raise ValueError(f"the device CG solve runs on Warp devices only, got {self.device.name}")
        if cg_iters < 1:
            raise ValueError(f"cg_iters must be >= 1, got {cg_iters}")
        if cg_tol is not None and cg_iters % 2:
            raise ValueError(f"cg_tol needs an even cg_iters (the chunks reuse the double-buffered sums), "
                             f"got {cg_iters}")
        n, d = self.n, self._d
        X32 = _check_X(X0, n)
        pinned = np.asarray(pinned, dtype=bool)
        if pinned.shape != (n,):
            raise ValueError(f"pinned must be ({n},) bool, got shape {pinned.shape}")
        if np.any(X32[pinned] != 0):
            raise ValueError("pinned vertices must start at the origin")
        if np.any(self.csr.wsum[~pinned] <= 0):
            raise ValueError("a vertex with no weighted pair must be pinned (it is its own component)")
        wsum = wp.array(np.where(pinned, 1.0, self.csr.wsum).astype(np.float32), dtype=wp.float32, device=d)
        pin = wp.array(pinned.astype(np.int32), dtype=wp.int32, device=d)
        R, Z, Q = (wp.zeros(n, dtype=wp.vec3, device=d) for _ in range(3))
        P = [wp.zeros(n, dtype=wp.vec3, device=d) for _ in range(2)]  # iteration k writes P[k % 2], reads the other
        B, nb = cg_launch_shape(n, self._B > 1, self.tuning.cg_block_dim)
        pq = wp.zeros((1, nb), dtype=wp.vec3d, device=d)
        rz = wp.zeros((2, nb), dtype=wp.vec3d, device=d)
        self._X.assign(wp.array(X32, dtype=wp.vec3, device=d))
        g = [self._off, self._nbr, self._w, wsum, pin]

        # the launches of one SMACOF step, their arguments packed once and replayed every step
        kw = {"block_dim": B, "device": d, "record_cmd": True}
        start = wp.launch_tiled(_cg_start, dim=[nb], inputs=g + [self._BX, self._X, R, Z, P[1], rz], **kw)

        # a chunk of cg_iters iterations, each the new direction with its product, then the update; with cg_tol,
        # further chunks replay the same launches and continue the same CG (cg_iters is even, so the buffers'
        # parity is where the chunk before left it)
        cmds = []
        for k in range(cg_iters):
            par = k % 2
            cmds.append(wp.launch_tiled(_cg_apply, dim=[nb], inputs=g + [Z, P[1 - par], P[par], Q, pq, rz, par], **kw))
            cmds.append(wp.launch_tiled(_cg_update, dim=[nb], inputs=[pq, rz, par, wsum, P[par], Q, self._X, R, Z],
                                        **kw))

        def rz_sum(buf):
            return np.sum(rz.numpy()[buf], axis=0)
        passes = [wp.launch(_guttman_pairs, dim=n, device=d, record_cmd=True,
                            inputs=[self._off, self._nbr, self._delta, self._w, self._X, self._BX, self._stress]),
                  wp.launch_tiled(_sum_partials, dim=[self._nb], inputs=[self._stress, self._partial],
                                  block_dim=self._B, device=d, record_cmd=True)]

        def run(cmds):
            for c in cmds:
                c.launch()

        graphs = {}
        use_graph = self.tuning.cuda_graph and not wp.get_device(d).is_cpu

        def replay(key, cmds):
            if not use_graph:
                run(cmds)
                return
            if key not in graphs:
                with wp.ScopedCapture(device=d) as cap:
                    run(cmds)
                graphs[key] = cap.graph
            wp.capture_launch(graphs[key])

        history = []
        for it in range(max_iter + 1):
            run(passes)
            s = float(np.sum(self._partial.numpy()))
            history.append(s)
            if it == max_iter or s <= 0.0 or (it > 0 and history[-2] / s - 1.0 < rtol):
                break
            if cg_tol is None:
                replay("step", [start] + cmds)
                continue
            # iterate until the preconditioned residual r . z of every column has dropped by cg_tol^2
            start.launch()
            rz0 = rz_sum(0)
            replay("chunk", cmds)
            done = cg_iters
            while done < cg_max and not np.all(rz_sum(0) <= cg_tol * cg_tol * rz0):
                replay("chunk", cmds)
                done += cg_iters
        return self._X.numpy().astype(np.float64), history
