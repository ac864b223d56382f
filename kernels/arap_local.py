"""The as-rigid-as-possible local step on a device: per-vertex best rotations and the global step's right-hand side.

For rest positions ``V (n, 3)``, current positions ``X (n, 3)`` and a
symmetric weighted graph (CSR: row ``i`` lists every neighbour ``j`` of
``i`` with the weight ``w_ij``; each edge appears in both rows), one call of
:meth:`ArapLocalStep.rhs` computes, per vertex, in two gathers:

1. the covariance ``S_i = sum_j w_ij (x_i - x_j)(v_i - v_j)^T`` and the
   rotation ``R_i`` maximising ``tr(R_i^T S_i)`` by Horn's quaternion method
   (Horn 1987): the unit quaternion of ``R_i`` is the top eigenvector of the
   symmetric 4 x 4 matrix ``N(S_i)``; ``N + sigma I`` with
   ``sigma = 2 ||S_i||_F`` (positive semi-definite, so the top eigenvalue
   dominates) is raised to the power ``2**8`` by eight squarings, each
   renormalised by its largest entry, and applied to the previous call's
   quaternion plus ``1e-3 (0.5, 0.3, 0.2, 0.1)`` (a generic component: a start
   exactly orthogonal to the top eigenvector would stay there).  The result
   is always a proper rotation; where the two top eigenvalues nearly
   coincide (the rotation is then nearly undetermined) it leans toward the
   previous one.  The quaternion is kept on the device for the next call.
2. ``b_i = sum_j w_ij (R_i + R_j)(v_i - v_j) / 2``, the right-hand side of
   the ARAP global step ``L X = b`` (Sorkine & Alexa 2007).

The same arithmetic, vectorised in numpy, is
:func:`canonforms.canon.unfold_global.best_rotations` with the assembly in
:func:`canonforms.canon.unfold_global.arap_edges_local_global`: the reference
of the tests.  Everything runs in float64 (the global step's sparse solve is
float64 on the host); results agree with the numpy reference to about
``1e-12`` relative (the sums run in a different order).  OpenCL twin:
``kernels/cl/arap_local.cl`` (needs ``cl_khr_fp64``).

Kernels do not allocate or validate; :class:`ArapLocalStep` does.
"""

from __future__ import annotations

import functools

import numpy as np

from ._mesh_input import check_csr
from .sparse_pairs import check_points
from .device import BackendUnavailableError, opencl_context, opencl_has_fp64, opencl_program, resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["SQUARINGS", "ArapLocalStep"]

#: squarings of the shifted Horn matrix: the power ``2**SQUARINGS`` it is raised to
SQUARINGS = 8


@wp.func
def _max_abs(B: wp.mat44d):
    m = wp.float64(0.0)
    for a in range(4):
        for c in range(4):
            m = wp.max(m, wp.abs(B[a, c]))
    return m


