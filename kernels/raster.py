"""Orthographic depth rasteriser: many views of one triangle mesh in one launch.

The mesh is assumed normalised into the unit ball (centroid at the origin,
largest radial distance 1, as CM-BOF does).  A view is a unit direction
``d``: the camera sits at ``+d`` and looks toward the origin, the view volume
is ``[-1, 1]^2`` in the image plane and ``p . d in [-1, 1]`` in depth.

Conventions
-----------
Image frame (:func:`view_basis`)
    For each direction ``d`` the image axes are ``u`` (columns, left to right)
    and ``w`` (rows, bottom to top), an orthonormal basis of the plane
    perpendicular to ``d`` with ``u x w = d`` (the image is not mirrored, as
    seen by a viewer at ``+d``).  Default rule: ``up = +z`` unless
    ``|d . z| > 0.99``, then ``up = +y``; ``u = normalize(up x d)``,
    ``w = d x u``.  ``up=`` overrides ``up`` per view.
Pixels
    The centre of pixel (row ``r``, column ``c``) is the image point
    ``x = -1 + (c + 0.5) * 2 / res`` along ``u`` and
    ``y = 1 - (r + 0.5) * 2 / res`` along ``w``.  A pixel shows the surface
    hit by the orthographic ray through its centre (point sampling, no
    anti-aliasing).
Depth
    ``(1 - p . d) / 2`` in ``[0, 1]``, 0 nearest to the camera; background is
    ``1.0``; the nearest surface wins (z-buffer minimum).  Fragments with depth
    outside ``[0, 1]`` and triangles outside the image are clipped per pixel.
Faces (``return_faces``)
    The index of the triangle whose fragment won the depth test, -1 for
    background: a second launch recomputes every fragment with the same
    arithmetic and keeps, by ``atomic_min`` on the index, the triangles whose
    depth equals the stored one bit for bit (ties: the smallest index).
Fill rule
    A pixel centre is inside a triangle if it is strictly inside all three
    edges; a centre lying exactly on an edge is resolved by a fixed
    infinitesimal displacement of the sample point (``(eps, eps^2)`` in
    (column, row) pixel units), the symbolic-perturbation form of the usual
    top-left rule.  Each edge function is evaluated from the two endpoints
    in a canonical order (by projected column, then row), so the two
    triangles sharing an edge compute bit-identical values of opposite sign:
    a pixel centre on a shared edge is covered by exactly one of them, and a
    closed mesh has no cracks.  Per row, only the columns between the three
    edge lines (solved in closed form, widened by ``_SPAN_PAD`` pixels) are
    tested, so a triangle costs about its area in pixel tests, not its
    bounding box.  Both orientations render (no back-face culling).  Triangles whose projected area is below
    ``DEGENERATE_AREA_PX2`` (pixel units squared) are skipped.

Arithmetic: vertices are projected once per view in float32 (so every
triangle sees bit-identical coordinates for a shared vertex).  Warp evaluates
edge functions as float64 products of float32 differences, which are exact
and so immune to the compiler fusing multiply-adds (nvcc does); the OpenCL
source evaluates them in float32 with ``FP_CONTRACT OFF``.  Depth agrees with
a float64 ray caster to about 1e-6 away from edges (tests: < 1e-5).  Pixels
whose centre lies within float32 rounding of an edge may differ from exact
arithmetic; a centre within rounding of a vertex shared by a fan could in
principle be missed (never observed; the tests place samples exactly on
vertices and edges).

Backends: Warp (``"cpu"``, ``"cuda[:i]"``: one thread per (view, triangle) on
CUDA, one thread per view looping over the triangles on the CPU, where Warp
runs a launch on one thread anyway; ``wp.atomic_min`` on the float depth
buffer) and OpenCL (``"opencl[:i]"``, ``kernels/cl/raster.cl``: one work-item
per (triangle, view), ``atomic_min`` on the float bits as ``int``, which order
like the floats because every stored depth is non-negative).  Results of the
backends agree to float32 rounding (coverage may differ on pixels whose centre
lies within rounding of an edge).
"""

from __future__ import annotations

import functools

import numpy as np

from .device import Device, opencl_context, opencl_program, resolve_device, warp
from ._mesh_input import check_mesh

