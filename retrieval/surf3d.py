"""3D SURF features of a mesh (Knopp et al. 2010): voxelise, detect, describe.

Data: a mesh normalised into the unit ball (:func:`~canonforms.retrieval.pose.normalise`),
its surface-area grid ``A (N, N, N)`` (:func:`canonforms.kernels.voxel.voxelize_area`,
``N = 256`` as in Knopp et al.) in units of the voxel face ``h^2`` (a plane
through a voxel deposits about 1), the integral volume ``I (N+1)^3`` and
keypoints with 162-D descriptors.

Pipeline (the conventions of every step are in :mod:`canonforms.kernels.surf3d`):

1. box-filter Hessian-determinant saliency ``|det|`` on a sample lattice per
   octave: filter sizes 9/15/21/27 (octave 1), 15/27/39/51 (octave 2),
   27/51/75/99 (octave 3), the lattice step doubling every octave from
   ``base_step`` voxels (Bay et al. 2008's layout, of which the issue's
   9/15/21/27, 39/51, 75/99 are the new sizes of each octave);
2. maxima over the ``3 x 3 x 3 x 3`` (space x scale) neighbourhood of the two
   inner sizes of each octave above ``threshold``, refined by a 4-D quadratic;
3. scale ``sigma = 1.2 L / 9`` voxels at the interpolated filter size ``L``;
   the ``max_keypoints`` strongest are kept;
4. the descriptor: Haar-wavelet sums over ``3 x 3 x 3`` cells (162 values,
   unit length), along the grid axes, or with ``orientation=True`` along each
   keypoint's local frame (second moments of the surface mass about it,
   :func:`canonforms.kernels.surf3d.keypoint_frames`).

Backends: on Warp devices (``"cpu"``, ``"cuda[:i]"``) every step after the
pose runs as Warp kernels (:mod:`canonforms.kernels.surf3d`; on CUDA the grid
never leaves the device); on ``"opencl[:i]"`` the voxeliser and the responses
run in OpenCL and the rest in numpy.  ``host=True`` runs the numpy twins after
the voxeliser: vectorised references (the tests compare every kernel with
them) that evaluate responses only at lattice points whose filter overlaps the
surface (elsewhere every box sum, hence the determinant, is zero); on this
project's CPU they are slower than Warp's compiled CPU kernels, so they are
not the default there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "OCTAVE_SIZES",
    "Surf3DParams",
    "Surf3DFeatures",
    "integral_volume",
    "integral_volume_cropped",
    "box_sums",
    "box_sums_frac",
    "hessian_responses",
    "nms_refine",
    "keypoint_frames",
    "haar_descriptors",
    "detect",
    "describe",
    "surf3d_features",
]

#: filter sizes per octave (Bay et al. 2008, extended to 3-D by Knopp et al. 2010)
OCTAVE_SIZES = ((9, 15, 21, 27), (15, 27, 39, 51), (27, 51, 75, 99))
_W2, _W3 = 0.8330, 0.7603
#: lattice points whose largest filter box holds less area than this (voxel-face units)
#: are skipped on the host path: their responses are below 1e-9 / L^3
_SUPPORT_TOL = 1e-9  # kernels/surf3d.py::SUPPORT_TOL


@dataclass(frozen=True)
class Surf3DParams:
    """Parameters of the 3D SURF detector and descriptor.

    Attributes
    ----------
    resolution : int
        Voxel grid side ``N`` (Knopp et al.: 256).
    octaves : int
        Octaves used, 1 to 3 (:data:`OCTAVE_SIZES`).
    base_step : int
        Lattice step of the first octave in voxels (doubling each octave).
    threshold : float
        Smallest saliency ``|det|`` of a keypoint relative to the largest
        response of the shape over all octaves (a relative threshold: the
        keypoints do not change when the density is scaled).
    max_keypoints : int
        Strongest keypoints kept.
    density : float
        Voxeliser samples per voxel side (:func:`canonforms.kernels.voxel.voxelize_area`).
    cell : float
        Descriptor cell side in units of ``sigma``.
    samples : int
        Haar samples a cell along each axis.
    orientation : bool
        Describe each keypoint in its local frame
        (:func:`canonforms.kernels.surf3d.keypoint_frames`: second moments of
        the surface mass about it, signed by third moments) instead of the
        grid axes: descriptors invariant to rotations of the shape, at the
        price of the frame's instability where the local mass is nearly
        isotropic.  Default on: on the built-in data set (3DSP, 128^3, five
        codebook seeds) FT and DCG were equal within one standard deviation
        either way and NN higher with it (``docs/perf_spatial_pyramid.md``).
    """

    resolution: int = 256
    octaves: int = 3
    base_step: int = 2
    threshold: float = 0.01
    max_keypoints: int = 400
    density: float = 2.0
    cell: float = 4.0
    samples: int = 3
    orientation: bool = True

    def __post_init__(self):
        if not isinstance(self.resolution, (int, np.integer)) or not 16 <= self.resolution <= 1024:
            raise ValueError(f"resolution must be an int in 16..1024, got {self.resolution!r}")
        if self.octaves not in (1, 2, 3):
            raise ValueError(f"octaves must be 1, 2 or 3, got {self.octaves!r}")
        if not isinstance(self.base_step, (int, np.integer)) or self.base_step < 1:
            raise ValueError(f"base_step must be a positive int, got {self.base_step!r}")
        if self.resolution // (self.base_step << (self.octaves - 1)) < 3:
            raise ValueError("the coarsest octave's lattice has fewer than 3 points a side:"
                             " raise resolution or lower base_step / octaves")
        if not (np.isfinite(self.threshold) and self.threshold >= 0):
            raise ValueError(f"threshold must be a finite number >= 0, got {self.threshold!r}")
        if self.max_keypoints < 1:
            raise ValueError(f"max_keypoints must be >= 1, got {self.max_keypoints!r}")
        if not self.cell > 0 or self.samples < 1:
            raise ValueError(f"cell must be > 0 and samples >= 1, got {self.cell!r}, {self.samples!r}")
        if not isinstance(self.orientation, (bool, np.bool_)):
            raise ValueError(f"orientation must be True or False, got {self.orientation!r}")


@dataclass
class Surf3DFeatures:
    """Keypoints of one shape.

    Attributes
    ----------
    points : (k, 3) float64
        Positions in the normalised frame (the grid covers ``[-1, 1]^3``).
    sigma : (k,) float64
        Scales in the same units.
    response : (k,) float64
        Saliency at the refined keypoint.
    descriptors : (k, 162) float32
        Unit-length Haar descriptors (all-zero rows for a featureless patch).
    timings : dict
        Seconds of each stage (``"voxelise"``, ``"integral"``, ``"detect"``, ``"describe"``).
    """

    points: np.ndarray
    sigma: np.ndarray
    response: np.ndarray
    descriptors: np.ndarray
    timings: dict


# ----------------------------------------------------------------------------- numpy references

def integral_volume(A) -> np.ndarray:
    """``I (N+1, N+1, N+1) float64`` with ``I[x, y, z] = A[:x, :y, :z].sum()``."""
    A = np.asarray(A, np.float64)
    if A.ndim != 3:
        raise ValueError(f"A must be 3-D, got shape {A.shape}")
    I = np.zeros(tuple(s + 1 for s in A.shape), np.float64)
    I[1:, 1:, 1:] = A
    for axis in range(3):  # in place: no (N+1)^3 temporaries
        np.cumsum(I, axis=axis, out=I)
    return I


def integral_volume_cropped(A, scale: float = 1.0) -> np.ndarray:
    """:func:`integral_volume` of ``scale * A``, summed over the bounding box of the nonzero voxels only.

    Outside the box the density is zero, so ``I`` is zero before it and
    constant beyond it along each axis: the box's integral volume, written in
    place and replicated beyond the box, is the full one, bit for bit (the same
    sums in the same order: ``np.cumsum`` runs along each line and the skipped
    terms are exact zeros).
    """
    A = np.asarray(A)
    if A.ndim != 3:
        raise ValueError(f"A must be 3-D, got shape {A.shape}")
    mask = A != 0
    nz = [np.flatnonzero(mask.any(axis=tuple(b for b in range(3) if b != a))) for a in range(3)]
    out = np.zeros(tuple(s + 1 for s in A.shape), np.float64)
    if nz[0].size == 0:
        return out
    (a0, a1, a2), (b0, b1, b2) = ([int(v[0]) for v in nz], [int(v[-1]) + 1 for v in nz])
    C = out[a0:b0 + 1, a1:b1 + 1, a2:b2 + 1]  # a view: the box's integral volume in place
    C[1:, 1:, 1:] = A[a0:b0, a1:b1, a2:b2]
    C *= scale
    for axis in range(3):
        np.cumsum(C, axis=axis, out=C)
    # constant beyond the box along each axis (zero before it: out is zero there)
    out[a0:b0 + 1, a1:b1 + 1, b2 + 1:] = out[a0:b0 + 1, a1:b1 + 1, b2:b2 + 1]
    out[a0:b0 + 1, b1 + 1:] = out[a0:b0 + 1, b1:b1 + 1]
    out[b0 + 1:] = out[b0:b0 + 1]
    return out


def box_sums(I, lo, hi) -> np.ndarray:
    """Sums of ``A`` over half-open voxel boxes ``[lo, hi)`` from the integral volume.

    Parameters
    ----------
    I : (N+1, N+1, N+1) float64
    lo, hi : (..., 3) int
        Corners; clamped to ``[0, N]`` (boxes are clipped to the grid).

    Returns
    -------
    s : (...) float64
    """
    I = np.asarray(I)
    n1 = I.shape[0]
    lo = np.clip(np.asarray(lo), 0, n1 - 1)
    hi = np.clip(np.asarray(hi), 0, n1 - 1)
    flat = I.ravel()

    def at(x, y, z):
        return flat[(x * n1 + y) * n1 + z]

    x0, y0, z0 = lo[..., 0], lo[..., 1], lo[..., 2]
    x1, y1, z1 = hi[..., 0], hi[..., 1], hi[..., 2]
    return (at(x1, y1, z1) - at(x0, y1, z1) - at(x1, y0, z1) - at(x1, y1, z0)
            + at(x0, y0, z1) + at(x0, y1, z0) + at(x1, y0, z0) - at(x0, y0, z0))


def box_sums_frac(I, lo, hi) -> np.ndarray:
    """Masses of the piecewise-constant density in boxes ``[lo, hi)`` of fractional corner coordinates.

    ``I`` is trilinear inside each voxel, so trilinear interpolation of ``I`` at
    the 8 corners (clamped to ``[0, N]``) is exact.  Voxel ``c`` spans
    ``[c, c + 1)`` in these coordinates.
    """
    I = np.asarray(I)
    n1 = I.shape[0]
    flat = I.ravel()
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)

    def at(x, y, z):
        c = [np.clip(v, 0.0, n1 - 1.0) for v in (x, y, z)]
        i0 = [np.minimum(np.floor(v).astype(np.int64), n1 - 2) for v in c]
        f = [v - i for v, i in zip(c, i0)]
        out = 0.0
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    w = ((f[0] if dx else 1 - f[0]) * (f[1] if dy else 1 - f[1]) * (f[2] if dz else 1 - f[2]))
                    out = out + w * flat[((i0[0] + dx) * n1 + i0[1] + dy) * n1 + i0[2] + dz]
        return out

    x0, y0, z0 = lo[..., 0], lo[..., 1], lo[..., 2]
    x1, y1, z1 = hi[..., 0], hi[..., 1], hi[..., 2]
    return (at(x1, y1, z1) - at(x0, y1, z1) - at(x1, y0, z1) - at(x1, y1, z0)
            + at(x0, y0, z1) + at(x0, y1, z0) + at(x1, y0, z0) - at(x0, y0, z0))


def _d2(I, c, L, a):
    lobe, r = L // 3, (L - 1) // 2
    m, w = (lobe - 1) // 2, lobe - 1
    lo, hi = c - w, c + w + 1
    lo[:, a], hi[:, a] = c[:, a] - r, c[:, a] + r + 1
    whole = box_sums(I, lo, hi)
    lo[:, a], hi[:, a] = c[:, a] - m, c[:, a] + m + 1
    return whole - 3.0 * box_sums(I, lo, hi)


def _dmix(I, c, L, a, b):
    lobe, w = L // 3, L // 3 - 1
    out = 0.0
    for sa in (1, -1):
        for sb in (1, -1):
            lo, hi = c - w, c + w + 1
            for ax, sg in ((a, sa), (b, sb)):
                if sg > 0:
                    lo[:, ax], hi[:, ax] = c[:, ax] + 1, c[:, ax] + lobe + 1
                else:
                    lo[:, ax], hi[:, ax] = c[:, ax] - lobe, c[:, ax]
            out = out + sa * sb * box_sums(I, lo, hi)
    return out


def _det_at(I, c, L, w2=_W2, w3=_W3):
    norm = 1.0 / float(L) ** 3
    dxx, dyy, dzz = (_d2(I, c, L, a) * norm for a in range(3))
    dxy, dxz, dyz = (_dmix(I, c, L, a, b) * norm for a, b in ((0, 1), (0, 2), (1, 2)))
    return (dxx * dyy * dzz + 2.0 * w3 * dxy * dxz * dyz
            - w2 * (dxx * dyz**2 + dyy * dxz**2 + dzz * dxy**2))


def hessian_responses(I, *, sizes, step: int, sparse: bool = True) -> np.ndarray:
    """Numpy twin of :func:`canonforms.kernels.surf3d.hessian_responses`.

    Parameters
    ----------
    I : (N+1, N+1, N+1) float64
    sizes : sequence of int
    step : int
    sparse : bool
        Evaluate only lattice points whose filter cube (side ``L``) holds
        area (the others are zero up to ``1e-9 / L^3``), as the kernel does.

    Returns
    -------
    R : (S, n, n, n) float32, ``n = N // step``
    """
    I = np.asarray(I, np.float64)
    res = I.shape[0] - 1
    n = res // step
    g = np.arange(n) * step + step // 2
    C = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)  # (n^3, 3)
    R = np.zeros((len(sizes), n**3), np.float32)
    for s, L in enumerate(sizes):
        keep = slice(None)
        if sparse:
            r = (int(L) - 1) // 2
            keep = np.flatnonzero(box_sums(I, C - r, C + r + 1) > _SUPPORT_TOL)
        R[s, keep] = np.abs(_det_at(I, C[keep], int(L)))
    return R.reshape(len(sizes), n, n, n)


_NEIGH = np.array([(a, b, c, d) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) for d in (-1, 0, 1)
                   if (a, b, c, d) != (0, 0, 0, 0)])


def nms_refine(R, *, threshold: float):
    """Numpy twin of :func:`canonforms.kernels.surf3d.nms_refine` (same output, same order)."""
    R = np.asarray(R, np.float32)
    S, n = R.shape[0], R.shape[1]
    if S < 3 or n < 3:
        return np.zeros((0, 4)), np.zeros(0)
    inner = R[1:-1, 1:-1, 1:-1, 1:-1]
    cand = np.argwhere(inner > np.float32(threshold)) + 1  # (c, 4): (s, i, j, k)
    if cand.shape[0] == 0:
        return np.zeros((0, 4)), np.zeros(0)
    v = R[tuple(cand.T)]
    nb = cand[:, None, :] + _NEIGH[None]
    is_max = (R[nb[..., 0], nb[..., 1], nb[..., 2], nb[..., 3]] < v[:, None]).all(1)
    cand, v = cand[is_max], v[is_max].astype(np.float64)
    Rd = R.astype(np.float64)

    def at(ds=0, di=0, dj=0, dk=0):
        return Rd[cand[:, 0] + ds, cand[:, 1] + di, cand[:, 2] + dj, cand[:, 3] + dk]

    # order (i, j, k, s): shifts as (ds, di, dj, dk)
    unit = [(0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1), (1, 0, 0, 0)]
    neg = [tuple(-x for x in u) for u in unit]
    g = np.stack([(at(*unit[a]) - at(*neg[a])) * 0.5 for a in range(4)], 1)
    H = np.empty((cand.shape[0], 4, 4))
    for a in range(4):
        H[:, a, a] = at(*unit[a]) + at(*neg[a]) - 2.0 * v
        for b in range(a + 1, 4):
            pp = tuple(x + y for x, y in zip(unit[a], unit[b]))
            pm = tuple(x - y for x, y in zip(unit[a], unit[b]))
            mp = tuple(-x + y for x, y in zip(unit[a], unit[b]))
            mm = tuple(-x - y for x, y in zip(unit[a], unit[b]))
            H[:, a, b] = H[:, b, a] = (at(*pp) - at(*pm) - at(*mp) + at(*mm)) * 0.25
    ok = np.abs(np.linalg.det(H)) > 1e-300
    off = np.zeros_like(g)
    off[ok] = -np.linalg.solve(H[ok], g[ok][..., None])[..., 0]
    ok &= (np.abs(off) < 0.5).all(1)
    P = np.concatenate([cand[:, 1:4] + off[:, :3], cand[:, :1] + off[:, 3:]], 1)[ok]
    resp = (v + 0.5 * (g * off).sum(1))[ok]
    order = np.lexsort((P[:, 3], P[:, 2], P[:, 1], P[:, 0]))
    return P[order], resp[order]


def _window_offsets(radius: int) -> np.ndarray:
    o = np.arange(-radius, radius + 1)
    U = np.stack(np.meshgrid(o, o, o, indexing="ij"), -1).reshape(-1, 3)
    return U[(U**2).sum(1) <= radius * radius]


def keypoint_frames(I, keypoints, *, radius: int = 6, window: float = 2.0, sign_tol: float = 1e-9) -> np.ndarray:
    """Numpy twin of :func:`canonforms.kernels.surf3d.keypoint_frames`: ``(k, 3, 3)`` local axes (columns).

    ``radius``, ``window`` and ``sign_tol`` are the kernel module's
    ``ORIENTATION_RADIUS``, ``ORIENTATION_WINDOW`` and ``FRAME_SIGN_TOL``.
    """
    I = np.asarray(I, np.float64)
    K = np.asarray(keypoints, np.float64).reshape(-1, 4)
    if K.shape[0] == 0:
        return np.zeros((0, 3, 3))
    pc, sigma = K[:, None, :3] + 0.5, K[:, 3, None, None]  # corner coordinates
    d = np.broadcast_to(_window_offsets(radius)[None].astype(np.float64), (K.shape[0],) + _window_offsets(radius).shape)
    q = pc + sigma * d  # (k, w, 3)
    m = box_sums_frac(I, q - sigma, q + sigma)  # (k, w)
    gm = np.exp(-(d**2).sum(-1) / (2.0 * window**2)) * m
    M1 = np.einsum("kw,kwa->ka", gm, d)
    M2 = np.einsum("kw,kwa,kwb->kab", gm, d, d)
    _, vec = np.linalg.eigh(M2)  # ascending eigenvalues
    E = [vec[:, :, 2], vec[:, :, 1]]
    tn = (np.abs(gm) * np.linalg.norm(d, axis=-1) ** 3).sum(1)
    for a in range(2):
        t3 = (gm * np.einsum("kwa,ka->kw", d, E[a]) ** 3).sum(1)
        s = np.where(np.abs(t3) <= sign_tol * tn, (M1 * E[a]).sum(1), t3)
        E[a] = np.where((s < 0)[:, None], -E[a], E[a])
    return np.stack([E[0], E[1], np.cross(E[0], E[1])], -1)


def haar_descriptors(I, keypoints, *, cell: float, samples: int, frames=None) -> np.ndarray:
    """Numpy twin of :func:`canonforms.kernels.surf3d.haar_descriptors` (raw, ``(k, 162) float32``).

    ``frames (k, 3, 3)``: local axes (columns) the cube and the Haar responses are expressed in.
    """
    I = np.asarray(I, np.float64)
    K = np.asarray(keypoints, np.float64).reshape(-1, 4)
    if K.shape[0] == 0:
        return np.zeros((0, 162), np.float32)
    Rf = np.broadcast_to(np.eye(3), (K.shape[0], 3, 3)) if frames is None else np.asarray(frames, np.float64)
    sigma = K[:, 3]
    t = (np.arange(samples) + 0.5) / samples
    o1 = (np.arange(3)[:, None] - 1.5 + t[None]).ravel()  # (3 * samples,), cell-major
    O = np.stack(np.meshgrid(o1, o1, o1, indexing="ij"), -1)  # (3s, 3s, 3s, 3)
    off = O[None] * (cell * sigma)[:, None, None, None, None]  # (k, 3s, 3s, 3s, 3), frame coordinates
    q = K[:, None, None, None, :3] + 0.5 + np.einsum("kab,kxyzb->kxyza", Rf, off)  # corner coordinates
    hs = sigma[:, None, None, None, None]
    gs = 3.0 * cell * sigma * 0.25
    g = np.exp(-(off**2).sum(-1) / (2 * gs[:, None, None, None] ** 2)) / (8.0 * hs[..., 0] ** 3)
    lo, hi = q - hs, q + hs
    full = box_sums_frac(I, lo, hi)
    d = []
    for a in range(3):
        h2 = hi.copy()
        h2[..., a] = q[..., a]
        d.append((full - 2.0 * box_sums_frac(I, lo, h2)) * g)
    D = np.einsum("kba,kxyzb->kxyza", Rf, np.stack(d, -1))  # R^T d: (k, 3s, 3s, 3s, 3)
    k, s = K.shape[0], samples
    D = D.reshape(k, 3, s, 3, s, 3, s, 3).transpose(0, 1, 3, 5, 2, 4, 6, 7).reshape(k, 27, s**3, 3)
    out = np.concatenate([D.sum(2), np.abs(D).sum(2)], -1)  # (k, 27, 6)
    return out.reshape(k, 162).astype(np.float32)


# ----------------------------------------------------------------------------- pipeline

def _normalise_rows(D):
    nrm = np.linalg.norm(D, axis=1, keepdims=True)
    return np.where(nrm > 0, D / np.where(nrm > 0, nrm, 1), 0).astype(np.float32)


def detect(I, res: int, params: Surf3DParams, *, device=None, host: bool = False):
    """Keypoints ``(k, 4)`` = ``(x, y, z, sigma)`` in voxels and their responses, strongest first.

    Parameters
    ----------
    I : (N+1, N+1, N+1) float64 array, or the flat Warp array of
        :func:`canonforms.kernels.surf3d.integral_volume`
    res : int
        ``N``.
    params : Surf3DParams
        ``octaves``, ``base_step``, ``threshold`` and ``max_keypoints`` are used.
    device : None or str
        Warp devices run the response and suppression kernels; ``"opencl[:i]"``
        the response kernel (suppression in numpy).
    host : bool
        Use the numpy twins instead (a Warp ``I`` is copied to the host).

    Returns
    -------
    P : (k, 4) float64
    response : (k,) float64
    """
    from canonforms.kernels import resolve_device
    from canonforms.kernels import surf3d as K

    dev = resolve_device(device)
    steps = [params.base_step << o for o in range(params.octaves)]
    if dev.is_warp and not host:
        Rs = [K.hessian_responses(I, res, sizes=OCTAVE_SIZES[o], step=st, device=dev, as_numpy=False)
              for o, st in enumerate(steps)]
        thr = params.threshold * max(K.max_response(R) for R in Rs)
        found = [K.nms_refine((R, len(OCTAVE_SIZES[o]), res // st), threshold=thr, max_keypoints=1 << 18,
                              device=dev) for o, (R, st) in enumerate(zip(Rs, steps))]
    else:
        Ih = I.numpy().reshape((res + 1,) * 3) if hasattr(I, "numpy") else np.asarray(I, np.float64)
        if dev.is_opencl and not host:
            Rs = [K.hessian_responses(Ih, res, sizes=OCTAVE_SIZES[o], step=st, device=dev)
                  for o, st in enumerate(steps)]
        else:
            Rs = [hessian_responses(Ih, sizes=OCTAVE_SIZES[o], step=st) for o, st in enumerate(steps)]
        thr = params.threshold * max(float(R.max()) for R in Rs)
        found = [nms_refine(R, threshold=thr) for R in Rs]
    P, resp = [], []
    for o, (Po, ro) in enumerate(found):
        if Po.shape[0] == 0:
            continue
        sizes = OCTAVE_SIZES[o]
        L = sizes[0] + Po[:, 3] * (sizes[1] - sizes[0])
        vox = Po[:, :3] * steps[o] + steps[o] // 2
        P.append(np.concatenate([vox, (1.2 * L / 9.0)[:, None]], 1))
        resp.append(ro)
    if not P:
        return np.zeros((0, 4)), np.zeros(0)
    P, resp = np.concatenate(P), np.concatenate(resp)
    # strongest first; ties by position (order-free)
    order = np.lexsort((P[:, 3], P[:, 2], P[:, 1], P[:, 0], -resp))[: params.max_keypoints]
    return P[order], resp[order]


def describe(I, res: int, keypoints, params: Surf3DParams, *, device=None, host: bool = False) -> np.ndarray:
    """Unit-length 162-D descriptors ``(k, 162) float32`` of voxel keypoints (``detect``'s ``P``)."""
    from canonforms.kernels import resolve_device
    from canonforms.kernels import surf3d as K

    dev = resolve_device(device)
    if dev.is_warp and not host:
        R = K.keypoint_frames(I, res, keypoints, device=dev, as_warp=True) if params.orientation else None
        D = K.haar_descriptors(I, res, keypoints, cell=params.cell, samples=params.samples, frames=R, device=dev)
    else:
        Ih = I.numpy().reshape((res + 1,) * 3) if hasattr(I, "numpy") else np.asarray(I, np.float64)
        R = None
        if params.orientation:
            R = keypoint_frames(Ih, keypoints, radius=K.ORIENTATION_RADIUS, window=K.ORIENTATION_WINDOW,
                                sign_tol=float(K.FRAME_SIGN_TOL))
        D = haar_descriptors(Ih, keypoints, cell=params.cell, samples=params.samples, frames=R)
    return _normalise_rows(D)


def surf3d_features(V, F, *, params: Surf3DParams = Surf3DParams(), device=None,
                    host: bool = False) -> Surf3DFeatures:
    """3D SURF keypoints and descriptors of a mesh normalised into the unit ball.

    Parameters
    ----------
    V : (n, 3) float
        Vertices in ``[-1, 1]^3`` (e.g. :func:`~canonforms.retrieval.pose.normalise`).
    F : (m, 3) int
    params : Surf3DParams
    device : None or str
        ``"cpu"``, ``"cuda[:i]"`` (Warp kernels throughout, the grid stays on
        the device) or ``"opencl[:i]"`` (voxeliser and responses in OpenCL).
    host : bool
        After the voxeliser, run the numpy twins (tests and comparisons).

    Returns
    -------
    Surf3DFeatures
    """
    import time

    from canonforms.kernels import resolve_device
    from canonforms.kernels import surf3d as K
    from canonforms.kernels.voxel import voxelize_area, voxelize_area_warp

    if not isinstance(params, Surf3DParams):
        raise ValueError(f"params must be a Surf3DParams, got {type(params).__name__}")
    dev = resolve_device(device)
    res = params.resolution
    h = 2.0 / res
    t0 = time.perf_counter()
    if dev.is_warp and not host:
        grid, Q = voxelize_area_warp(V, F, resolution=res, density=params.density, device=dev)
        t1 = time.perf_counter()
        if dev.is_cpu:
            # numpy's cumsum beats Warp's one-thread CPU launch; the Warp array aliases Ih (and keeps it alive)
            import warp as wp

            Ih = integral_volume_cropped(grid.numpy().reshape(res, res, res), 1.0 / (Q * h * h))
            I = wp.array(Ih.ravel(), dtype=wp.float64, device="cpu", copy=False)
        else:
            I, _ = K.integral_volume(grid, device=dev, scale=1.0 / (Q * h * h))
    else:
        A = voxelize_area(V, F, resolution=res, density=params.density, device=dev)
        t1 = time.perf_counter()
        A /= h * h
        I = integral_volume(A)
    t2 = time.perf_counter()
    P, resp = detect(I, res, params, device=dev, host=host)
    t3 = time.perf_counter()
    D = describe(I, res, P, params, device=dev, host=host)
    t4 = time.perf_counter()
    tim = dict(voxelise=t1 - t0, integral=t2 - t1, detect=t3 - t2, describe=t4 - t3, total=t4 - t0)
    pts = -1.0 + (P[:, :3] + 0.5) * h
    return Surf3DFeatures(points=pts, sigma=P[:, 3] * h, response=resp, descriptors=D, timings=tim)
