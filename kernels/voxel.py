"""Surface-area voxeliser: the area of a triangle mesh inside each voxel of an ``N^3`` grid.

Data: a mesh ``V (n, 3)``, ``F (m, 3)`` already normalised into the cube
``[-extent, extent]^3`` (CM-BOF's normalisation,
:func:`canonforms.retrieval.pose.normalise`, puts it in the unit ball; the
default ``extent = 1`` grid is the ball's bounding cube).  The output is a
grid ``A (N, N, N) float64`` indexed ``[ix, iy, iz]`` (C order, ``z``
fastest); voxel ``(ix, iy, iz)`` is the half-open box
``[-extent + ix h, -extent + (ix + 1) h) x ...`` with ``h = 2 extent / N``.

Method: dense area-weighted sampling
------------------------------------
Triangle ``t`` with corners ``a, b, c``, area ``A_t`` and longest edge
``e_t`` is split into ``s_t^2`` congruent sub-triangles (the regular
subdivision of each edge into ``s_t`` parts), with
``s_t = clip(ceil(density * e_t / h), 1, MAX_SUBDIVISION)``.  Each
sub-triangle carries ``A_t / s_t^2`` and deposits it whole in the voxel
containing its centroid (points on the grid's boundary or outside it are
clamped to the nearest boundary voxel, so nothing is lost).

Error: a sub-triangle's diameter is at most ``e_t / s_t <= h / density``, so
area is misattributed only by sub-triangles straddling a voxel face, all
within ``h / density`` of it, and only to the face-adjacent voxel.  A mesh
whose triangles each lie inside one voxel is voxelised exactly (the tests
check one).  The total is conserved exactly in fixed point (below).

Deterministic accumulation: each sub-triangle's area is quantised to an
integer number of units ``Q^-1`` with ``Q = 2^52 / total_area`` and added with
64-bit integer atomics, which are associative: the grid is bit-identical
whatever the thread order, on every backend.  Quantisation changes a voxel by
at most ``0.5 / Q`` a sample (about ``1e-16`` of the total area); the grid
then sums to the quantised total, within ``samples * 2^-53`` relative of the
float64 sum of the triangle areas (tests: ``1e-9``).  Sample positions are
float64 on every backend; a centroid within rounding of a voxel face may land
in either neighbour on different backends (never observed in the tests).

Backends: Warp (``"cpu"``, ``"cuda[:i]"``; one thread a triangle looping over
its samples) and OpenCL (``kernels/cl/voxel.cl``, the same loop, needs
``cl_khr_fp64`` and ``cl_khr_int64_base_atomics``).  :func:`reference_voxelize_area`
is the numpy reference the tests compare against.
"""

from __future__ import annotations

import functools

import numpy as np

from .device import Device, opencl_context, opencl_program, resolve_device, warp
from ._mesh_input import check_mesh

__all__ = [
    "MAX_SUBDIVISION",
    "MAX_RESOLUTION",
    "voxelize_area",
    "voxelize_area_warp",
    "reference_voxelize_area",
]

#: largest number of parts a triangle edge is cut into (``s_t^2`` samples a triangle at most)
MAX_SUBDIVISION = 1024
#: largest grid side accepted (1024^3 int64 is 8 GiB)
MAX_RESOLUTION = 1024

wp = warp()
wp.set_module_options({"enable_backward": False})


# ----------------------------------------------------------------------------- Warp kernel

@wp.func
def _voxel_of(p: wp.vec3d, lo: wp.float64, inv_h: wp.float64, res: int):
    ix = wp.clamp(int(wp.floor((p[0] - lo) * inv_h)), 0, res - 1)
    iy = wp.clamp(int(wp.floor((p[1] - lo) * inv_h)), 0, res - 1)
    iz = wp.clamp(int(wp.floor((p[2] - lo) * inv_h)), 0, res - 1)
    return (ix * res + iy) * res + iz


