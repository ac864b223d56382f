"""3D SURF keypoint frames (orientation) and Haar-wavelet descriptors on an integral volume
(NVIDIA Warp; numpy twins in :mod:`canonforms.retrieval.surf3d`).

Data: the integral volume ``I (N+1)^3 float64`` and the voxel conventions of
:mod:`canonforms.kernels.surf3d`; keypoints ``(x, y, z, sigma)`` in voxels
(voxel ``c`` has centre ``c`` and spans the corner coordinates ``[c, c + 1)``).

Descriptor (:func:`haar_descriptors`): a keypoint at ``p`` (voxels) with scale
``sigma`` (voxels) is described on a cube of side ``3 * cell * sigma`` cut into
``3 x 3 x 3`` cells; each cell holds ``samples^3`` points at which the Haar
wavelet responses ``dx, dy, dz`` of side ``2 sigma`` are taken, weighted by a
Gaussian of standard deviation ``0.25`` of the cube side centred at ``p``; a
cell stores ``sum dx, sum dy, sum dz, sum |dx|, sum |dy|, sum |dz|`` (162
values; normalised to unit length by the caller).  Sample points are not
rounded to voxels: the box sums at fractional corners are trilinear
interpolations of ``I``, which are the exact masses of the piecewise-constant
density in those boxes (``I`` is trilinear inside each voxel), so descriptors
vary continuously with the refined keypoint and an integer translation of the
grid leaves them unchanged up to float64 rounding of the integral volume.

Orientation (:func:`keypoint_frames`, optional): a local frame ``R = [e1 e2 e3]``
from the second moments of the surface mass in a Gaussian window about the
keypoint, signed by third moments (the local counterpart of the global PCA
pose).  The descriptor cube is then laid out along ``e1, e2, e3`` (sample
offset ``o`` at ``p + R o``) and the axis-aligned Haar responses are
expressed in the frame (``R^T (dx, dy, dz)``), as 2-D SURF turns its upright
Haar responses into the dominant orientation.  Knopp et al. 2010 orient 3D
SURF by the dominant direction of Haar responses in a sphere; the mass-moment
frame gives all three axes at once (one direction fixes only two of the
three rotation angles).  Rotation invariance is approximate: box wavelets and
the voxel grid are not rotation-equivariant.

Kernels do not allocate or validate; the launchers do.
"""

from __future__ import annotations

import numpy as np

from .device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["DESCRIPTOR_SIGMA_FRACTION", "ORIENTATION_RADIUS", "ORIENTATION_WINDOW", "FRAME_SIGN_TOL",
           "keypoint_frames", "haar_descriptors"]

#: a third moment below this fraction of sum |m| |d|^3 has no sign: the first moment decides
FRAME_SIGN_TOL = wp.constant(1e-9)
#: Gaussian weight of the descriptor: standard deviation over the cube side
DESCRIPTOR_SIGMA_FRACTION = 0.25
#: orientation window: samples within this radius of the keypoint, in units of sigma
ORIENTATION_RADIUS = 6
#: orientation window: standard deviation of its Gaussian weight, in units of sigma
ORIENTATION_WINDOW = 2.0


# ----------------------------------------------------------------------------- Warp functions

@wp.func
def _corner_f(I: wp.array(dtype=wp.float64), n1: int, x: wp.float64, y: wp.float64, z: wp.float64):
    # trilinear interpolation of I at a fractional corner: the exact integral of the
    # piecewise-constant density over [0, x) x [0, y) x [0, z) (clamped to the grid)
    top = wp.float64(n1 - 1)
    xc = wp.clamp(x, wp.float64(0.0), top)
    yc = wp.clamp(y, wp.float64(0.0), top)
    zc = wp.clamp(z, wp.float64(0.0), top)
    x0 = wp.min(int(wp.floor(xc)), n1 - 2)
    y0 = wp.min(int(wp.floor(yc)), n1 - 2)
    z0 = wp.min(int(wp.floor(zc)), n1 - 2)
    fx = xc - wp.float64(x0)
    fy = yc - wp.float64(y0)
    fz = zc - wp.float64(z0)
    one = wp.float64(1.0)
    b = (x0 * n1 + y0) * n1 + z0
    sx = n1 * n1
    return ((one - fx) * ((one - fy) * ((one - fz) * I[b] + fz * I[b + 1])
                          + fy * ((one - fz) * I[b + n1] + fz * I[b + n1 + 1]))
            + fx * ((one - fy) * ((one - fz) * I[b + sx] + fz * I[b + sx + 1])
                    + fy * ((one - fz) * I[b + sx + n1] + fz * I[b + sx + n1 + 1])))


