"""CM-BOF view directions, the octahedral group's clock-matching permutations, view frames."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.retrieval.views import (
    N_VIEWS,
    rotation_matrices,
    rotation_permutations,
    symmetry_matrices,
    symmetry_permutations,
    view_directions,
    view_frames,
)
from conftest import BACKENDS  # the run's backends; the first renders (the GPU box has no Warp CPU compiler)


def test_direction_count_and_order():
    P = view_directions()
    assert P.shape == (66, 3) and N_VIEWS == 66
    np.testing.assert_allclose(np.linalg.norm(P, axis=1), 1.0, atol=1e-15)
    principal = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    np.testing.assert_array_equal(P[:6], principal)
    # level 1: the 12 edge midpoints (+-1, +-1, 0)/sqrt(2) and permutations
    lvl1 = np.sort(np.abs(P[6:18]), axis=1)
    np.testing.assert_allclose(lvl1, np.tile([0, 1 / np.sqrt(2), 1 / np.sqrt(2)], (12, 1)), atol=1e-15)
    # level 2: neither principal nor level-1 directions; all 66 distinct
    assert np.all(np.abs(P[18:]).max(axis=1) < 0.99)
    d = np.linalg.norm(P[:, None] - P[None], axis=-1) + 10 * np.eye(66)
    assert d.min() > 0.3, "directions must be well separated"
    # within each level, sorted lexicographically by (x, y, z), largest first
    for lo, hi in ((6, 18), (18, 66)):
        keys = [tuple(np.round(-v, 12)) for v in P[lo:hi]]
        assert keys == sorted(keys)
    assert not P.flags.writeable


def test_rotation_group():
    G = rotation_matrices()
    perms = rotation_permutations()
    assert G.shape == (24, 3, 3) and perms.shape == (24, 66) and perms.dtype == np.int32
    np.testing.assert_allclose(np.linalg.det(G), 1.0)
    np.testing.assert_array_equal(G[0], np.eye(3))
    np.testing.assert_array_equal(perms[0], np.arange(66))
    # signed permutation matrices, orthogonal
    assert set(np.unique(G)) <= {-1.0, 0.0, 1.0}
    np.testing.assert_allclose(G @ G.transpose(0, 2, 1), np.tile(np.eye(3), (24, 1, 1)))
    # 24 distinct matrices, 24 distinct permutations, each a bijection
    assert len({g.tobytes() for g in G}) == 24
    assert len({tuple(p) for p in perms}) == 24
    for p in perms:
        np.testing.assert_array_equal(np.sort(p), np.arange(66))
    # permutation p carries direction v onto perms[p, v]
    P = view_directions()
    for g, p in zip(G, perms):
        np.testing.assert_allclose(P @ g.T, P[p], atol=1e-12)
    # closed under composition (and so a group): perms[p][perms[q]] is some perms[r]
    table = {tuple(p): i for i, p in enumerate(perms)}
    for p in perms:
        for q in perms:
            assert tuple(p[q]) in table
        assert tuple(np.argsort(p)) in table  # inverse
    # the 6 principal views map onto themselves; so do both subdivision levels
    assert np.all(perms[:, :6] < 6)
    assert np.all((perms[:, 6:18] >= 6) & (perms[:, 6:18] < 18))
    # every principal view reaches every other: the rotations act transitively
    assert set(perms[:, 0]) == set(range(6))


def test_symmetry_group_includes_reflections():
    G = symmetry_matrices()
    perms = symmetry_permutations()
    assert G.shape == (48, 3, 3) and perms.shape == (48, 66)
    det = np.linalg.det(G)
    np.testing.assert_allclose(det[:24], 1.0)
    np.testing.assert_allclose(det[24:], -1.0)
    np.testing.assert_array_equal(perms[:24], rotation_permutations())
    assert len({tuple(p) for p in perms}) == 48
    P = view_directions()
    for g, p in zip(G, perms):
        np.testing.assert_allclose(P @ g.T, P[p], atol=1e-12)
    # the point reflection -I is among them and swaps antipodal views
    idx = [i for i, g in enumerate(G) if np.array_equal(g, -np.eye(3))]
    assert len(idx) == 1
    np.testing.assert_allclose(P[perms[idx[0]]], -P, atol=1e-12)
    table = {tuple(p) for p in perms}
    for p in perms[24:]:
        for q in perms[24:]:
            assert tuple(p[q]) in {tuple(r) for r in perms[:24]}, "two reflections make a rotation"
    assert all(tuple(p[q]) in table for p in perms for q in perms[::7])


def test_view_frames_are_symmetric():
    F = view_frames()
    P = view_directions()
    assert F.shape == (66, 3, 3)
    np.testing.assert_allclose(F @ F.transpose(0, 2, 1), np.tile(np.eye(3), (66, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)  # u x w = d
    np.testing.assert_allclose(F[:, 2], P, atol=1e-15)
    G, perms = symmetry_matrices(), symmetry_permutations()
    for g, p in zip(G, perms):
        Gu = F[:, 0] @ g.T  # (66, 3): image of each view's u
        tgt = F[p]  # frames of the image directions
        err = np.min(
            np.stack([np.abs(Gu - s * tgt[:, k]).max(axis=1) for s in (1, -1) for k in (0, 1)]), axis=0
        )
        assert err.max() < 1e-9, "a symmetry maps a frame outside the square's symmetries"


def test_view_frames_match_the_renderer_basis():
    raster = pytest.importorskip("canonforms.kernels.raster")
    F = view_frames()
    B = raster.view_basis(view_directions(), up=F[:, 1])
    np.testing.assert_allclose(B, F, atol=1e-12)


def _d4_equal(a, b):
    """Whether image ``b`` is ``a`` under one of the 8 symmetries of the square (count of unequal pixels)."""
    best = a.size
    for k in range(4):
        r = np.rot90(a, k)
        for im in (r, r[:, ::-1]):
            best = min(best, int(np.count_nonzero(np.abs(im - b) > 1e-5)))
    return best


def test_symmetric_frames_give_pixel_permuted_images():
    """A shape moved by a symmetry of the octahedron renders the same images up to a square symmetry."""
    raster = pytest.importorskip("canonforms.kernels.raster")
    import trimesh

    rng = np.random.default_rng(7)
    ico = trimesh.creation.icosphere(2)
    V = ico.vertices * (1 + 0.3 * rng.random((len(ico.vertices), 1))) * 0.7
    F = ico.faces
    dirs, up = view_directions(), view_frames()[:, 1]
    res = 48
    A = raster.render_depth(V, F, dirs, resolution=res, device=BACKENDS[0], up=up)
    for gi in (5, 17, 30, 47):  # two rotations, two reflections
        g, p = symmetry_matrices()[gi], symmetry_permutations()[gi]
        B = raster.render_depth(V @ g.T, F, dirs, resolution=res, device=BACKENDS[0], up=up)
        for v in (0, 7, 20, 50):
            # float32 rasterisation of the moved vertices may flip a pixel on an edge
            assert _d4_equal(A[v], B[p[v]]) <= 3, (gi, v)