__all__ = ["render_depth", "view_basis", "MAX_COORDINATE", "DEGENERATE_AREA_PX2"]

#: Largest |coordinate| accepted.  Meshes belong in the unit ball; far-away
#: geometry is clipped, but past this bound float32 edge functions at 8192
#: pixels could overflow, so it is rejected instead.
MAX_COORDINATE = 1.0e6
_MAX_RESOLUTION = 8192
#: Triangles whose projected area (twice the signed area, in pixels squared) is
#: at most this are skipped as degenerate.  It lives here rather than in
#: ``canon.tolerances.TOL`` because ``kernels`` must not import ``canon``.
DEGENERATE_AREA_PX2 = 1e-9

wp = warp()
# forward-only kernels: no adjoints to generate, half the compile time
wp.set_module_options({"enable_backward": False})

#: widening of the per-row column span (pixels): far above the float32 rounding of
#: the edge-function inputs (about 1e-4 pixel at 8192 pixels), so the span never
#: cuts off a pixel the exact test would accept
_SPAN_PAD = wp.constant(0.01)


# ----------------------------------------------------------------------------- Warp kernel

@wp.func
def _edge(ax: float, ay: float, bx: float, by: float, px: float, py: float):
    # twice the signed area of (a, b, p).  The float32 differences are exact-rounded
    # once; their float64 products are exact, so the result does not depend on
    # whether the compiler fuses multiply and subtract (nvcc does): the edge shared
    # by two triangles gives bit-identical values in both.
    return wp.float64(bx - ax) * wp.float64(py - ay) - wp.float64(by - ay) * wp.float64(px - ax)


@wp.func
def _tie_sign(ax: float, ay: float, bx: float, by: float):
    # sign of the edge function at p + (eps, eps^2) when it vanishes at p:
    # the gradient is (-(by - ay), bx - ax)
    if by != ay:
        return wp.where(by > ay, -1.0, 1.0)
    return wp.where(bx > ax, 1.0, -1.0)


@wp.func
def _inside(e: wp.float64, s: float, tie: float):
    # s: +1 / -1 such that s * e > 0 inside the triangle
    if e != wp.float64(0.0):
        return wp.float64(s) * e > wp.float64(0.0)
    return s * tie > 0.0


@wp.func
def _edge_slope(ax: float, ay: float, bx: float, by: float, s: float):
    # The edge line crosses row py at px = ax + (bx - ax) / (by - ay) * (py - ay);
    # s * e >= 0 puts px below that crossing when s * (by - ay) > 0 (side = +1),
    # above it when < 0 (side = -1); a horizontal edge bounds no column (side = 0).
    dy = wp.float64(by - ay)
    side = wp.float64(0.0)
    slope = wp.float64(0.0)
    if dy != wp.float64(0.0):
        slope = wp.float64(bx - ax) / dy
        side = wp.where(wp.float64(s) * dy > wp.float64(0.0), wp.float64(1.0), wp.float64(-1.0))
    return wp.vec2d(slope, side)


@wp.func
def _row_span(ax: float, ay: float, es: wp.vec2d, py: float, span: wp.vec2d):
    x = wp.float64(ax) + es[0] * wp.float64(py - ay)
    if es[1] > wp.float64(0.0):
        return wp.vec2d(span[0], wp.min(span[1], x + wp.float64(_SPAN_PAD)))
    if es[1] < wp.float64(0.0):
        return wp.vec2d(wp.max(span[0], x - wp.float64(_SPAN_PAD)), span[1])
    return span


@wp.kernel
def _project_kernel(
    V: wp.array(dtype=wp.vec3),
    basis: wp.array(dtype=wp.mat33),
    res: int,
    P: wp.array2d(dtype=wp.vec3),
):
    # (column, row, depth) of every vertex in every view: computed once here, so the
    # triangles sharing a vertex read bit-identical coordinates
    view, i = wp.tid()
    B = basis[view]
    p = V[i]
    hres = float(res) * 0.5
    x = (B[0, 0] * p[0] + B[0, 1] * p[1] + B[0, 2] * p[2] + 1.0) * hres - 0.5
    y = (1.0 - (B[1, 0] * p[0] + B[1, 1] * p[1] + B[1, 2] * p[2])) * hres - 0.5
    z = (1.0 - (B[2, 0] * p[0] + B[2, 1] * p[1] + B[2, 2] * p[2])) * 0.5
    P[view, i] = wp.vec3(x, y, z)