@wp.func
def _box_f(I: wp.array(dtype=wp.float64), n1: int, lo: wp.vec3d, hi: wp.vec3d):
    # mass of the density in the box [lo, hi) of fractional corner coordinates
    return (_corner_f(I, n1, hi[0], hi[1], hi[2]) - _corner_f(I, n1, lo[0], hi[1], hi[2])
            - _corner_f(I, n1, hi[0], lo[1], hi[2]) - _corner_f(I, n1, hi[0], hi[1], lo[2])
            + _corner_f(I, n1, lo[0], lo[1], hi[2]) + _corner_f(I, n1, lo[0], hi[1], lo[2])
            + _corner_f(I, n1, hi[0], lo[1], lo[2]) - _corner_f(I, n1, lo[0], lo[1], lo[2]))


@wp.func
def _sorted_frame(Q: wp.mat33d, ev: wp.vec3d):
    # eigenvector columns of Q by decreasing eigenvalue
    a = 0
    b = 1
    c = 2
    if ev[a] < ev[b]:
        tmp = a
        a = b
        b = tmp
    if ev[b] < ev[c]:
        tmp = b
        b = c
        c = tmp
    if ev[a] < ev[b]:
        tmp = a
        a = b
        b = tmp
    e1 = wp.vec3d(Q[0, a], Q[1, a], Q[2, a])
    e2 = wp.vec3d(Q[0, b], Q[1, b], Q[2, b])
    return e1, e2


@wp.func
def _cubic_form(u: wp.vec3d, T0: wp.mat33d, T1: wp.mat33d, T2: wp.mat33d):
    # sum_ijk T_ijk u_i u_j u_k of the third-moment tensor stored as its slices T_i = T[i, :, :]
    return u[0] * wp.dot(u, T0 @ u) + u[1] * wp.dot(u, T1 @ u) + u[2] * wp.dot(u, T2 @ u)


@wp.kernel
def _frame_kernel(
    I: wp.array(dtype=wp.float64),
    n1: int,
    kps: wp.array(dtype=wp.vec4d),
    radius: int,
    window: wp.float64,
    out: wp.array(dtype=wp.mat33d),
):
    # one thread a keypoint, one pass over the window: first, second and third moments of the box
    # masses (the third as its three slices), then the eigenframe of the second and the
    # third-moment signs along its two leading axes (first moment where the third vanishes); e3 = e1 x e2
    t = wp.tid()
    kp = kps[t]
    sigma = kp[3]
    half = wp.float64(0.5)
    # voxel c spans corner coordinates [c, c + 1): the keypoint in corner coordinates
    pc = wp.vec3d(kp[0] + half, kp[1] + half, kp[2] + half)
    hv = wp.vec3d(sigma, sigma, sigma)
    inv2w = wp.float64(0.5) / (window * window)
    r2 = radius * radius
    M1 = wp.vec3d()
    M2 = wp.mat33d()
    T0 = wp.mat33d()
    T1 = wp.mat33d()
    T2 = wp.mat33d()
    tn = wp.float64(0.0)
    for a in range(-radius, radius + 1):
        for b in range(-radius, radius + 1):
            for e in range(-radius, radius + 1):
                if a * a + b * b + e * e <= r2:
                    d = wp.vec3d(wp.float64(a), wp.float64(b), wp.float64(e))
                    q = pc + sigma * d
                    gm = wp.exp(-wp.dot(d, d) * inv2w) * _box_f(I, n1, q - hv, q + hv)
                    M1 += gm * d
                    dd = gm * wp.outer(d, d)
                    M2 += dd
                    T0 += d[0] * dd
                    T1 += d[1] * dd
                    T2 += d[2] * dd
                    tn += wp.abs(gm) * wp.pow(wp.length(d), wp.float64(3.0))
    Q = wp.mat33d()
    ev = wp.vec3d()
    wp.eig3(M2, Q, ev)
    e1, e2 = _sorted_frame(Q, ev)
    t1 = _cubic_form(e1, T0, T1, T2)
    t2 = _cubic_form(e2, T0, T1, T2)
    tol = wp.float64(FRAME_SIGN_TOL) * tn
    s1 = t1
    if wp.abs(t1) <= tol:
        s1 = wp.dot(M1, e1)
    s2 = t2
    if wp.abs(t2) <= tol:
        s2 = wp.dot(M1, e2)
    if s1 < wp.float64(0.0):
        e1 = -e1
    if s2 < wp.float64(0.0):
        e2 = -e2
    e3 = wp.cross(e1, e2)
    out[t] = wp.mat33d(e1[0], e2[0], e3[0],
                       e1[1], e2[1], e3[1],
                       e1[2], e2[2], e3[2])


