"""Dense block mat-vec ``Y = A @ X`` and elementwise squaring (NVIDIA Warp + OpenCL twin).

Data: a dense matrix ``A (r, n) float32`` resident on the device (for
classical scaling the squared geodesic matrix, r = n) and a thin block
``X (n, m) float32`` with ``1 <= m <= 16`` columns.

:func:`_block_matvec_rows` makes one pass over ``A`` per call whatever
``m``: ``X`` is padded on the host to a width ``W`` of 4, 8 or 16 columns
(a Warp vector type, so each ``x_j`` is one register load), a thread block of
``BLOCK`` threads owns ``ROWS = 2`` consecutive rows, thread ``t`` visits
columns ``t, t + BLOCK, ...`` (coalesced reads of each row; each ``x_j``
serves both rows).

Accuracy: every thread keeps Kahan-compensated float32 partial sums, the
block combines its ``BLOCK`` partials by a float32 tree reduction
(``wp.tile_sum``; a local-memory tree in OpenCL).  The error of
``Y_ic`` is then at most about ``(2 + log2(BLOCK)) * 2^-24 * sum_j |a_ij x_jc|``
(Kahan part ~2 u independent of the row length, 8 tree levels ~8 u); on
the Warp CPU the block is one thread (``wp.block_dim() == 1``), which walks
the whole row with one Kahan sum (~2 u).  Measured against float64 numpy (tests/test_dense.py
asserts < ``2e-6 * max_i sum_j |a_ij x_jc|`` on every backend): at most
5e-8 of that scale on the Warp CPU and PoCL, n up to 1030, and below 1e-6 for
a 20,000-term row of positive terms.

Kernels do not allocate or validate; :class:`DeviceMatrix`,
:func:`block_matvec` and :func:`square` do.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ._reduce import kahan_add
from .device import opencl_context, opencl_program, resolve_device, warp

wp = warp()
# no gradients through these kernels: skip the adjoints (halves compile time)
wp.set_module_options({"enable_backward": False})

__all__ = ["BLOCK", "MAX_COLUMNS", "DeviceMatrix", "block_matvec", "square"]

#: threads per block on CUDA (work-items per work-group in OpenCL)
BLOCK = 256
#: rows of A a block owns (each x_j loaded once serves ROWS rows)
ROWS = wp.constant(2)
#: widest X a call takes
MAX_COLUMNS = 16
_WIDTHS = (4, 8, 16)

_vec4 = wp.types.vector(length=4, dtype=wp.float32)
_vec8 = wp.types.vector(length=8, dtype=wp.float32)
_vec16 = wp.types.vector(length=16, dtype=wp.float32)
_VEC = {4: _vec4, 8: _vec8, 16: _vec16}


@wp.kernel
def _block_matvec_rows(A: wp.array2d(dtype=wp.float32), squared: int, X: wp.array(dtype=Any),
                       Y: wp.array(dtype=Any)):
    # Y[i] = sum_j A[i, j] X[j] (squared != 0: sum_j A[i, j]^2 X[j]) for the ROWS rows of this block
    blk, lane = wp.tid()
    r = A.shape[0]
    n = A.shape[1]
    stride = wp.block_dim()
    i0 = blk * ROWS
    # a last odd row is computed twice and written once
    r0 = wp.min(i0, r - 1)
    r1 = wp.min(i0 + 1, r - 1)
    z = X[0] * wp.float32(0.0)
    s0 = z
    c0 = z
    s1 = z
    c1 = z
    j = lane
    while j < n:
        xj = X[j]
        a0 = A[r0, j]
        a1 = A[r1, j]
        if squared != 0:
            a0 = a0 * a0
            a1 = a1 * a1
        s0, c0 = kahan_add(s0, c0, a0 * xj)
        s1, c1 = kahan_add(s1, c1, a1 * xj)
        j += stride
    t0 = wp.tile_sum(wp.tile(s0 - c0, preserve_type=True))
    t1 = wp.tile_sum(wp.tile(s1 - c1, preserve_type=True))
    if lane == 0:
        Y[i0] = wp.tile_extract(t0, 0)
        if i0 + 1 < r:
            Y[i0 + 1] = wp.tile_extract(t1, 0)


for _w, _vt in _VEC.items():
    wp.overload(_block_matvec_rows, {"X": wp.array(dtype=_vt), "Y": wp.array(dtype=_vt)})


@wp.kernel
def _square_into(A: wp.array2d(dtype=wp.float32), out: wp.array2d(dtype=wp.float32),
                 flags: wp.array(dtype=wp.int32), stats: wp.array(dtype=wp.float32)):
    # out = A * A (out may be A); flags[0] counts entries that are NaN, inf or negative,
    # stats[0] is the largest |A_ii| (the atomics run only on the rare bad entries and the diagonal)
    i, j = wp.tid()
    v = A[i, j]
    if not (v >= 0.0 and v <= 3.0e38):
        wp.atomic_add(flags, 0, 1)
    if i == j:
        wp.atomic_max(stats, 0, wp.abs(v))
    out[i, j] = v * v


# ----------------------------------------------------------------------------- launchers


def _width(m: int) -> int:
    for w in _WIDTHS:
        if m <= w:
            return w
    raise ValueError(f"X may have at most {MAX_COLUMNS} columns, got {m}")


@functools.lru_cache(maxsize=None)
def _cl_kernels(index: int, width: int) -> dict:
    # one Kernel object per name: pyopencl builds a new one on every attribute access
    import pyopencl as cl

    prg = opencl_program(index, "dense.cl", ROWS=int(ROWS), WIDTH=int(width), MAX_WG=BLOCK)
    return {name: cl.Kernel(prg, name) for name in ("block_matvec_rows", "square_into")}


class DeviceMatrix:
    """A dense float32 matrix resident on a device, multiplied by thin blocks many times.

    Parameters
    ----------
    A : (r, n) array_like or warp.array2d of float32
        Copied to the device once as float32; a float32 ``warp.array`` on the
        target Warp device is used as it is (not copied, not modified unless
        :meth:`square_` is called).
    device : None or str
        ``"cpu"`` / ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``; None follows ``A``.

    Attributes
    ----------
    shape : (int, int)
    device : Device
    owned : bool
        Whether the device buffer was allocated here (squaring it in place
        then touches no caller data).
    """

    def __init__(self, A, *, device=None):
        self.device = dev = resolve_device(device, like=A)
        if isinstance(A, wp.array):
            if A.ndim != 2 or A.dtype != wp.float32:
                raise ValueError(f"A must be a 2-D float32 warp.array, got ndim {A.ndim} dtype {A.dtype}")
            if not dev.is_warp or str(A.device) != dev.warp_name:
                raise ValueError(f"A lives on {A.device}, device is {dev.name}: copy it with .numpy() first")
            if not A.is_contiguous:
                raise ValueError("A must be a contiguous warp.array")
            self.shape = tuple(int(s) for s in A.shape)
            self._A = A
            self.owned = False
        else:
            A32 = np.asarray(A)
            if A32.ndim != 2:
                raise ValueError(f"A must be a 2-D (r, n) matrix, got shape {A32.shape}")
            if A32.dtype.kind not in "fiu" or A32.dtype == np.bool_:
                raise ValueError(f"A must be real, got dtype {A32.dtype}")
            A32 = np.ascontiguousarray(A32, dtype=np.float32)
            self.shape = A32.shape
            if dev.is_warp:
                self._A = wp.array(A32, dtype=wp.float32, device=dev.warp_name)
            else:
                import pyopencl as cl

                ctx, self._queue, _ = opencl_context(dev.index)
                mf = cl.mem_flags
                self._A = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=A32)
            self.owned = True
        if min(self.shape) < 1:
            raise ValueError(f"A must be non-empty, got shape {self.shape}")
        if dev.is_opencl:
            self._queue = opencl_context(dev.index)[1]

    @property
    def array(self):
        """The device buffer: a ``warp.array`` or a ``pyopencl.Buffer``."""
        return self._A

    def matmul(self, X, *, squared: bool = False) -> np.ndarray:
        """``A @ X`` (``squared``: ``(A * A) @ X``) in one pass over ``A``.

        Parameters
        ----------
        X : (n, m) or (n,) array_like, m <= 16
        squared : bool
            Square each entry as it is read (Warp devices): the product with
            ``A * A`` without a squared copy of ``A`` (the same float32 value
            of ``a_ij^2`` that :meth:`square_` would store).

        Returns
        -------
        Y : (r, m) or (r,) float64
            Computed in float32 with compensated sums (see the module docstring).
        """
        X = np.asarray(X)
        vec = X.ndim == 1
        if vec:
            X = X[:, None]
        r, n = self.shape
        if X.ndim != 2 or X.shape[0] != n:
            raise ValueError(f"X must be ({n}, m) or ({n},), got shape {X.shape}")
        m = X.shape[1]
        if m < 1:
            raise ValueError("X must have at least one column")
        if not np.all(np.isfinite(X)):
            raise ValueError("X contains NaN/inf")
        w = _width(m)
        Xp = np.zeros((n, w), np.float32)
        Xp[:, :m] = X
        nblk = (r + ROWS - 1) // ROWS
        dev = self.device
        if dev.is_warp:
            d = dev.warp_name
            Xd = wp.array(Xp, dtype=_VEC[w], device=d)
            Yd = wp.empty(r, dtype=_VEC[w], device=d)
            wp.launch_tiled(_block_matvec_rows, dim=[nblk], inputs=[self._A, int(bool(squared)), Xd, Yd],
                            block_dim=BLOCK, device=d)
            Y = Yd.numpy().reshape(r, w)  # numpy() synchronises
        else:
            import pyopencl as cl

            if squared:
                raise ValueError("matmul(squared=True) runs on Warp devices; on OpenCL call square_() first")
            ctx, queue, cdev = opencl_context(dev.index)
            # the tree reduction needs a power of two within the device's limit
            wg = 1 << (int(min(BLOCK, cdev.max_work_group_size)).bit_length() - 1)
            mf = cl.mem_flags
            Xd = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=Xp)
            Yd = cl.Buffer(ctx, mf.WRITE_ONLY, size=r * w * 4)
            _cl_kernels(dev.index, w)["block_matvec_rows"](queue, (nblk * wg,), (wg,), self._A, Xd, Yd,
                                                         np.int32(r), np.int32(n))
            Y = np.empty((r, w), np.float32)
            cl.enqueue_copy(queue, Y, Yd)
            queue.finish()
        Y = Y[:, :m].astype(np.float64)
        return Y[:, 0] if vec else Y

    def square_(self, *, in_place: bool | None = None) -> tuple["DeviceMatrix", int, float]:
        """The elementwise square ``A * A`` on the device.

        Parameters
        ----------
        in_place : bool, optional
            Overwrite this matrix's buffer (default: only when it was
            allocated here, so a caller's ``warp.array`` is never changed).

        Returns
        -------
        S : DeviceMatrix
            ``self`` when squared in place, else a new device matrix.
        n_bad : int
            Entries of ``A`` that were NaN, infinite or negative.
        max_abs_diag : float
            ``max_i |A_ii|`` over the leading square block of ``A``.
        """
        if in_place is None:
            in_place = self.owned
        r, n = self.shape
        dev = self.device
        if dev.is_warp:
            d = dev.warp_name
            out = self._A if in_place else wp.empty((r, n), dtype=wp.float32, device=d)
            flags = wp.zeros(1, dtype=wp.int32, device=d)
            stats = wp.zeros(1, dtype=wp.float32, device=d)
            wp.launch(_square_into, dim=(r, n), inputs=[self._A, out, flags, stats], device=d)
            n_bad = int(flags.numpy()[0])
            diag = float(stats.numpy()[0])
        else:
            import pyopencl as cl

            ctx, queue, _ = opencl_context(dev.index)
            mf = cl.mem_flags
            out = self._A if in_place else cl.Buffer(ctx, mf.READ_WRITE, size=r * n * 4)
            fl = np.zeros(2, np.int32)
            fbuf = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=fl)
            _cl_kernels(dev.index, 4)["square_into"](queue, (r * n,), None, self._A, out, np.int32(n), fbuf)
            cl.enqueue_copy(queue, fl, fbuf)
            queue.finish()
            n_bad = int(fl[0])
            # the diagonal's largest |A_ii| travels as the bits of a non-negative float (ordered like ints)
            diag = float(fl[1:2].view(np.float32)[0])
        if in_place:
            return self, n_bad, diag
        S = DeviceMatrix.__new__(DeviceMatrix)
        S.device, S.shape, S._A, S.owned = dev, (r, n), out, True
        if dev.is_opencl:
            S._queue = self._queue
        return S, n_bad, diag

    def numpy(self) -> np.ndarray:
        """The matrix copied back to the host, ``(r, n) float32``."""
        if self.device.is_warp:
            return self._A.numpy()
        import pyopencl as cl

        out = np.empty(self.shape, np.float32)
        cl.enqueue_copy(self._queue, out, self._A)
        self._queue.finish()
        return out


def block_matvec(A, X, *, device=None) -> np.ndarray:
    """``Y = A @ X`` for a dense float32 ``A (r, n)`` on ``device`` and ``X (n, m)``, ``m <= 16``.

    A one-off convenience (uploads ``A`` each call unless it is a
    ``warp.array`` already); keep a :class:`DeviceMatrix` for repeated products.

    Returns
    -------
    Y : (r, m) float64
    """
    return DeviceMatrix(A, device=device).matmul(X)


def square(A, *, device=None) -> np.ndarray:
    """Elementwise ``A * A`` computed on ``device`` (float32), returned to the host.

    Returns
    -------
    S : (r, n) float32
    """
    S, _, _ = DeviceMatrix(A, device=device).square_()
    return S.numpy()