@wp.kernel
def _voxelize_kernel(
    V: wp.array(dtype=wp.vec3d),
    F: wp.array(dtype=wp.vec3i),
    lo: wp.float64,
    h: wp.float64,
    density: wp.float64,
    max_sub: int,
    res: int,
    Q: wp.float64,
    grid: wp.array(dtype=wp.int64),
):
    t = wp.tid()
    f = F[t]
    a = V[f[0]]
    b = V[f[1]]
    c = V[f[2]]
    u = b - a
    v = c - a
    area = wp.float64(0.5) * wp.length(wp.cross(u, v))
    if area <= wp.float64(0.0):
        return
    e = wp.max(wp.length(u), wp.max(wp.length(v), wp.length(c - b)))
    s = wp.clamp(int(wp.ceil(density * e / h)), 1, max_sub)
    fs = wp.float64(s)
    q = wp.int64(wp.round(area / (fs * fs) * Q))
    inv_h = wp.float64(1.0) / h
    third = wp.float64(1.0) / wp.float64(3.0)
    for i in range(s):
        for j in range(s - i):
            # "up" sub-triangle (i, j): centroid at barycentric ((i + 1/3) / s, (j + 1/3) / s)
            p = a + u * ((wp.float64(i) + third) / fs) + v * ((wp.float64(j) + third) / fs)
            wp.atomic_add(grid, _voxel_of(p, lo, inv_h, res), q)
            if i + j <= s - 2:
                # "down" sub-triangle: centroid at ((i + 2/3) / s, (j + 2/3) / s)
                p2 = a + u * ((wp.float64(i) + wp.float64(2.0) * third) / fs) \
                    + v * ((wp.float64(j) + wp.float64(2.0) * third) / fs)
                wp.atomic_add(grid, _voxel_of(p2, lo, inv_h, res), q)


# ----------------------------------------------------------------------------- validation

def _check(V, F, resolution, density, extent):
    V, F = check_mesh(V, F, allow_empty=False)
    if isinstance(resolution, (bool, np.bool_)) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be an int, got {resolution!r}")
    if not 2 <= int(resolution) <= MAX_RESOLUTION:
        raise ValueError(f"resolution must be in 2..{MAX_RESOLUTION}, got {resolution}")
    density = float(density)
    if not (np.isfinite(density) and density > 0):
        raise ValueError(f"density must be a positive number, got {density!r}")
    extent = float(extent)
    if not (np.isfinite(extent) and extent > 0):
        raise ValueError(f"extent must be a positive number, got {extent!r}")
    return V, F, int(resolution), density, extent


def _areas(V, F) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


def _scale(V, F) -> float:
    total = float(_areas(V, F).sum())
    if not total > 0:
        raise ValueError("the mesh has zero surface area (every triangle is degenerate)")
    return float(2.0**52) / total


# ----------------------------------------------------------------------------- launchers

def voxelize_area_warp(V, F, *, resolution: int = 256, density: float = 2.0, extent: float = 1.0,
                       device=None):
    """The fixed-point area grid left on a Warp device, for kernels that follow.

    Parameters are those of :func:`voxelize_area` (``device`` must be a Warp
    device).

    Returns
    -------
    grid : warp.array (N^3,) int64
        Area a voxel in units of ``1 / Q`` (flattened ``[ix, iy, iz]``).
    Q : float
        Units per unit of area.
    """
    V, F, res, density, extent = _check(V, F, resolution, density, extent)
    dev = resolve_device(device)
    if not dev.is_warp:
        raise ValueError(f"voxelize_area_warp needs a Warp device, got {dev.name}")
    Q = _scale(V, F)
    name = dev.warp_name
    grid = wp.zeros(res**3, dtype=wp.int64, device=name)
    h = 2.0 * extent / res
    wp.launch(
        _voxelize_kernel, dim=F.shape[0],
        inputs=[wp.array(V, dtype=wp.vec3d, device=name), wp.array(F.astype(np.int32), dtype=wp.vec3i, device=name),
                wp.float64(-extent), wp.float64(h), wp.float64(density), MAX_SUBDIVISION, res, wp.float64(Q), grid],
        device=name,
    )
    return grid, Q


@functools.lru_cache(maxsize=None)
def _cl_kernel(index: int):
    import pyopencl as cl

    return cl.Kernel(opencl_program(index, "voxel.cl"), "voxelize_area")


