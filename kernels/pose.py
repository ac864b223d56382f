"""Projected-area scores of many rotations in one launch (CM-BOF rectilinearity search).

The rectilinearity pose search (:mod:`canonforms.retrieval.pose`) scores
hundreds of rotations ``R`` at a time by the total projected face area

    ``s[r] = sum_f sum_a |N[f] . R[r, a, :]|``

of the area-weighted face normals ``N (m, 3)``.  :class:`ProjectedAreaScorer`
keeps ``N`` (float32) on the device, uploaded once per mesh, and evaluates
all ``k`` rotations of a call in one launch: one thread block (work-group) per
rotation strides over the faces, each thread accumulating ``|p_x| + |p_y| +
|p_z|`` in float64, then a tree reduction in shared/local memory; no atomics,
so the result is deterministic for a given device.

Arithmetic matches numpy's ``_scores`` (retrieval/pose.py, many-rotation
branch): the rotations are rounded to float32, each projection is
``(x * R[a, 0] + y * R[a, 1]) + z * R[a, 2]`` in float32 *without* fused
multiply-adds (Warp module option ``fuse_fp=False``; ``#pragma OPENCL
FP_CONTRACT OFF``), so every ``|p|`` is bitwise the float32 value numpy
computes; only the float64 summation order differs (relative difference of
order 1e-15).  On an OpenCL device without fp64 the sums are double-float
pairs (``hi + lo`` floats with error-free TwoSum additions), returned as
``float64(hi) + float64(lo)``: relative error of order 1e-13, not 1e-16.
numpy's few-rotation branch (``3 k <= 48``) uses a BLAS product, which may
fuse and reorder the three products: there the agreement is to float32
rounding of each projection (relative ~1e-7 at most, far less on average).

Warp's CPU backend runs tile launches with one thread per block, so there
each rotation is one sequential loop over the faces; that single pass
beats numpy's broadcast products, which make several passes over the faces,
so it is the host default too (``retrieval.rectilinearity._use_device_scorer``).
"""

from __future__ import annotations

import numpy as np

from .device import Device, opencl_context, opencl_has_fp64, opencl_program, resolve_device, warp

__all__ = ["ProjectedAreaScorer", "projected_area_scores"]

wp = warp()

# numpy-identical float32 products: no fused multiply-add contraction in this module
wp.set_module_options({"enable_backward": False, "fuse_fp": False})

#: threads per rotation (block / work-group size) on GPUs; a power of two for the tree reduction
BLOCK = 256
#: work-group size on OpenCL CPU devices (PoCL): fewer, longer work-items are cheaper there
CPU_GROUP = 16


@wp.kernel
def _scores_kernel(
    N: wp.array(dtype=wp.vec3f),
    start: int,
    stop: int,
    M: wp.array(dtype=wp.float32, ndim=2),
    out: wp.array(dtype=wp.float64),
):
    r, lane = wp.tid()
    nb = wp.block_dim()
    a00, a01, a02 = M[r, 0], M[r, 1], M[r, 2]
    a10, a11, a12 = M[r, 3], M[r, 4], M[r, 5]
    a20, a21, a22 = M[r, 6], M[r, 7], M[r, 8]
    acc = wp.float64(0.0)
    f = start + lane
    while f < stop:
        n = N[f]
        # (x a + y b) + z c, as numpy's three broadcast multiply-adds round it
        p0 = n[0] * a00 + n[1] * a01 + n[2] * a02
        p1 = n[0] * a10 + n[1] * a11 + n[2] * a12
        p2 = n[0] * a20 + n[1] * a21 + n[2] * a22
        acc += wp.float64(wp.abs(p0)) + wp.float64(wp.abs(p1)) + wp.float64(wp.abs(p2))
        f += nb
    s = wp.tile_sum(wp.tile(acc))
    wp.tile_store(out, s, offset=r)