@wp.func
def _canonical_edge(xa: float, ya: float, xb: float, yb: float):
    # the edge a -> b with its endpoints in canonical order (smaller column, then smaller row
    # first), and o = +1 when that order is a -> b, -1 when it is b -> a
    if xb < xa or (xb == xa and yb < ya):
        return xb, yb, xa, ya, -1.0
    return xa, ya, xb, yb, 1.0


@wp.func
def _raster_triangle(
    P: wp.array2d(dtype=wp.vec3),
    F: wp.array(dtype=wp.vec3i),
    view: int,
    t: int,
    res: int,
    min_area: float,
    depth: wp.array3d(dtype=float),
    face_pass: int,
    faces: wp.array3d(dtype=int),
):
    f = F[t]
    q0 = P[view, f[0]]
    q1 = P[view, f[1]]
    q2 = P[view, f[2]]
    x0 = q0[0]
    y0 = q0[1]
    z0 = q0[2]
    x1 = q1[0]
    y1 = q1[1]
    z1 = q1[2]
    x2 = q2[0]
    y2 = q2[1]
    z2 = q2[2]

    area = _edge(x0, y0, x1, y1, x2, y2)
    if wp.abs(area) <= wp.float64(min_area):
        return
    sgn = wp.where(area > wp.float64(0.0), 1.0, -1.0)

    fres = float(res - 1)
    cmin = wp.max(wp.ceil(wp.min(x0, wp.min(x1, x2))), 0.0)
    cmax = wp.min(wp.floor(wp.max(x0, wp.max(x1, x2))), fres)
    rmin = wp.max(wp.ceil(wp.min(y0, wp.min(y1, y2))), 0.0)
    rmax = wp.min(wp.floor(wp.max(y0, wp.max(y1, y2))), fres)
    if cmin > cmax or rmin > rmax:
        return

    # canonical endpoint order per edge; o = +1 when it follows the triangle's order
    # edge A: p1 -> p2 (opposite p0), edge B: p2 -> p0, edge C: p0 -> p1
    ax0, ay0, ax1, ay1, oA = _canonical_edge(x1, y1, x2, y2)
    bx0, by0, bx1, by1, oB = _canonical_edge(x2, y2, x0, y0)
    cx0, cy0, cx1, cy1, oC = _canonical_edge(x0, y0, x1, y1)
    tA = _tie_sign(ax0, ay0, ax1, ay1)
    tB = _tie_sign(bx0, by0, bx1, by1)
    tC = _tie_sign(cx0, cy0, cx1, cy1)
    sA = oA * sgn
    sB = oB * sgn
    sC = oC * sgn
    zlo = wp.min(z0, wp.min(z1, z2))
    zhi = wp.max(z0, wp.max(z1, z2))

    eA_s = _edge_slope(ax0, ay0, ax1, ay1, sA)
    eB_s = _edge_slope(bx0, by0, bx1, by1, sB)
    eC_s = _edge_slope(cx0, cy0, cx1, cy1, sC)
    r0 = int(rmin)
    r1 = int(rmax)
    for r in range(r0, r1 + 1):
        py = float(r)
        # conservative column span of this row (solved from the three edge lines, widened
        # by _SPAN_PAD pixels); the exact per-pixel test below decides coverage
        span = wp.vec2d(wp.float64(cmin), wp.float64(cmax))
        span = _row_span(ax0, ay0, eA_s, py, span)
        span = _row_span(bx0, by0, eB_s, py, span)
        span = _row_span(cx0, cy0, eC_s, py, span)
        if span[0] > span[1]:
            continue
        c0 = int(wp.ceil(span[0]))
        c1 = int(wp.floor(span[1]))
        for c in range(c0, c1 + 1):
            px = float(c)
            eA = _edge(ax0, ay0, ax1, ay1, px, py)
            eB = _edge(bx0, by0, bx1, by1, px, py)
            eC = _edge(cx0, cy0, cx1, cy1, px, py)
            if _inside(eA, sA, tA) and _inside(eB, sB, tB) and _inside(eC, sC, tC):
                # oriented edge functions: weight of the opposite vertex
                l0 = wp.float64(oA) * eA
                l1 = wp.float64(oB) * eB
                l2 = wp.float64(oC) * eC
                z = float(
                    (l0 * wp.float64(z0) + l1 * wp.float64(z1) + l2 * wp.float64(z2)) / (l0 + l1 + l2)
                )
                # rounding on slivers can push the interpolant past the vertices' depths
                z = wp.clamp(z, zlo, zhi)
                if z >= 0.0 and z <= 1.0:
                    if face_pass == 0:
                        wp.atomic_min(depth, view, r, c, z)
                    elif z == depth[view, r, c]:
                        # second pass: the same arithmetic recomputes the winning depth
                        # bit-identically; ties go to the smallest triangle index
                        wp.atomic_min(faces, view, r, c, t)


