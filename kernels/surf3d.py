"""3D SURF on a voxel grid: integral volume, box-filter Hessian responses, 4-D non-maximum
suppression with sub-sample refinement (NVIDIA Warp; the response kernel has an OpenCL twin,
``kernels/cl/surf3d.cl``).  Keypoint frames and Haar-wavelet descriptors are in
:mod:`canonforms.kernels.surf3d_describe` (re-exported here).

Data
----
A density grid ``A (N, N, N)`` indexed ``[ix, iy, iz]`` (here the surface area a
voxel, :mod:`canonforms.kernels.voxel`, scaled by ``1 / h^2``), its integral
volume ``I (N+1)^3 float64`` with ``I[x, y, z] = sum_{i<x, j<y, k<z} A[i, j, k]``
(flattened, ``z`` fastest), so that the sum over the half-open voxel box
``[x0, x1) x [y0, y1) x [z0, z1)`` is the 8-corner inclusion-exclusion of ``I``;
corners are clamped to ``[0, N]``, which clips a box to the grid (the density
is zero outside it).

Box filters (the 3-D extension of Bay et al. 2008's 9 x 9 SURF filters) of odd
size ``L`` (a multiple of 3), lobe ``l = L / 3``, centred on voxel ``c``:

* ``Dxx = B(whole) - 3 B(middle)``: ``whole`` spans ``x in [c - (L-1)/2, c + (L-1)/2]``
  and ``y, z in [c - (l-1), c + (l-1)]`` (inclusive), ``middle`` the same with
  ``x in [c - (l-1)/2, c + (l-1)/2]``: weights ``+1, -2, +1`` along ``x``, so
  ``Dxx`` is proportional to ``+d^2/dx^2`` (negative at a bright blob).
  ``Dyy``, ``Dzz`` permute the axes.
* ``Dxy = B(++) + B(--) - B(+-) - B(-+)``: four ``l x l`` squares in ``(x, y)``
  at ``[c+1, c+l]`` / ``[c-l, c-1]`` (a one-voxel gap on the centre lines),
  spanning ``z in [c - (l-1), c + (l-1)]``.  ``Dxz``, ``Dyz`` permute.

Every response is divided by ``L^3`` (scale normalisation: the box filters then
approximate ``sigma^2`` times the Gaussian second derivatives, ``sigma = 1.2 L / 9``
voxels).  The saliency is the magnitude of the weighted determinant

    det = Dxx Dyy Dzz + 2 w^3 Dxy Dxz Dyz - w^2 (Dxx Dyz^2 + Dyy Dxz^2 + Dzz Dxy^2)

with ``w^2 = 0.8330`` and ``w^3 = 0.7603`` (``w = 0.9127``, the 3-D counterpart of
SURF's 0.9: each mixed response is weighted by ``w``, so the squared terms carry
``w^2`` and the triple product ``w^3``; ``0.8330^{3/2} = 0.7603``).  A bright 3-D
blob has three negative eigenvalues, so its determinant is negative: the
magnitude keeps blobs and cavities alike.

Responses are evaluated on a sample lattice of ``n^3`` points, centre
``c = i * step + step // 2`` along each axis, for the ``S`` filter sizes of an
octave: ``R (S, n, n, n) float32``.

Non-maximum suppression (:func:`nms_refine`): a sample ``(s, i, j, k)`` with
``0 < s < S-1`` and ``0 < i, j, k < n-1`` is a keypoint if its response
exceeds ``threshold`` and is strictly larger than its 80 neighbours in the
``3 x 3 x 3 x 3`` (space x scale) block.  It is refined by one Newton step of
the quadratic through the central differences of ``R`` (Brown & Lowe 2002):
``offset = -H^{-1} g`` in (i, j, k, s) sample units, kept only if every
component is below 0.5 (otherwise the maximum lies nearer another sample and
the point is dropped, as OpenSURF does).

Precision: the integral volume is float64 (a 256^3 grid of areas sums 16.7M
values); responses and descriptors are float32.

Kernels do not allocate or validate; the launchers do.
"""