def _check_normals(N) -> np.ndarray:
    try:
        A = np.asarray(N)
    except Exception as exc:  # ragged lists etc.
        raise ValueError(f"N must be an (m, 3) float array: {exc}") from None
    if A.ndim != 2 or A.shape[1] != 3 or A.shape[0] < 1:
        raise ValueError(f"N must be an (m, 3) array with m >= 1, got shape {A.shape}")
    if not np.issubdtype(A.dtype, np.number) or np.iscomplexobj(A):
        raise ValueError(f"N must be real numbers, got dtype {A.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported below, as a ValueError
        A = np.ascontiguousarray(A, dtype=np.float32)
    if not np.all(np.isfinite(A)):
        raise ValueError("N has non-finite entries (NaN or inf, possibly after rounding to float32)")
    if A.shape[0] >= 2**31:
        raise ValueError(f"N has {A.shape[0]} rows; at most 2**31 - 1 are supported")
    return A


def _check_rotations(R) -> np.ndarray:
    try:
        A = np.asarray(R, dtype=np.float64)
    except Exception as exc:
        raise ValueError(f"R must be a (k, 3, 3) float array: {exc}") from None
    if A.ndim == 2:
        A = A[None]
    if A.ndim != 3 or A.shape[1:] != (3, 3) or A.shape[0] < 1:
        raise ValueError(f"R must be (k, 3, 3) with k >= 1 (or one (3, 3)), got shape {np.shape(R)}")
    if not np.all(np.isfinite(A)):
        raise ValueError("R has non-finite entries (NaN or inf)")
    # rounded to float32 as numpy's _scores does (R.astype(N.dtype))
    return np.ascontiguousarray(A.reshape(-1, 9), dtype=np.float32)


class ProjectedAreaScorer:
    """Area-weighted face vectors held on a device; projected-area scores of many rotations a call.

    Parameters
    ----------
    N : (m, 3) float32
        Area-weighted face normals (any real dtype; rounded to float32 once,
        uploaded once).
    device : str or Device, optional
        ``"cuda:i"``, ``"cpu"`` (Warp CPU) or ``"opencl:i"``; resolved by
        :func:`canonforms.kernels.device.resolve_device`.
    fp64 : bool, optional
        OpenCL only: accumulate in double (default where the device has fp64)
        or in double-float pairs of floats (``False``; the path of devices
        without fp64, selectable for testing).

    Raises
    ------
    ValueError
        ``N`` is not a non-empty finite ``(m, 3)`` array, or ``fp64=True`` on
        an OpenCL device without it.
    """

    def __init__(self, N, device=None, *, fp64: bool | None = None):
        self._N = _check_normals(N)
        self.m = int(self._N.shape[0])
        self.device: Device = resolve_device(device)
        if self.device.is_warp:
            if fp64 is False:
                raise ValueError("fp64=False applies to OpenCL devices only (Warp always has float64)")
            self.fp64 = True
            self._Nd = wp.array(self._N, dtype=wp.vec3f, device=self.device.warp_name)
        else:
            import pyopencl as cl

            has = opencl_has_fp64(self.device.index)
            if fp64 and not has:
                raise ValueError(f"{self.device.name} has no fp64 support; pass fp64=False or None")
            self.fp64 = has if fp64 is None else bool(fp64)
            ctx, self._queue, _ = opencl_context(self.device.index)
            self._group = CPU_GROUP if self.device.is_cpu else BLOCK
            prg = opencl_program(self.device.index, "pose.cl", USE_FP64=int(self.fp64), WG=self._group)
            self._kernel = cl.Kernel(prg, "projected_area_scores")
            self._ctx = ctx
            self._Nd = cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=self._N)

    def scores(self, R, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Projected areas of the faces ``start:stop`` under each rotation.

        Parameters
        ----------
        R : (k, 3, 3) float64
            Rotations (rows the new axes; any real matrices are accepted),
            rounded to float32 as numpy's ``_scores`` does.  ``(3, 3)`` is one
            rotation.
        start, stop : int
            Face range (``stop=None``: to the end), so that several face sets
            of one mesh share one upload.

        Returns
        -------
        s : (k,) float64
            ``sum_{f in start:stop} sum_a |N[f] . R[r, a, :]|``.

        Raises
        ------
        ValueError
            Bad shape, non-finite entries, or an empty / out-of-range face range.
        """
        M = _check_rotations(R)
        stop = self.m if stop is None else int(stop)
        start = int(start)
        if not 0 <= start < stop <= self.m:
            raise ValueError(f"face range {start}:{stop} must be non-empty and within 0:{self.m}")
        k = M.shape[0]
        if self.device.is_warp:
            name = self.device.warp_name
            Md = wp.array(M, dtype=wp.float32, device=name)
            out = wp.empty(k, dtype=wp.float64, device=name)
            wp.launch_tiled(_scores_kernel, dim=[k], inputs=[self._Nd, start, stop, Md, out],
                            block_dim=BLOCK, device=name)
            return out.numpy()  # synchronises
        import pyopencl as cl

        mf = cl.mem_flags
        Md = cl.Buffer(self._ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=M)
        host = np.empty(k if self.fp64 else 2 * k, dtype=np.float64 if self.fp64 else np.float32)
        out = cl.Buffer(self._ctx, mf.WRITE_ONLY, size=host.nbytes)
        g = self._group
        self._kernel(self._queue, (k * g,), (g,), self._Nd, np.int32(start), np.int32(stop), Md, out)
        cl.enqueue_copy(self._queue, host, out)
        self._queue.finish()
        if self.fp64:
            return host
        pair = host.reshape(k, 2).astype(np.float64)
        return pair[:, 0] + pair[:, 1]


def projected_area_scores(N, R, device=None) -> np.ndarray:
    """One-shot :meth:`ProjectedAreaScorer.scores` (uploads ``N`` each call).

    Parameters
    ----------
    N : (m, 3) float32
    R : (k, 3, 3) float64
    device : str, optional

    Returns
    -------
    s : (k,) float64
    """
    return ProjectedAreaScorer(N, device).scores(R)