@wp.kernel
def _raster_kernel(
    P: wp.array2d(dtype=wp.vec3),
    F: wp.array(dtype=wp.vec3i),
    res: int,
    min_area: float,
    per_thread: int,
    depth: wp.array3d(dtype=float),
    face_pass: int,
    faces: wp.array3d(dtype=int),
):
    # per_thread = 1 on CUDA (one thread per (view, triangle)); on the CPU, where Warp
    # runs a launch on one thread, a longer loop per thread saves the per-thread cost
    view, chunk = wp.tid()
    m = F.shape[0]
    t0 = chunk * per_thread
    t1 = wp.min(t0 + per_thread, m)
    for t in range(t0, t1):
        _raster_triangle(P, F, view, t, res, min_area, depth, face_pass, faces)


@wp.kernel
def _to_uint8_kernel(depth: wp.array(dtype=wp.float32), img: wp.array(dtype=wp.uint8)):
    # the 8-bit image SIFT runs on (retrieval.features.depth_to_uint8): near bright,
    # round(255 (1 - d)) half to even, clipped to [1, 255] on the surface, background 0
    i = wp.tid()
    d = depth[i]
    v = int(0)
    if d < 1.0:
        v = int(wp.clamp(wp.rint(255.0 * (1.0 - d)), 1.0, 255.0))
    img[i] = wp.uint8(v)


# ----------------------------------------------------------------------------- host side

def view_basis(directions, up=None) -> np.ndarray:
    """Image frames of orthographic views.

    Parameters
    ----------
    directions : (k, 3) float
        View directions (camera at ``+d`` looking at the origin).  Non-unit
        directions are normalised; zero or non-finite ones raise ValueError.
    up : (k, 3) or (3,) float, optional
        Up hints replacing the default rule (``+z``, or ``+y`` when
        ``|d . z| > 0.99``).  Must not be parallel to the direction.

    Returns
    -------
    B : (k, 3, 3) float64
        Rows ``(u, w, d)``: image column axis, image row axis (pointing up),
        unit direction; orthonormal with ``u x w = d``.
    """
    D = np.asarray(directions)
    if D.ndim == 1 and D.shape == (3,):
        D = D[None]
    if D.ndim != 2 or D.shape[1] != 3:
        raise ValueError(f"directions must be (k, 3), got shape {np.shape(directions)}")
    if not np.issubdtype(D.dtype, np.number) or np.iscomplexobj(D):
        raise ValueError(f"directions must be real numbers, got dtype {D.dtype}")
    D = D.astype(np.float64)
    if not np.all(np.isfinite(D)):
        raise ValueError("directions contain NaN or inf")
    norms = np.linalg.norm(D, axis=1)
    if np.any(norms <= 1e-12):
        bad = int(np.argmin(norms))
        raise ValueError(f"direction {bad} has zero length: {D[bad].tolist()}")
    D = D / norms[:, None]
    k = D.shape[0]
    if up is None:
        U = np.tile([0.0, 0.0, 1.0], (k, 1))
        U[np.abs(D[:, 2]) > 0.99] = [0.0, 1.0, 0.0]
    else:
        U = np.asarray(up, dtype=np.float64)
        if U.shape == (3,):
            U = np.tile(U, (k, 1))
        if U.shape != (k, 3):
            raise ValueError(f"up must be (3,) or ({k}, 3) like directions, got shape {np.shape(up)}")
        if not np.all(np.isfinite(U)):
            raise ValueError("up contains NaN or inf")
    u = np.cross(U, D)
    nu = np.linalg.norm(u, axis=1)
    if np.any(nu <= 1e-9 * np.maximum(np.linalg.norm(U, axis=1), 1e-300)):
        bad = int(np.argmin(nu))
        raise ValueError(f"up vector {bad} is zero or parallel to its direction: up={U[bad].tolist()}")
    u /= nu[:, None]
    w = np.cross(D, u)
    return np.stack([u, w, D], axis=1)