from __future__ import annotations

import functools

import numpy as np

from .device import opencl_context, opencl_program, resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = [
    "HESSIAN_W2",
    "HESSIAN_W3",
    "integral_volume",
    "hessian_responses",
    "nms_refine",
    "max_response",
]

#: weight of the squared mixed terms of the box-filter determinant (``w^2``)
HESSIAN_W2 = 0.8330
#: weight of the triple product of the mixed terms (``w^3``)
HESSIAN_W3 = 0.7603
#: a lattice point whose filter cube holds at most this density (voxel-face units) has
#: response 0: every box sum is zero up to the rounding of the integral volume
SUPPORT_TOL = wp.constant(1e-9)


# ----------------------------------------------------------------------------- Warp functions

@wp.func
def _corner(I: wp.array(dtype=wp.float64), n1: int, x: int, y: int, z: int):
    xc = wp.clamp(x, 0, n1 - 1)
    yc = wp.clamp(y, 0, n1 - 1)
    zc = wp.clamp(z, 0, n1 - 1)
    return I[(xc * n1 + yc) * n1 + zc]


@wp.func
def _box(I: wp.array(dtype=wp.float64), n1: int, lo: wp.vec3i, hi: wp.vec3i):
    # sum over voxels [lo, hi) (half-open, clipped to the grid by the clamped corners)
    return (_corner(I, n1, hi[0], hi[1], hi[2]) - _corner(I, n1, lo[0], hi[1], hi[2])
            - _corner(I, n1, hi[0], lo[1], hi[2]) - _corner(I, n1, hi[0], hi[1], lo[2])
            + _corner(I, n1, lo[0], lo[1], hi[2]) + _corner(I, n1, lo[0], hi[1], lo[2])
            + _corner(I, n1, hi[0], lo[1], lo[2]) - _corner(I, n1, lo[0], lo[1], lo[2]))


@wp.func
def _d2(I: wp.array(dtype=wp.float64), n1: int, c: wp.vec3i, L: int, a: int):
    # second-derivative box filter along axis a
    lobe = L / 3
    r = (L - 1) / 2
    m = (lobe - 1) / 2
    w = lobe - 1
    lo = wp.vec3i(c[0] - w, c[1] - w, c[2] - w)
    hi = wp.vec3i(c[0] + w + 1, c[1] + w + 1, c[2] + w + 1)
    lo[a] = c[a] - r
    hi[a] = c[a] + r + 1
    whole = _box(I, n1, lo, hi)
    lo[a] = c[a] - m
    hi[a] = c[a] + m + 1
    mid = _box(I, n1, lo, hi)
    return whole - wp.float64(3.0) * mid


@wp.func
def _dmix(I: wp.array(dtype=wp.float64), n1: int, c: wp.vec3i, L: int, a: int, b: int):
    # mixed box filter in the (a, b) plane; the third axis spans the lobe's cross-section
    lobe = L / 3
    w = lobe - 1
    lo = wp.vec3i(c[0] - w, c[1] - w, c[2] - w)
    hi = wp.vec3i(c[0] + w + 1, c[1] + w + 1, c[2] + w + 1)
    # (+, +)
    lo[a] = c[a] + 1
    hi[a] = c[a] + lobe + 1
    lo[b] = c[b] + 1
    hi[b] = c[b] + lobe + 1
    pp = _box(I, n1, lo, hi)
    # (+, -)
    lo[b] = c[b] - lobe
    hi[b] = c[b]
    pm = _box(I, n1, lo, hi)
    # (-, -)
    lo[a] = c[a] - lobe
    hi[a] = c[a]
    mm = _box(I, n1, lo, hi)
    # (-, +)
    lo[b] = c[b] + 1
    hi[b] = c[b] + lobe + 1
    mp = _box(I, n1, lo, hi)
    return pp + mm - pm - mp