@wp.kernel
def _rotations(X: wp.array(dtype=wp.vec3d), V: wp.array(dtype=wp.vec3d), rowptr: wp.array(dtype=wp.int32),
               col: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float64), q: wp.array(dtype=wp.vec4d),
               R: wp.array(dtype=wp.mat33d)):
    # S_i = sum_j w_ij (x_i - x_j)(v_i - v_j)^T; R_i by Horn's method, warm-started from q_i (updated in place)
    i = wp.tid()
    xi = X[i]
    vi = V[i]
    S = wp.mat33d()
    for k in range(rowptr[i], rowptr[i + 1]):
        j = col[k]
        S = S + w[k] * wp.outer(xi - X[j], vi - V[j])
    # Horn's sums are rest times current: M = S^T, so xy = M[0, 1] = S[1, 0] and so on
    xx = S[0, 0]
    yx = S[0, 1]
    zx = S[0, 2]
    xy = S[1, 0]
    yy = S[1, 1]
    zy = S[1, 2]
    xz = S[2, 0]
    yz = S[2, 1]
    zz = S[2, 2]
    sigma = wp.float64(2.0) * wp.sqrt(wp.ddot(S, S))
    B = wp.mat44d(xx + yy + zz + sigma, yz - zy, zx - xz, xy - yx,
                  yz - zy, xx - yy - zz + sigma, xy + yx, zx + xz,
                  zx - xz, xy + yx, -xx + yy - zz + sigma, yz + zy,
                  xy - yx, zx + xz, yz + zy, -xx - yy + zz + sigma)
    for _ in range(SQUARINGS):
        B = B @ B
        B = B * (wp.float64(1.0) / wp.max(_max_abs(B), wp.float64(1.0e-300)))
    g = q[i] + wp.vec4d(wp.float64(5.0e-4), wp.float64(3.0e-4), wp.float64(2.0e-4), wp.float64(1.0e-4))
    p = B @ g
    nq = wp.length(p)
    if nq > wp.float64(0.0):
        p = p / nq
    else:
        p = wp.vec4d(wp.float64(1.0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    q[i] = p
    qw = p[0]
    qx = p[1]
    qy = p[2]
    qz = p[3]
    two = wp.float64(2.0)
    R[i] = wp.mat33d(qw * qw + qx * qx - qy * qy - qz * qz, two * (qx * qy - qw * qz), two * (qx * qz + qw * qy),
                     two * (qx * qy + qw * qz), qw * qw - qx * qx + qy * qy - qz * qz, two * (qy * qz - qw * qx),
                     two * (qx * qz - qw * qy), two * (qy * qz + qw * qx), qw * qw - qx * qx - qy * qy + qz * qz)


@wp.kernel
def _rhs(V: wp.array(dtype=wp.vec3d), rowptr: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32),
         w: wp.array(dtype=wp.float64), R: wp.array(dtype=wp.mat33d), b: wp.array(dtype=wp.vec3d)):
    # b_i = sum_j w_ij (R_i + R_j)(v_i - v_j) / 2
    i = wp.tid()
    vi = V[i]
    Ri = R[i]
    acc = wp.vec3d()
    for k in range(rowptr[i], rowptr[i + 1]):
        j = col[k]
        acc = acc + (wp.float64(0.5) * w[k]) * ((Ri + R[j]) @ (vi - V[j]))
    b[i] = acc


@functools.cache
def _cl_kernels(index: int) -> dict:
    import pyopencl as cl

    prg = opencl_program(index, "arap_local.cl", SQUARINGS=SQUARINGS)
    return {name: cl.Kernel(prg, name) for name in ("rotations", "rhs")}


class ArapLocalStep:
    """The ARAP local step of one weighted graph resident on a device; see the module docstring.

    Parameters
    ----------
    V : (n, 3) array_like
        Rest positions.
    rowptr, col : (n + 1,), (K,) int
        Symmetric CSR of the graph (every edge in both rows, no self-loops).
    w : (K,) float
        The weight of each entry of ``col`` (finite; equal at both ends of an edge).
    device : None or str
        ``"cpu"`` / ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"`` (needs ``cl_khr_fp64``).

    Notes
    -----
    The quaternions start at the identity and each :meth:`rhs` call starts
    from the previous call's.
    """

    def __init__(self, V, rowptr, col, w, *, device=None):
        self.device = dev = resolve_device(device)
        V = np.asarray(V)
        if V.ndim != 2 or V.shape[1] != 3 or len(V) < 1:
            raise ValueError(f"V must be (n, 3) with n >= 1, got shape {V.shape}")
        n = self.n = len(V)
        V = np.ascontiguousarray(check_points(V, n, "V"), dtype=np.float64)
        rowptr, col = check_csr(rowptr, col, n, "graph")
        w = np.asarray(w)
        if w.shape != col.shape or w.dtype.kind not in "fiu":
            raise ValueError(f"w must be a real ({len(col)},) array, got {w.dtype} {w.shape}")
        w = np.ascontiguousarray(w, dtype=np.float64)
        if not np.all(np.isfinite(w)):
            raise ValueError("w contains NaN/inf")
        q0 = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))
        if dev.is_warp:
            d = dev.warp_name
            self._V = wp.array(V, dtype=wp.vec3d, device=d)
            self._G = [wp.array(rowptr, device=d), wp.array(col, device=d), wp.array(w, device=d)]
            self._X = wp.empty(n, dtype=wp.vec3d, device=d)
            self._q = wp.array(q0, dtype=wp.vec4d, device=d)
            self._R = wp.empty(n, dtype=wp.mat33d, device=d)
            self._b = wp.empty(n, dtype=wp.vec3d, device=d)
        else:
            import pyopencl as cl

            if not opencl_has_fp64(dev.index):
                raise BackendUnavailableError(f"{dev.name} has no double precision (cl_khr_fp64), which the ARAP"
                                              " local step needs; use a Warp device or the host path")
            ctx, self._queue, _ = opencl_context(dev.index)
            self._k = _cl_kernels(dev.index)
            mf = cl.mem_flags

            def buf(a, flags=mf.READ_ONLY):
                a = np.ascontiguousarray(a)
                return cl.Buffer(ctx, flags | mf.COPY_HOST_PTR, hostbuf=a if a.size else np.zeros(1, a.dtype))

            self._V = buf(V)
            self._G = [buf(rowptr), buf(col), buf(w)]
            self._X = cl.Buffer(ctx, mf.READ_WRITE, size=V.nbytes)
            self._q = buf(q0, mf.READ_WRITE)
            self._R = cl.Buffer(ctx, mf.READ_WRITE, size=9 * 8 * n)
            self._b = cl.Buffer(ctx, mf.READ_WRITE, size=V.nbytes)

    def rhs(self, X) -> np.ndarray:
        """The rotations of ``X`` (kept for the next call) and the global step's ``b``, ``(n, 3) float64``."""
        n = self.n
        X = np.ascontiguousarray(check_points(X, n, "X"), dtype=np.float64)
        if self.device.is_warp:
            d = self.device.warp_name
            self._X.assign(X)
            wp.launch(_rotations, dim=n, inputs=[self._X, self._V, *self._G, self._q, self._R], device=d)
            wp.launch(_rhs, dim=n, inputs=[self._V, *self._G, self._R, self._b], device=d)
            return self._b.numpy().reshape(n, 3).astype(np.float64, copy=False)
        import pyopencl as cl

        q, k = self._queue, self._k
        cl.enqueue_copy(q, self._X, X)
        k["rotations"](q, (n,), None, self._X, self._V, *self._G, self._q, self._R, np.int32(n))
        k["rhs"](q, (n,), None, self._V, *self._G, self._R, self._b, np.int32(n))
        out = np.empty((n, 3), np.float64)
        cl.enqueue_copy(q, out, self._b)
        q.finish()
        return out

    def rotations(self) -> tuple[np.ndarray, np.ndarray]:
        """The last call's rotations ``(n, 3, 3)`` and unit quaternions ``(n, 4)`` ``(w, x, y, z)``."""
        if self.device.is_warp:
            return (self._R.numpy().reshape(self.n, 3, 3).astype(np.float64),
                    self._q.numpy().reshape(self.n, 4).astype(np.float64))
        import pyopencl as cl

        R = np.empty((self.n, 3, 3), np.float64)
        qv = np.empty((self.n, 4), np.float64)
        cl.enqueue_copy(self._queue, R, self._R)
        cl.enqueue_copy(self._queue, qv, self._q)
        self._queue.finish()
        return R, qv