def _check_resolution(resolution):
    if isinstance(resolution, (bool, np.bool_)) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be an int, got {resolution!r}")
    if not 1 <= int(resolution) <= _MAX_RESOLUTION:
        raise ValueError(f"resolution must be in 1..{_MAX_RESOLUTION}, got {resolution}")
    return int(resolution)


def render_depth(V, F, directions, *, resolution=256, device=None, up=None, as_uint8=False,
                 return_faces=False):
    """Orthographic depth images of a mesh from ``k`` directions, all in one launch.

    Parameters
    ----------
    V : (n, 3) float
        Vertex positions, normalised into the unit ball (geometry outside the
        view volume is clipped, not an error; ``|V| <= MAX_COORDINATE``).
    F : (m, 3) int
        Triangles (any orientation; degenerate ones are skipped).
    directions : (k, 3) float
        View directions; normalised if not unit length (see :func:`view_basis`).
    resolution : int
        Image side in pixels.
    device : None or str
        ``"cpu"``, ``"cuda[:i]"`` (Warp) or ``"opencl[:i]"``; see
        :mod:`canonforms.kernels.device`.
    up : (k, 3) or (3,) float, optional
        Per-view up hints (see :func:`view_basis`).
    as_uint8 : bool
        Return the 8-bit images CM-BOF's SIFT runs on instead, converted on
        the device (a quarter of the bytes to copy back): exactly
        :func:`canonforms.retrieval.features.depth_to_uint8` of the depth
        images (``round(255 (1 - depth))`` half to even, clipped to
        ``[1, 255]`` on the surface, background 0).
    return_faces : bool
        Also return, per pixel, the index of the triangle seen there (for
        shading by its normal).  A second pass over the triangles recomputes
        every fragment's depth with the same arithmetic and keeps the smallest
        triangle index whose fragment equals the stored depth bit for bit, so
        the face image is deterministic (ties between coplanar fragments go
        to the smallest index) and consistent with the depth image: a pixel
        has a face exactly when its depth is below 1.

    Returns
    -------
    depth : (k, resolution, resolution) float32, or uint8 with ``as_uint8``
        ``(1 - p . d) / 2`` of the nearest surface point, 1.0 for background;
        row 0 is the top of the image (largest ``w``), column 0 its left
        (smallest ``u``).  Conventions are in the module docstring.
    faces : (k, resolution, resolution) int32, only with ``return_faces``
        Index into ``F`` of the triangle seen at each pixel, -1 for background.
    """
    V, F = check_mesh(V, F, max_coordinate=MAX_COORDINATE)
    res = _check_resolution(resolution)
    B = view_basis(directions, up)
    dev = resolve_device(device)
    k, m = B.shape[0], F.shape[0]
    if k == 0 or m == 0:
        img = np.zeros((k, res, res), np.uint8) if as_uint8 else np.ones((k, res, res), np.float32)
        return (img, np.full((k, res, res), -1, np.int32)) if return_faces else img
    if dev.is_warp:
        return _render_warp(V, F, B, res, dev, as_uint8=as_uint8, return_faces=return_faces)
    return _render_opencl(V, F, B, res, dev, as_uint8=as_uint8, return_faces=return_faces)


def _face_image(faces: np.ndarray, m: int) -> np.ndarray:
    # the face buffer starts at m (above every index) for atomic_min; background -> -1
    faces = faces.astype(np.int32, copy=False)
    faces[faces >= m] = -1
    return faces