@wp.kernel
def _integral_init(grid: wp.array(dtype=wp.int64), scale: wp.float64, res: int, I: wp.array(dtype=wp.float64)):
    # I[x+1, y+1, z+1] = grid[x, y, z] * scale; the zero planes x = 0, y = 0, z = 0 stay zero
    t = wp.tid()
    x = t / (res * res)
    y = (t / res) % res
    z = t % res
    n1 = res + 1
    I[((x + 1) * n1 + y + 1) * n1 + z + 1] = wp.float64(grid[t]) * scale


@wp.kernel
def _integral_dense(A: wp.array(dtype=wp.float64), res: int, I: wp.array(dtype=wp.float64)):
    t = wp.tid()
    x = t / (res * res)
    y = (t / res) % res
    z = t % res
    n1 = res + 1
    I[((x + 1) * n1 + y + 1) * n1 + z + 1] = A[t]


@wp.kernel
def _prefix_lines(I: wp.array(dtype=wp.float64), n1: int, stride: int):
    # running sum along the axis of the given stride (1: z, n1: y, n1^2: x); thread t owns one line
    t = wp.tid()
    base = (t / stride) * stride * n1 + t % stride
    s = wp.float64(0.0)
    for k in range(n1):
        idx = base + k * stride
        s = s + I[idx]
        I[idx] = s


@wp.func
def _det_response(I: wp.array(dtype=wp.float64), n1: int, c: wp.vec3i, L: int, w2: wp.float64, w3: wp.float64):
    # every box of this filter lies in the cube of side L about c: no area there, no response
    r = (L - 1) / 2
    if _box(I, n1, wp.vec3i(c[0] - r, c[1] - r, c[2] - r),
            wp.vec3i(c[0] + r + 1, c[1] + r + 1, c[2] + r + 1)) <= wp.float64(SUPPORT_TOL):
        return wp.float32(0.0)
    norm = wp.float64(1.0) / (wp.float64(L) * wp.float64(L) * wp.float64(L))
    dxx = _d2(I, n1, c, L, 0) * norm
    dyy = _d2(I, n1, c, L, 1) * norm
    dzz = _d2(I, n1, c, L, 2) * norm
    dxy = _dmix(I, n1, c, L, 0, 1) * norm
    dxz = _dmix(I, n1, c, L, 0, 2) * norm
    dyz = _dmix(I, n1, c, L, 1, 2) * norm
    det = (dxx * dyy * dzz + wp.float64(2.0) * w3 * dxy * dxz * dyz
           - w2 * (dxx * dyz * dyz + dyy * dxz * dxz + dzz * dxy * dxy))
    return wp.float32(wp.abs(det))


@wp.kernel
def _hessian_kernel(
    I: wp.array(dtype=wp.float64),
    n1: int,
    n: int,
    step: int,
    sizes: wp.array(dtype=int),
    n_sizes: int,
    rmax: int,
    chunk: int,
    w2: wp.float64,
    w3: wp.float64,
    R: wp.array(dtype=wp.float32),
):
    # thread (i, j, kc): lattice points k in [kc * chunk, kc * chunk + chunk) of line (i, j), every size
    i, j, kc = wp.tid()
    half = step / 2
    k_end = wp.min(n, kc * chunk + chunk)
    for k in range(kc * chunk, k_end):
        c = wp.vec3i(i * step + half, j * step + half, k * step + half)
        # the cube of the largest filter holds every box of every size: empty, every response is 0
        empty = _box(I, n1, wp.vec3i(c[0] - rmax, c[1] - rmax, c[2] - rmax),
                     wp.vec3i(c[0] + rmax + 1, c[1] + rmax + 1, c[2] + rmax + 1)) <= wp.float64(SUPPORT_TOL)
        for s in range(n_sizes):
            v = wp.float32(0.0)
            if not empty:
                v = _det_response(I, n1, c, sizes[s], w2, w3)
            R[((s * n + i) * n + j) * n + k] = v