@wp.kernel
def _descriptor_kernel(
    I: wp.array(dtype=wp.float64),
    n1: int,
    kps: wp.array(dtype=wp.vec4d),
    frames: wp.array(dtype=wp.mat33d),
    cell: wp.float64,
    samples: int,
    out: wp.array2d(dtype=wp.float32),
):
    # one thread a (keypoint, cell); kps[t] = (x, y, z, sigma) in voxels, frames[t] the local axes (columns)
    t, cidx = wp.tid()
    kp = kps[t]
    Rf = frames[t]
    sigma = kp[3]
    cx = cidx / 9
    cy = (cidx / 3) % 3
    cz = cidx % 3
    half = wp.float64(0.5)
    pc = wp.vec3d(kp[0] + half, kp[1] + half, kp[2] + half)
    hv = wp.vec3d(sigma, sigma, sigma)
    side = wp.float64(3.0) * cell * sigma
    gs = side * wp.float64(DESCRIPTOR_SIGMA_FRACTION)
    inv2g = wp.float64(0.5) / (gs * gs)
    norm = wp.float64(0.125) / (sigma * sigma * sigma)
    fs = wp.float64(samples)
    sx = wp.float64(0.0)
    sy = wp.float64(0.0)
    sz = wp.float64(0.0)
    ax = wp.float64(0.0)
    ay = wp.float64(0.0)
    az = wp.float64(0.0)
    for a in range(samples):
        ox = (wp.float64(cx) - wp.float64(1.5) + (wp.float64(a) + wp.float64(0.5)) / fs) * cell * sigma
        for b in range(samples):
            oy = (wp.float64(cy) - wp.float64(1.5) + (wp.float64(b) + wp.float64(0.5)) / fs) * cell * sigma
            for e in range(samples):
                oz = (wp.float64(cz) - wp.float64(1.5) + (wp.float64(e) + wp.float64(0.5)) / fs) * cell * sigma
                q = pc + Rf @ wp.vec3d(ox, oy, oz)
                g = wp.exp(-(ox * ox + oy * oy + oz * oz) * inv2g) * norm
                lo = q - hv
                hi = q + hv
                full = _box_f(I, n1, lo, hi)
                lx = _box_f(I, n1, lo, wp.vec3d(q[0], hi[1], hi[2]))
                ly = _box_f(I, n1, lo, wp.vec3d(hi[0], q[1], hi[2]))
                lz = _box_f(I, n1, lo, wp.vec3d(hi[0], hi[1], q[2]))
                # upper half minus lower half = full - 2 lower, then into the local frame
                dw = wp.vec3d(full - wp.float64(2.0) * lx, full - wp.float64(2.0) * ly,
                              full - wp.float64(2.0) * lz) * g
                dl = wp.transpose(Rf) @ dw
                dx = dl[0]
                dy = dl[1]
                dz = dl[2]
                sx += dx
                sy += dy
                sz += dz
                ax += wp.abs(dx)
                ay += wp.abs(dy)
                az += wp.abs(dz)
    o = cidx * 6
    out[t, o + 0] = wp.float32(sx)
    out[t, o + 1] = wp.float32(sy)
    out[t, o + 2] = wp.float32(sz)
    out[t, o + 3] = wp.float32(ax)
    out[t, o + 4] = wp.float32(ay)
    out[t, o + 5] = wp.float32(az)


# ----------------------------------------------------------------------------- launchers

def _check_keypoints(keypoints) -> np.ndarray:
    K = np.ascontiguousarray(keypoints, np.float64)
    if K.ndim != 2 or K.shape[1] != 4:
        raise ValueError(f"keypoints must be (k, 4), got shape {K.shape}")
    if K.shape[0] and (not np.all(np.isfinite(K)) or np.any(K[:, 3] <= 0)):
        raise ValueError("keypoints must be finite with positive sigma")
    return K


def _warp_integral(I, res, name):
    if not isinstance(I, wp.array):
        I = wp.array(np.ascontiguousarray(np.asarray(I, np.float64).ravel()), dtype=wp.float64, device=name)
    if I.shape[0] != (res + 1) ** 3:
        raise ValueError(f"I has {I.shape[0]} entries, expected (N+1)^3 = {(res + 1) ** 3}")
    return I