def _render_warp(V, F, B, res: int, dev: Device, per_thread: int | None = None, as_uint8=False,
                 return_faces=False):
    name = dev.warp_name
    k, m = B.shape[0], F.shape[0]
    Vw = wp.array(V.astype(np.float32), dtype=wp.vec3, device=name)
    Fw = wp.array(F.astype(np.int32), dtype=wp.vec3i, device=name)
    Bw = wp.array(B.astype(np.float32), dtype=wp.mat33, device=name)
    P = wp.empty((k, V.shape[0]), dtype=wp.vec3, device=name)
    wp.launch(_project_kernel, dim=(k, V.shape[0]), inputs=[Vw, Bw, res, P], device=name)
    depth = wp.full((k, res, res), 1.0, dtype=wp.float32, device=name)
    if per_thread is None:
        per_thread = m if name == "cpu" else 1
    chunks = (m + per_thread - 1) // per_thread
    faces = wp.full((k, res, res) if return_faces else (1, 1, 1), m, dtype=wp.int32, device=name)
    for face_pass in range(2 if return_faces else 1):
        wp.launch(
            _raster_kernel,
            dim=(k, chunks),
            inputs=[P, Fw, res, float(DEGENERATE_AREA_PX2), per_thread, depth, face_pass, faces],
            device=name,
        )
    if as_uint8:
        img = wp.empty((k, res, res), dtype=wp.uint8, device=name)
        wp.launch(_to_uint8_kernel, dim=k * res * res, inputs=[depth.flatten(), img.flatten()], device=name)
        out = img.numpy()
    else:
        out = depth.numpy()
    return (out, _face_image(faces.numpy(), m)) if return_faces else out


def _uint8_on_device(depth, device=None) -> np.ndarray:
    """The device conversion of ``render_depth(..., as_uint8=True)`` applied to given depths (tests)."""
    D = np.ascontiguousarray(depth, np.float32)
    dev = resolve_device(device)
    if dev.is_warp:
        img = wp.empty(D.size, dtype=wp.uint8, device=dev.warp_name)
        wp.launch(_to_uint8_kernel, dim=D.size, inputs=[wp.array(D.ravel(), dtype=wp.float32, device=dev.warp_name),
                                                        img], device=dev.warp_name)
        return img.numpy().reshape(D.shape)
    import pyopencl as cl

    ctx, queue, _ = opencl_context(dev.index)
    _, to_uint8 = _opencl_kernel(dev.index)
    out = np.empty(D.shape, np.uint8)
    Db = cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=D)
    Ib = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, size=max(1, out.nbytes))
    to_uint8(queue, (D.size,), None, Db, Ib)
    cl.enqueue_copy(queue, out, Ib)
    queue.finish()
    return out


@functools.lru_cache(maxsize=None)
def _opencl_kernel(index: int):
    import pyopencl as cl

    prg = opencl_program(index, "raster.cl")
    return cl.Kernel(prg, "raster_depth"), cl.Kernel(prg, "depth_to_uint8")


def _render_opencl(V, F, B, res: int, dev: Device, as_uint8=False, return_faces=False):
    import pyopencl as cl

    ctx, queue, _ = opencl_context(dev.index)
    kernel, to_uint8 = _opencl_kernel(dev.index)
    k, m = B.shape[0], F.shape[0]
    mf = cl.mem_flags
    Vb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(V, np.float32))
    Fb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(F, np.int32))
    Bb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(B, np.float32))
    out = np.ones((k, res, res), np.float32)
    Db = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=out)
    faces = np.full((k, res, res) if return_faces else (1,), m, np.int32)
    Sb = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=faces)
    for face_pass in range(2 if return_faces else 1):
        kernel(
            queue, (m, k), None, Vb, Fb, Bb, np.int32(m), np.int32(res),
            np.float32(DEGENERATE_AREA_PX2), Db, np.int32(face_pass), Sb,
        )
    if return_faces:
        cl.enqueue_copy(queue, faces, Sb)
    if as_uint8:
        img = np.empty((k, res, res), np.uint8)
        Ib = cl.Buffer(ctx, mf.WRITE_ONLY, size=img.nbytes)
        to_uint8(queue, (img.size,), None, Db, Ib)
        cl.enqueue_copy(queue, img, Ib)
        queue.finish()
    else:
        cl.enqueue_copy(queue, out, Db)
        queue.finish()
        img = out
    return (img, _face_image(faces, m)) if return_faces else img