@wp.kernel
def _max_kernel(R: wp.array(dtype=wp.float32), out: wp.array(dtype=wp.float32)):
    # a maximum does not depend on the order of the atomics
    wp.atomic_max(out, 0, R[wp.tid()])


@wp.func
def _r(R: wp.array(dtype=wp.float32), n: int, s: int, i: int, j: int, k: int):
    return wp.float64(R[((s * n + i) * n + j) * n + k])


@wp.kernel
def _nms_kernel(
    R: wp.array(dtype=wp.float32),
    n: int,
    threshold: wp.float32,
    cap: int,
    count: wp.array(dtype=int),
    out: wp.array(dtype=wp.vec4d),
    out_resp: wp.array(dtype=wp.float64),
):
    sm, i0, j0, k0 = wp.tid()
    s = sm + 1
    i = i0 + 1
    j = j0 + 1
    k = k0 + 1
    v = R[((s * n + i) * n + j) * n + k]
    if v <= threshold:
        return
    for ds in range(-1, 2):
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    if ds != 0 or di != 0 or dj != 0 or dk != 0:
                        if R[(((s + ds) * n + i + di) * n + j + dj) * n + k + dk] >= v:
                            return
    c = wp.float64(v)
    two = wp.float64(2.0)
    q = wp.float64(0.25)
    # gradient and Hessian of R in (i, j, k, s) by central differences
    g = wp.vec4d(
        (_r(R, n, s, i + 1, j, k) - _r(R, n, s, i - 1, j, k)) * wp.float64(0.5),
        (_r(R, n, s, i, j + 1, k) - _r(R, n, s, i, j - 1, k)) * wp.float64(0.5),
        (_r(R, n, s, i, j, k + 1) - _r(R, n, s, i, j, k - 1)) * wp.float64(0.5),
        (_r(R, n, s + 1, i, j, k) - _r(R, n, s - 1, i, j, k)) * wp.float64(0.5),
    )
    hii = _r(R, n, s, i + 1, j, k) + _r(R, n, s, i - 1, j, k) - two * c
    hjj = _r(R, n, s, i, j + 1, k) + _r(R, n, s, i, j - 1, k) - two * c
    hkk = _r(R, n, s, i, j, k + 1) + _r(R, n, s, i, j, k - 1) - two * c
    hss = _r(R, n, s + 1, i, j, k) + _r(R, n, s - 1, i, j, k) - two * c
    hij = (_r(R, n, s, i + 1, j + 1, k) - _r(R, n, s, i + 1, j - 1, k)
           - _r(R, n, s, i - 1, j + 1, k) + _r(R, n, s, i - 1, j - 1, k)) * q
    hik = (_r(R, n, s, i + 1, j, k + 1) - _r(R, n, s, i + 1, j, k - 1)
           - _r(R, n, s, i - 1, j, k + 1) + _r(R, n, s, i - 1, j, k - 1)) * q
    hjk = (_r(R, n, s, i, j + 1, k + 1) - _r(R, n, s, i, j + 1, k - 1)
           - _r(R, n, s, i, j - 1, k + 1) + _r(R, n, s, i, j - 1, k - 1)) * q
    his = (_r(R, n, s + 1, i + 1, j, k) - _r(R, n, s + 1, i - 1, j, k)
           - _r(R, n, s - 1, i + 1, j, k) + _r(R, n, s - 1, i - 1, j, k)) * q
    hjs = (_r(R, n, s + 1, i, j + 1, k) - _r(R, n, s + 1, i, j - 1, k)
           - _r(R, n, s - 1, i, j + 1, k) + _r(R, n, s - 1, i, j - 1, k)) * q
    hks = (_r(R, n, s + 1, i, j, k + 1) - _r(R, n, s + 1, i, j, k - 1)
           - _r(R, n, s - 1, i, j, k + 1) + _r(R, n, s - 1, i, j, k - 1)) * q
    H = wp.mat44d(hii, hij, hik, his,
                  hij, hjj, hjk, hjs,
                  hik, hjk, hkk, hks,
                  his, hjs, hks, hss)
    det = wp.determinant(H)
    if wp.abs(det) <= wp.float64(1e-300):
        return
    off = -(wp.inverse(H) @ g)
    half = wp.float64(0.5)
    if wp.abs(off[0]) >= half or wp.abs(off[1]) >= half or wp.abs(off[2]) >= half or wp.abs(off[3]) >= half:
        return
    slot = wp.atomic_add(count, 0, 1)
    if slot < cap:
        out[slot] = wp.vec4d(wp.float64(i) + off[0], wp.float64(j) + off[1], wp.float64(k) + off[2],
                             wp.float64(s) + off[3])
        out_resp[slot] = c + half * wp.dot(g, off)