def _voxelize_opencl(V, F, res, density, extent, dev: Device, Q: float) -> np.ndarray:
    import pyopencl as cl

    ctx, queue, _ = opencl_context(dev.index)
    mf = cl.mem_flags
    Vb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(V, np.float64))
    Fb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(F, np.int32))
    out = np.zeros(res**3, np.int64)
    Gb = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=out)
    _cl_kernel(dev.index)(
        queue, (F.shape[0],), None, Vb, Fb, np.float64(-extent), np.float64(2.0 * extent / res),
        np.float64(density), np.int32(MAX_SUBDIVISION), np.int32(res), np.float64(Q), Gb,
    )
    cl.enqueue_copy(queue, out, Gb)
    queue.finish()
    return out


def voxelize_area(V, F, *, resolution: int = 256, density: float = 2.0, extent: float = 1.0,
                  device=None) -> np.ndarray:
    """Surface area of the mesh inside each voxel of an ``N^3`` grid.

    Parameters
    ----------
    V : (n, 3) float
        Vertices, normalised into ``[-extent, extent]^3`` (outside points are
        clamped to the boundary voxels).
    F : (m, 3) int
        Triangles; degenerate ones contribute nothing.
    resolution : int
        Grid side ``N`` (Knopp et al. 2010: 256).
    density : float
        Samples per voxel side along a triangle's longest edge (see the
        module docstring: the sampling error is confined to ``h / density``
        of the voxel faces).
    extent : float
        Half side of the cube the grid covers, centred at the origin.
    device : None or str
        ``"cpu"``, ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``.

    Returns
    -------
    A : (N, N, N) float64
        Area a voxel, indexed ``[ix, iy, iz]``; ``A.sum()`` equals the mesh's
        area to ``1e-9`` relative.

    Raises
    ------
    ValueError
        Bad shapes or dtypes, NaN, indices out of range, no triangle, zero
        total area, or a resolution, density or extent out of range.
    """
    V, F, res, density, extent = _check(V, F, resolution, density, extent)
    dev = resolve_device(device)
    Q = _scale(V, F)
    if dev.is_warp:
        grid, Q = voxelize_area_warp(V, F, resolution=res, density=density, extent=extent, device=dev)
        counts = grid.numpy()
    else:
        counts = _voxelize_opencl(V, F, res, density, extent, dev, Q)
    return (counts.astype(np.float64) / Q).reshape(res, res, res)


def reference_voxelize_area(V, F, *, resolution: int = 256, density: float = 2.0,
                            extent: float = 1.0) -> np.ndarray:
    """Numpy reference of :func:`voxelize_area` (same sampling, float64 sums; tests only).

    Returns ``(N, N, N) float64``; equal to the kernels' grid up to their
    fixed-point quantisation (``samples / 2^53`` of the total area).
    """
    V, F, res, density, extent = _check(V, F, resolution, density, extent)
    h = 2.0 * extent / res
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    u, v = b - a, c - a
    area = _areas(V, F)
    e = np.maximum(np.linalg.norm(u, axis=1), np.maximum(np.linalg.norm(v, axis=1), np.linalg.norm(c - b, axis=1)))
    s = np.clip(np.ceil(density * e / h), 1, MAX_SUBDIVISION).astype(np.int64)
    s[area <= 0] = 0
    out = np.zeros(res**3, np.float64)
    for sv in np.unique(s[s > 0]):
        sel = np.flatnonzero(s == sv)
        i, j = np.meshgrid(np.arange(sv), np.arange(sv), indexing="ij")
        up = (i + j) <= sv - 1
        down = (i + j) <= sv - 2
        bary = np.concatenate([
            np.stack([(i[up] + 1 / 3) / sv, (j[up] + 1 / 3) / sv], 1),
            np.stack([(i[down] + 2 / 3) / sv, (j[down] + 2 / 3) / sv], 1),
        ])  # (s^2, 2)
        P = a[sel, None] + u[sel, None] * bary[None, :, :1] + v[sel, None] * bary[None, :, 1:]  # (k, s^2, 3)
        idx = np.clip(np.floor((P + extent) / h).astype(np.int64), 0, res - 1)
        flat = ((idx[..., 0] * res + idx[..., 1]) * res + idx[..., 2]).ravel()
        w = np.repeat(area[sel] / float(sv * sv), bary.shape[0])
        out += np.bincount(flat, weights=w, minlength=out.size)
    return out.reshape(res, res, res)