def keypoint_frames(I, res: int, keypoints, *, device=None, as_warp: bool = False):
    """Local frames (orientation) of keypoints: rotation matrices whose columns are the local axes.

    The second moments of the surface mass about the keypoint,
    ``M2 = sum_q g(d_q) m_q d_q d_q^T``, over the sample lattice
    ``q = round(p + sigma u)``, ``u`` integer with ``|u| <= ORIENTATION_RADIUS``
    (6, SURF's orientation radius); ``m_q`` is the box sum of side
    ``2 round(sigma)`` at ``q`` (the Haar box of the descriptor),
    ``d_q = (centre of that box - p) / sigma`` and ``g`` a Gaussian of standard
    deviation ``ORIENTATION_WINDOW = 2`` (SURF's ``2 s``).  ``e1``, ``e2`` are
    the eigenvectors of the largest and middle eigenvalues, each signed so that
    the third moment ``sum g m (d . e)^3`` is positive (the first moment
    ``sum g m d . e`` where the third is below ``FRAME_SIGN_TOL`` of
    ``sum g m |d|^3``), and ``e3 = e1 x e2``: a proper rotation, so a rotated
    shape gives the rotated frame wherever the eigenvalues are distinct and the
    signs defined (near-equal eigenvalues leave the frame unstable, as any
    moment frame).

    Parameters
    ----------
    I : warp.array ((N+1)^3,) float64 or host array
        Integral volume.
    res : int
        ``N``.
    keypoints : (k, 4) float
        ``(x, y, z, sigma)`` in voxels.
    device : None or str
        A Warp device.
    as_warp : bool
        Return the Warp array (``mat33d``) on the device.

    Returns
    -------
    R : (k, 3, 3) float64
        ``R[t] = [e1 e2 e3]`` (columns).
    """
    K = _check_keypoints(keypoints)
    dev = resolve_device(device, like=I)
    if not dev.is_warp:
        raise ValueError(f"keypoint_frames runs on a Warp device, got {dev.name}")
    name = dev.warp_name
    out = wp.zeros(K.shape[0], dtype=wp.mat33d, device=name)
    if K.shape[0]:
        I = _warp_integral(I, res, name)
        wp.launch(_frame_kernel, dim=K.shape[0],
                  inputs=[I, res + 1, wp.array(K, dtype=wp.vec4d, device=name), int(ORIENTATION_RADIUS),
                          wp.float64(ORIENTATION_WINDOW), out], device=name)
    if as_warp:
        return out
    return out.numpy().reshape(K.shape[0], 3, 3)


def haar_descriptors(I, res: int, keypoints, *, cell: float, samples: int, frames=None,
                     device=None) -> np.ndarray:
    """Raw 162-D Haar descriptors of keypoints (unnormalised).

    Parameters
    ----------
    I : warp.array ((N+1)^3,) float64 or host array
        Integral volume.
    res : int
        ``N``.
    keypoints : (k, 4) float
        ``(x, y, z, sigma)`` in voxels (voxel ``c`` has centre ``c``).
    cell : float
        Cell side in units of ``sigma``.
    samples : int
        Sample points a cell along each axis.
    frames : None, (k, 3, 3) float or a warp ``mat33d`` array
        Local axes (columns, :func:`keypoint_frames`): the cube is laid out
        along them (sample ``o`` of the cube at ``round(p + R o)``) and the
        axis-aligned Haar responses are turned into the frame (``R^T d``);
        ``None``: the grid axes (``R = I``).
    device : None or str
        A Warp device.

    Returns
    -------
    D : (k, 162) float32
        Per cell ``sum dx, sum dy, sum dz, sum |dx|, sum |dy|, sum |dz|``.
    """
    K = _check_keypoints(keypoints)
    dev = resolve_device(device, like=I)
    if not dev.is_warp:
        raise ValueError(f"haar_descriptors runs on a Warp device, got {dev.name}")
    name = dev.warp_name
    if K.shape[0] == 0:
        return np.zeros((0, 162), np.float32)
    if frames is None:
        frames = np.broadcast_to(np.eye(3), (K.shape[0], 3, 3))
    if not isinstance(frames, wp.array):
        Fh = np.ascontiguousarray(frames, np.float64)
        if Fh.shape != (K.shape[0], 3, 3) or not np.all(np.isfinite(Fh)):
            raise ValueError(f"frames must be finite (k, 3, 3) = ({K.shape[0]}, 3, 3), got shape {Fh.shape}")
        frames = wp.array(Fh, dtype=wp.mat33d, device=name)
    elif frames.shape[0] != K.shape[0]:
        raise ValueError(f"frames has {frames.shape[0]} entries for {K.shape[0]} keypoints")
    I = _warp_integral(I, res, name)
    out = wp.zeros((K.shape[0], 162), dtype=wp.float32, device=name)
    wp.launch(_descriptor_kernel, dim=(K.shape[0], 27),
              inputs=[I, res + 1, wp.array(K, dtype=wp.vec4d, device=name), frames, wp.float64(cell),
                      int(samples), out],
              device=name)
    return out.numpy()