# ----------------------------------------------------------------------------- launchers

def _check_sizes(sizes) -> np.ndarray:
    S = np.asarray(sizes)
    if S.ndim != 1 or S.size < 1 or S.dtype.kind not in "iu":
        raise ValueError(f"sizes must be a 1-D integer array, got {S!r}")
    if np.any(S < 3) or np.any(S % 3) or np.any(S % 2 == 0):
        raise ValueError(f"filter sizes must be odd multiples of 3 (9, 15, ...), got {S.tolist()}")
    return S.astype(np.int32)


def integral_volume(A, *, device=None, scale: float = 1.0):
    """Integral volume ``I (N+1)^3`` of a density grid, on a Warp device.

    Parameters
    ----------
    A : (N, N, N) float array, or warp.array (N^3,) int64 of fixed-point counts
        The density; fixed-point counts (:func:`canonforms.kernels.voxel.voxelize_area_warp`)
        are multiplied by ``scale`` on the device.
    device : None or str
        A Warp device (``"cpu"``, ``"cuda[:i]"``).
    scale : float
        Factor applied to the counts (ignored for a float grid).

    Returns
    -------
    I : warp.array ((N+1)^3,) float64
        Flattened, ``z`` fastest; ``I[0, :, :] = I[:, 0, :] = I[:, :, 0] = 0``.
    res : int
        ``N``.
    """
    dev = resolve_device(device, like=A)
    if not dev.is_warp:
        raise ValueError(f"integral_volume runs on a Warp device, got {dev.name}")
    name = dev.warp_name
    if isinstance(A, wp.array):
        if A.dtype != wp.int64 or A.ndim != 1:
            raise ValueError(f"a warp grid must be (N^3,) int64 counts, got {A.dtype} ndim {A.ndim}")
        res = int(round(A.shape[0] ** (1.0 / 3.0)))
        if res**3 != A.shape[0]:
            raise ValueError(f"grid of {A.shape[0]} voxels is not a cube")
        I = wp.zeros((res + 1) ** 3, dtype=wp.float64, device=name)
        wp.launch(_integral_init, dim=res**3, inputs=[A, wp.float64(scale), res, I], device=name)
    else:
        Ah = np.asarray(A, np.float64)
        if Ah.ndim != 3 or len(set(Ah.shape)) != 1:
            raise ValueError(f"A must be a cube (N, N, N), got shape {Ah.shape}")
        if not np.all(np.isfinite(Ah)):
            raise ValueError("A contains NaN or inf")
        res = Ah.shape[0]
        I = wp.zeros((res + 1) ** 3, dtype=wp.float64, device=name)
        wp.launch(_integral_dense, dim=res**3, inputs=[wp.array(Ah.ravel(), dtype=wp.float64, device=name), res, I],
                  device=name)
    n1 = res + 1
    # along z (contiguous lines), then y, then x
    for stride in (1, n1, n1 * n1):
        wp.launch(_prefix_lines, dim=n1 * n1, inputs=[I, n1, stride], device=name)
    return I, res


