"""Depth rasteriser (kernels/raster.py) against an independent float64 ray caster.

Oracles: a numpy Moller-Trumbore ray caster (one orthographic ray per pixel
centre, every triangle), analytic planes, the convex hull of a convex mesh's
projection, and invariants (batch = single launches, both windings render).

Tolerance stated for the reference comparison: pixels whose ray passes within
``AMBIGUOUS`` (in barycentric coordinates) of some triangle's edge are
"ambiguous" and excluded (float32 vs float64 may legitimately disagree there);
they must be fewer than 0.5% of the image.  Everywhere else coverage must be
identical and depth agree to ``DEPTH_TOL``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from canonforms.kernels.raster import render_depth, view_basis
from conftest import needs_warp_cpu

AMBIGUOUS = 1e-4
DEPTH_TOL = 1e-5


# ----------------------------------------------------------------------------- meshes

from canonforms.canon.meshops import icosphere  # noqa: E402


def bumpy_sphere(rng, level=2):
    V, F = icosphere(level)
    r = 0.8 * (1.0 + 0.15 * rng.uniform(-1, 1, len(V)))
    return Rotation.random(random_state=7).apply(V * r[:, None]) * 0.95, F


def random_directions(rng, k):
    D = rng.normal(size=(k, 3))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


# ----------------------------------------------------------------------------- reference

def raycast_reference(V, F, direction, res, up=None, faces=False):
    """float64 orthographic ray casting: depth image and ambiguous-pixel mask.

    With ``faces``, also the index of the nearest triangle hit per pixel (-1: none).
    """
    u, w, d = view_basis(np.asarray(direction)[None], None if up is None else np.asarray(up)[None])[0]
    c = np.arange(res)
    x = -1.0 + (c + 0.5) * 2.0 / res
    y = 1.0 - (c + 0.5) * 2.0 / res
    X, Y = np.meshgrid(x, y)  # rows vary y, columns vary x
    O = X.reshape(-1, 1) * u + Y.reshape(-1, 1) * w + d  # ray origins on the plane p.d = 1
    ray = -d
    depth = np.ones(res * res)
    amb = np.zeros(res * res, bool)
    face = np.full(res * res, -1, np.int64)
    V0, V1, V2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    E1, E2 = V1 - V0, V2 - V0
    Pv = np.cross(ray, E2)
    det = np.einsum("ij,ij->i", E1, Pv)
    ok = np.abs(det) > 1e-14
    for s in range(0, len(F), 128):
        sl = slice(s, s + 128)
        keep = ok[sl]
        if not keep.any():
            continue
        v0, e1, e2, pv, dt = V0[sl][keep], E1[sl][keep], E2[sl][keep], Pv[sl][keep], det[sl][keep]
        T = O[:, None, :] - v0[None]  # (pix, tri, 3)
        bu = np.einsum("ptk,tk->pt", T, pv) / dt
        Qv = np.cross(T, e1[None])
        bv = np.einsum("ptk,k->pt", Qv, ray) / dt
        t = np.einsum("ptk,tk->pt", Qv, e2) / dt
        bw = 1.0 - bu - bv
        mn = np.minimum(np.minimum(bu, bv), bw)
        z = t / 2.0  # origin at p.d = 1, unit speed: depth = (1 - p.d) / 2 = t / 2
        valid = (z >= 0) & (z <= 1)
        # the ray passes within AMBIGUOUS of this triangle's boundary
        amb |= ((np.abs(mn) < AMBIGUOUS) & valid).any(1)
        hit = (mn > 0) & valid
        zh = np.where(hit, z, 1.0)
        j = zh.argmin(1)
        zz = zh[np.arange(len(j)), j]
        nearer = zz < depth
        face[nearer] = (np.arange(len(F))[sl][keep])[j[nearer]]
        depth = np.minimum(depth, zz)
    if faces:
        return depth.reshape(res, res), amb.reshape(res, res), face.reshape(res, res)
    return depth.reshape(res, res), amb.reshape(res, res)


def assert_matches_reference(img, V, F, direction, res, up=None, what=""):
    ref, amb = raycast_reference(V, F, direction, res, up)
    assert amb.mean() < 0.005, f"{what}: {amb.mean():.3%} ambiguous pixels, test mesh too fine"
    cov, rcov = img < 1.0, ref < 1.0
    clear = ~amb
    bad = clear & (cov != rcov)
    assert not bad.any(), f"{what}: coverage differs at {np.argwhere(bad)[:5].tolist()} (of {bad.sum()})"
    both = clear & cov
    err = np.abs(img[both] - ref[both]).max(initial=0.0)
    assert err < DEPTH_TOL, f"{what}: depth differs by {err:.3g} from the ray caster"
    assert (cov == rcov).mean() >= 0.995, f"{what}: coverage identical on only {(cov == rcov).mean():.3%}"


# ----------------------------------------------------------------------------- tests

@pytest.mark.parametrize("res", [63, 64, 65])
def test_matches_raycast_reference(device, rng, res):
    V, F = bumpy_sphere(rng, level=2)
    dirs = np.vstack([random_directions(rng, 3), [[0.0, 0.0, 1.0]], [[0.3, -0.2, -0.95]]])
    img = render_depth(V, F, dirs, resolution=res, device=device)
    assert img.shape == (len(dirs), res, res) and img.dtype == np.float32
    for i, d in enumerate(dirs):
        assert_matches_reference(img[i], V, F, d, res, what=f"view {i} res {res}")


@pytest.mark.parametrize("m", [127, 128, 129])
def test_triangle_soup_sizes(device, rng, m):
    # random, overlapping and intersecting triangles; a few exactly degenerate ones
    C = rng.uniform(-0.6, 0.6, (m, 1, 3))
    V = (C + rng.normal(scale=0.15, size=(m, 3, 3))).reshape(-1, 3)
    F = np.arange(3 * m).reshape(m, 3)
    F[::17, 2] = F[::17, 1]  # two equal vertices: zero area, must be skipped
    dirs = random_directions(rng, 2)
    img = render_depth(V, F, dirs, resolution=64, device=device)
    for i, d in enumerate(dirs):
        assert_matches_reference(img[i], V, F, d, 64, what=f"soup m={m} view {i}")


def test_no_cracks_convex(device, rng):
    # every pixel centre clearly inside the projected convex hull must be covered,
    # every one clearly outside must be background
    V, F = icosphere(3)
    V = 0.9 * V
    dirs = random_directions(rng, 24)
    res = 64
    img = render_depth(V, F, dirs, resolution=res, device=device)
    B = view_basis(dirs)
    c = np.arange(res)
    X, Y = np.meshgrid(-1.0 + (c + 0.5) * 2.0 / res, 1.0 - (c + 0.5) * 2.0 / res)
    pts = np.stack([X.ravel(), Y.ravel()], 1)
    margin = 1e-3 * 2.0 / res
    for i in range(len(dirs)):
        P2 = V @ B[i, :2].T
        hull = ConvexHull(P2)
        signed = pts @ hull.equations[:, :2].T + hull.equations[:, 2]  # <= 0 inside
        inside = (signed < -margin).all(1).reshape(res, res)
        outside = (signed > margin).any(1).reshape(res, res)
        holes = inside & (img[i] >= 1.0)
        assert not holes.any(), f"view {i}: {holes.sum()} cracks inside the silhouette"
        assert (img[i][outside] == 1.0).all(), f"view {i}: coverage outside the silhouette"


@pytest.mark.parametrize("direction", [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)])
def test_no_cracks_when_samples_lie_on_edges(device, rng, direction):
    # a grid whose vertices sit exactly on pixel centres: every sample lies on a
    # vertex or a shared edge, so only a consistent tie rule leaves no holes
    res = 32
    n = res + 4
    g = -1.0 + (np.arange(-2, res + 2) + 0.5) * 2.0 / res  # exact in binary
    X, Y = np.meshgrid(g, g, indexing="ij")
    Z = 0.1 + 0.25 * X - 0.125 * Y  # a tilted plane: depth varies linearly
    V = np.stack([X, Y, Z], -1).reshape(-1, 3)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    diag = rng.random(a.shape) < 0.5  # mix both diagonal choices
    T1 = np.where(diag[..., None], np.stack([a, b, c], -1), np.stack([a, b, d], -1)).reshape(-1, 3)
    T2 = np.where(diag[..., None], np.stack([a, c, d], -1), np.stack([b, c, d], -1)).reshape(-1, 3)
    F = np.concatenate([T1, T2])
    flip = rng.random(len(F)) < 0.5  # random winding
    F[flip] = F[flip][:, ::-1]
    img = render_depth(V, F, [direction], resolution=res, device=device)[0]
    assert (img < 1.0).all(), f"{(img >= 1.0).sum()} holes on the edge-aligned grid"
    u, w, dd = view_basis([direction])[0]
    cc = np.arange(res)
    x = -1.0 + (cc + 0.5) * 2.0 / res
    y = 1.0 - (cc + 0.5) * 2.0 / res
    XX, YY = np.meshgrid(x, y)
    Pimg = XX[..., None] * u + YY[..., None] * w  # image points in the plane p.d = 0
    # world (x, y) of each pixel; the plane's z there; depth = (1 - p.d) / 2
    zplane = 0.1 + 0.25 * Pimg[..., 0] - 0.125 * Pimg[..., 1]
    expect = (1.0 - zplane * dd[2]) / 2.0
    np.testing.assert_allclose(img, expect, atol=1e-6, err_msg="plane depth")


def test_square_analytic(device):
    # two triangles forming the square |x|, |y| <= 0.61 at z = 0.3, seen from +z:
    # depth (1 - 0.3) / 2 on pixel centres strictly inside, background elsewhere
    s = 0.61
    V = np.array([[-s, -s, 0.3], [s, -s, 0.3], [s, s, 0.3], [-s, s, 0.3]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    res = 50
    img = render_depth(V, F, [[0, 0, 1]], resolution=res, device=device)[0]
    c = np.arange(res)
    x = -1.0 + (c + 0.5) * 2.0 / res
    inside = (np.abs(x) < s)[None, :] & (np.abs(x) < s)[:, None]
    np.testing.assert_array_equal(img < 1.0, inside)
    np.testing.assert_allclose(img[inside], 0.35, atol=1e-7)


def test_back_faces_render(device):
    V = np.array([[-0.5, -0.4, 0.1], [0.6, -0.3, -0.1], [0.0, 0.7, 0.2]])
    F = np.array([[0, 1, 2]])
    d = np.array([[0.1, 0.2, 1.0], [-0.1, -0.2, -1.0]])
    img = render_depth(V, F, d, resolution=48, device=device)
    img_flip = render_depth(V, F[:, ::-1], d, resolution=48, device=device)
    assert (img[0] < 1).sum() > 100 and (img[1] < 1).sum() > 100, "one side did not render"
    np.testing.assert_array_equal(img < 1, img_flip < 1, err_msg="winding changed the coverage")
    np.testing.assert_allclose(img, img_flip, atol=1e-6, err_msg="winding changed the depth")
    # the back view is the front view mirrored left-right (same up rule: u flips, w stays)
    np.testing.assert_array_equal(img[0] < 1, (img[1] < 1)[:, ::-1])
    for i in range(2):
        assert_matches_reference(img[i], V, F, d[i], 48, what=f"side {i}")


def test_batch_equals_single_views(device, rng):
    V, F = bumpy_sphere(rng, level=2)
    dirs = random_directions(rng, 5)
    ups = random_directions(rng, 5)
    batch = render_depth(V, F, dirs, resolution=40, device=device, up=ups)
    for i in range(5):
        single = render_depth(V, F, dirs[i:i + 1], resolution=40, device=device, up=ups[i:i + 1])
        np.testing.assert_array_equal(batch[i], single[0], err_msg=f"view {i}")


@needs_warp_cpu
@pytest.mark.parametrize("per_thread", [1, 7])
def test_warp_thread_layouts_agree(rng, per_thread):
    # CUDA runs one triangle a thread, the Warp CPU path one view a thread: run the
    # CUDA layout (and a ragged chunked one) on the CPU so it is tested without a GPU
    from canonforms.kernels import raster
    from canonforms.kernels.device import resolve_device

    V, F = bumpy_sphere(rng, level=2)
    dirs = random_directions(rng, 3)
    B = view_basis(dirs)
    got = raster._render_warp(V, F, B, 48, resolve_device("cpu"), per_thread=per_thread)
    np.testing.assert_array_equal(got, render_depth(V, F, dirs, resolution=48, device="cpu"))


def test_clipped_outside_view_volume(device, rng):
    # a sphere that sticks out of the image and out of the depth range on both sides
    V, F = icosphere(2)
    V = 1.3 * V + np.array([0.5, 0.0, 0.0])
    d = np.array([0.0, 0.0, 1.0])
    img = render_depth(V, F, [d], resolution=48, device=device)[0]
    assert ((img >= 0) & (img <= 1)).all()
    assert_matches_reference(img, V, F, d, 48, what="clipped")
    far = render_depth(V + 50.0, F, [d], resolution=16, device=device)
    assert (far == 1.0).all(), "geometry far outside the view volume rendered"


def test_direction_normalised_and_empty_mesh(device, rng):
    V, F = bumpy_sphere(rng, level=1)
    d = random_directions(rng, 2)
    a = render_depth(V, F, d, resolution=32, device=device)
    b = render_depth(V, F, 3.0 * d, resolution=32, device=device)
    np.testing.assert_array_equal(a, b)
    empty = render_depth(V, np.zeros((0, 3), np.int64), d, resolution=8, device=device)
    assert empty.shape == (2, 8, 8) and (empty == 1.0).all()


def test_view_basis_convention():
    D = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0.2, -0.5, 0.3]])
    B = view_basis(D)
    d = D / np.linalg.norm(D, axis=1, keepdims=True)
    for i in range(len(D)):
        np.testing.assert_allclose(B[i] @ B[i].T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(B[i, 0], B[i, 1]), B[i, 2], atol=1e-12)
        np.testing.assert_allclose(B[i, 2], d[i], atol=1e-12)
    np.testing.assert_allclose(B[0, 0], [1, 0, 0], atol=1e-12)  # up = +y near the poles
    np.testing.assert_allclose(B[2, 0], [0, 1, 0], atol=1e-12)  # up = +z elsewhere: u = z x x
    np.testing.assert_allclose(B[2, 1], [0, 0, 1], atol=1e-12)
    Bu = view_basis(D[2:3], up=[[0, 1.0, 0]])
    np.testing.assert_allclose(Bu[0, 1], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(V=np.zeros((3, 2))), "V must be"),
        (dict(V=np.full((3, 3), np.nan)), "NaN"),
        (dict(V=np.full((3, 3), 1e9)), "magnitude"),
        (dict(F=np.array([[0, 1, 3]])), "indexes vertices"),
        (dict(F=np.array([[0.0, 1.0, 2.0]])), "integer"),
        (dict(directions=np.zeros((1, 3))), "zero length"),
        (dict(directions=np.ones((2, 2))), "directions must be"),
        (dict(resolution=0), "resolution"),
        (dict(resolution=12.0), "resolution"),
        (dict(up=np.array([[0, 0, 2.0]])), "parallel"),
        (dict(up=np.ones((2, 3))), "up must be"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(V=np.eye(3), F=np.array([[0, 1, 2]]), directions=np.array([[0, 0, 1.0]]), resolution=8)
    args.update(kwargs)
    V, F, D = args.pop("V"), args.pop("F"), args.pop("directions")
    with pytest.raises(ValueError, match=match):
        render_depth(V, F, D, device="cpu", **args)


def test_uint8_images_equal_host_conversion(device, rng):
    """as_uint8 converts on the device exactly as retrieval.features.depth_to_uint8 does."""
    from canonforms.retrieval.features import depth_to_uint8

    V, F = bumpy_sphere(rng, level=2)
    dirs = random_directions(rng, 5)
    depth = render_depth(V, F, dirs, resolution=63, device=device)
    img = render_depth(V, F, dirs, resolution=63, device=device, as_uint8=True)
    assert img.dtype == np.uint8 and img.shape == depth.shape
    np.testing.assert_array_equal(img, depth_to_uint8(depth))
    assert img[depth == 1.0].max() == 0 and img[depth < 1.0].min() >= 1
    # the conversion alone on crafted depths: every grey level, values whose 255 (1 - d) is
    # a half-integer in float32 (rounded half to even, like numpy.rint), background, near-1
    from canonforms.kernels.raster import _uint8_on_device

    half = (1.0 - (np.arange(256) + 0.5) / 255.0).astype(np.float32)
    d = np.concatenate([np.linspace(0.0, 1.0, 4097, dtype=np.float32), half,
                        np.nextafter(half, np.float32(0)), [1.0, 0.999999, 0.0]]).astype(np.float32)
    ref = depth_to_uint8(d[None])
    assert ref.min() == 0 and ref.max() == 255
    np.testing.assert_array_equal(_uint8_on_device(d[None], device), ref)
    # empty mesh: all background
    e = render_depth(V, F[:0], dirs[:2], resolution=8, device=device, as_uint8=True)
    assert e.dtype == np.uint8 and not e.any()


def test_face_ids_match_raycast_reference(device, rng):
    """return_faces: the triangle the float64 ray caster hits first, on every unambiguous pixel."""
    V, F = bumpy_sphere(rng, level=2)
    dirs = np.vstack([random_directions(rng, 3), [[0.0, 0.0, 1.0]]])
    res = 64
    plain = render_depth(V, F, dirs, resolution=res, device=device)
    depth, faces = render_depth(V, F, dirs, resolution=res, device=device, return_faces=True)
    assert faces.shape == depth.shape and faces.dtype == np.int32
    np.testing.assert_array_equal(depth, plain)  # the face pass leaves the depth alone
    np.testing.assert_array_equal(faces >= 0, depth < 1.0)  # a face exactly where a surface is
    assert faces.min() >= -1 and faces.max() < len(F)
    for i, d in enumerate(dirs):
        ref, amb, rface = raycast_reference(V, F, d, res, faces=True)
        clear = ~amb
        bad = clear & (faces[i] != rface)
        assert not bad.any(), f"view {i}: face ids differ at {np.argwhere(bad)[:5].tolist()} (of {bad.sum()})"
        assert len(np.unique(faces[i][faces[i] >= 0])) > 50  # many triangles seen, not one


def test_face_ids_ties_and_options(device, rng):
    """Coplanar duplicates resolve to the smallest index; works with as_uint8; empty mesh."""
    V, F = bumpy_sphere(rng, level=1)
    m = len(F)
    FF = np.vstack([F[::-1], F])  # every triangle twice: index j and 2 m - 1 - j
    d = random_directions(rng, 2)
    depth, faces = render_depth(V, FF, d, resolution=48, device=device, return_faces=True)
    _, single = render_depth(V, F, d, resolution=48, device=device, return_faces=True)
    seen = faces >= 0
    assert seen.any() and faces[seen].max() < m  # the copy with the smaller index wins every tie
    np.testing.assert_array_equal(faces[seen], m - 1 - single[seen])
    img, faces8 = render_depth(V, F, d, resolution=48, device=device, as_uint8=True, return_faces=True)
    assert img.dtype == np.uint8
    np.testing.assert_array_equal(faces8, single)
    np.testing.assert_array_equal(img > 0, faces8 >= 0)
    e, ef = render_depth(V, F[:0], d, resolution=8, device=device, return_faces=True)
    assert (e == 1.0).all() and (ef == -1).all() and ef.dtype == np.int32