def hessian_responses(I, res: int, *, sizes, step: int, device=None, w2: float = HESSIAN_W2,
                      w3: float = HESSIAN_W3, as_numpy: bool = True, points_per_thread: int | None = None):
    """Box-filter Hessian saliency ``|det|`` on the sample lattice of one octave.

    Parameters
    ----------
    I : warp.array ((N+1)^3,) float64 or (N+1, N+1, N+1) array
        Integral volume (:func:`integral_volume`).
    res : int
        ``N``.
    sizes : (S,) int
        Filter sizes, odd multiples of 3.
    step : int
        Lattice spacing in voxels (centres ``i * step + step // 2``).
    device : None or str
        ``"cpu"``, ``"cuda[:i]"`` or ``"opencl[:i]"`` (the OpenCL twin).
    as_numpy : bool
        Return a host array; otherwise a Warp array on the device (Warp only).
    points_per_thread : int, optional
        Lattice points along ``k`` a Warp thread evaluates (every size each);
        default: a whole lattice line on the CPU (a Warp CPU thread costs more
        than the test of an empty point), one point on a GPU.  The responses
        do not depend on it.

    Returns
    -------
    R : (S, n, n, n) float32
        ``n = N // step``; see the module docstring.
    """
    S = _check_sizes(sizes)
    step = int(step)
    if step < 1 or res // step < 1:
        raise ValueError(f"step must be in 1..{res}, got {step}")
    n = res // step
    n1 = res + 1
    dev = resolve_device(device, like=I)
    if dev.is_opencl:
        Ih = I.numpy() if isinstance(I, wp.array) else np.asarray(I, np.float64)
        return _hessian_opencl(np.ascontiguousarray(Ih.ravel(), np.float64), n1, n, step, S, w2, w3, dev.index)
    name = dev.warp_name
    if not isinstance(I, wp.array):
        I = wp.array(np.ascontiguousarray(np.asarray(I, np.float64).ravel()), dtype=wp.float64, device=name)
    if I.shape[0] != n1**3:
        raise ValueError(f"I has {I.shape[0]} entries, expected (N+1)^3 = {n1 ** 3}")
    # a Warp CPU thread costs more than the test of an empty lattice point: a whole line of the
    # lattice a thread there, one point a thread on a GPU
    chunk = int(points_per_thread) if points_per_thread is not None else (n if dev.is_cpu else 1)
    if chunk < 1:
        raise ValueError(f"points_per_thread must be >= 1, got {points_per_thread!r}")
    R = wp.empty(S.size * n**3, dtype=wp.float32, device=name)
    wp.launch(_hessian_kernel, dim=(n, n, (n + chunk - 1) // chunk),
              inputs=[I, n1, n, step, wp.array(S, dtype=int, device=name), int(S.size), int((S.max() - 1) // 2),
                      chunk, wp.float64(w2), wp.float64(w3), R],
              device=name)
    if as_numpy:
        return R.numpy().reshape(S.size, n, n, n)
    return R


@functools.lru_cache(maxsize=None)
def _cl_hessian(index: int):
    import pyopencl as cl

    return cl.Kernel(opencl_program(index, "surf3d.cl"), "hessian_responses")


def _hessian_opencl(I, n1, n, step, S, w2, w3, index):
    import pyopencl as cl

    ctx, queue, _ = opencl_context(index)
    mf = cl.mem_flags
    Ib = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=I)
    Sb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=S)
    out = np.empty(S.size * n**3, np.float32)
    Rb = cl.Buffer(ctx, mf.WRITE_ONLY, size=out.nbytes)
    _cl_hessian(index)(queue, (n**3, S.size), None, Ib, np.int32(n1), np.int32(n), np.int32(step), Sb,
                       np.float64(w2), np.float64(w3), Rb)
    cl.enqueue_copy(queue, out, Rb)
    queue.finish()
    return out.reshape(S.size, n, n, n)


def max_response(R) -> float:
    """Largest value of a flat float32 Warp array of responses (0 for an empty one)."""
    if not isinstance(R, wp.array) or R.dtype != wp.float32:
        raise ValueError("max_response takes a float32 warp.array")
    out = wp.zeros(1, dtype=wp.float32, device=R.device)
    if R.shape[0]:
        wp.launch(_max_kernel, dim=R.shape[0], inputs=[R, out], device=R.device)
    return float(out.numpy()[0])


def nms_refine(R, *, threshold: float, max_keypoints: int = 1 << 16, device=None):
    """Keypoints of one octave: 4-D maxima of ``R`` above ``threshold``, refined to sub-sample offsets.

    Parameters
    ----------
    R : (S, n, n, n) float32 array, or a tuple ``(warp_array, S, n)``
        Responses of one octave (:func:`hessian_responses`; the tuple form
        takes its flat device output as it is); ``S >= 3``.
    threshold : float
        Smallest response kept.
    max_keypoints : int
        Capacity of the output; more maxima raise ``ValueError`` (raise the
        threshold).
    device : None or str
        A Warp device.

    Returns
    -------
    points : (k, 4) float64
        ``(i, j, k, s)`` in lattice and scale-index units, sorted
        lexicographically (the atomic slot order is not deterministic).
    response : (k,) float64
        Interpolated response at the refined point.
    """
    if isinstance(R, wp.array):
        raise ValueError("nms_refine takes the (S, n, n, n) host array or a tuple (warp array, S, n)")
    if isinstance(R, tuple):
        Rw, S, n = R
        dev = resolve_device(device, like=Rw)
    else:
        Rh = np.ascontiguousarray(R, np.float32)
        if Rh.ndim != 4 or Rh.shape[1] != Rh.shape[2] or Rh.shape[2] != Rh.shape[3]:
            raise ValueError(f"R must be (S, n, n, n), got shape {Rh.shape}")
        S, n = Rh.shape[0], Rh.shape[1]
        dev = resolve_device(device)
        Rw = None
    if not dev.is_warp:
        raise ValueError(f"nms_refine runs on a Warp device, got {dev.name}")
    name = dev.warp_name
    if S < 3 or n < 3:
        return np.zeros((0, 4)), np.zeros(0)
    if Rw is None:
        Rw = wp.array(Rh.ravel(), dtype=wp.float32, device=name)
    cap = int(max_keypoints)
    count = wp.zeros(1, dtype=int, device=name)
    out = wp.empty(cap, dtype=wp.vec4d, device=name)
    resp = wp.empty(cap, dtype=wp.float64, device=name)
    wp.launch(_nms_kernel, dim=(S - 2, n - 2, n - 2, n - 2),
              inputs=[Rw, n, wp.float32(threshold), cap, count, out, resp], device=name)
    k = int(count.numpy()[0])
    if k > cap:
        raise ValueError(f"{k} maxima exceed max_keypoints={cap}: raise the threshold")
    if k == 0:
        return np.zeros((0, 4)), np.zeros(0)
    # copy back the k slots only, not the whole capacity
    P = out[:k].numpy().astype(np.float64).reshape(k, 4)
    r = resp[:k].numpy().astype(np.float64)
    order = np.lexsort((P[:, 3], P[:, 2], P[:, 1], P[:, 0]))
    return P[order], r[order]


from .surf3d_describe import (  # noqa: E402  (re-exported: one namespace for the 3D SURF kernels)
    DESCRIPTOR_SIGMA_FRACTION,
    FRAME_SIGN_TOL,
    ORIENTATION_RADIUS,
    ORIENTATION_WINDOW,
    haar_descriptors,
    keypoint_frames,
)

__all__ += ["DESCRIPTOR_SIGMA_FRACTION", "FRAME_SIGN_TOL", "ORIENTATION_RADIUS", "ORIENTATION_WINDOW",
            "keypoint_frames", "haar_descriptors"]
