"""normalize, simplify, components, clean-up: analytic cases and invariants."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import Mesh, connected_components, largest_component, normalize, simplify, validate_mesh
from canonforms.canon.meshops import compose_vertex_maps, merge_duplicate_vertices, remove_unreferenced
from meshes import OCTA_F, OCTA_V, icosphere


def sphere_mesh(sub=3):
    return Mesh(*icosphere(sub), "sphere")


# -- normalize --------------------------------------------------------------------


def test_normalize_octahedron_analytic():
    m = Mesh(OCTA_V * 3.0 + [1.0, -2.0, 0.5], OCTA_F)
    n, c, s = normalize(m)
    np.testing.assert_allclose(c, [1.0, -2.0, 0.5], atol=1e-14)
    assert s == pytest.approx(3.0)
    np.testing.assert_allclose(n.V, OCTA_V, atol=1e-14)
    assert np.array_equal(n.F, m.F)
    assert n.metadata["normalization"]["scale"] == pytest.approx(3.0)


def test_normalize_uses_area_not_vertex_mean():
    # refine one face of a unit square strip heavily: the vertex mean moves, the area centroid does not
    V = [[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]]
    F = [[0, 1, 2], [0, 2, 3]]
    extra = [[1.9, 0.1 + 0.01 * k, 0] for k in range(20)]  # unreferenced: ignored by both
    m = Mesh(np.array(V + extra, float), F)
    _, c, s = normalize(m)
    np.testing.assert_allclose(c, [1.0, 0.5, 0.0], atol=1e-14)
    assert s == pytest.approx(np.hypot(1.0, 0.5))
    # a fan-split quad (4 triangles around its centre) has the same area centroid
    V2 = np.array(V + [[1.5, 0.5, 0]], float)
    F2 = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
    _, c2, _ = normalize(Mesh(V2, F2))
    np.testing.assert_allclose(c2, [1.0, 0.5, 0.0], atol=1e-14)
    assert not np.allclose(V2.mean(axis=0), c2)


def test_normalize_max_radius_one(rng):
    m = sphere_mesh(2)
    X = m.V * [2.0, 1.0, 0.5] + rng.normal(size=3)
    n, c, s = normalize(m.with_vertices(X))
    r = np.linalg.norm(n.V, axis=1)
    assert r.max() == pytest.approx(1.0)
    A = n.face_areas
    np.testing.assert_allclose((A[:, None] * n.V[n.F].mean(1)).sum(0) / A.sum(), 0.0, atol=1e-14)


def test_normalize_degenerate_raises():
    m = Mesh(np.ones((3, 3)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="all vertices coincide"):
        normalize(m)


# -- simplify -----------------------------------------------------------------------------


@pytest.mark.parametrize("target", [200, 500])
def test_simplify_hits_target_and_keeps_map(target):
    m = sphere_mesh(3)  # 642 vertices
    s = simplify(m, target)
    assert abs(s.n_vertices - target) <= 0.05 * target, s.n_vertices
    r = validate_mesh(s)
    assert r.is_watertight and r.is_manifold and r.n_components == 1
    vm = s.metadata["vertex_map"]
    assert vm.shape == (m.n_vertices,) and vm.dtype == np.int64
    assert vm.min() >= 0 and vm.max() < s.n_vertices
    assert np.unique(vm).size == s.n_vertices  # every simplified vertex stands for someone
    # collapse targets are surface neighbours: within a few coarse edge lengths
    d = np.linalg.norm(m.V - s.V[vm], axis=1)
    assert d.max() < 4.0 * s.mean_edge_length
    # the surface is still a unit sphere, roughly
    np.testing.assert_allclose(np.linalg.norm(s.V, axis=1), 1.0, atol=0.05)
    assert s.metadata["simplified_from"] == m.n_vertices


def test_simplify_noop_and_bad_target():
    m = sphere_mesh(1)
    s = simplify(m, 10_000)
    assert np.array_equal(s.V, m.V) and s.metadata["vertex_map"].tolist() == list(range(m.n_vertices))
    with pytest.raises(ValueError, match="at least 4"):
        simplify(m, 3)


def test_simplify_drops_stale_report(tmp_path):
    from canonforms.canon import load_mesh, save_mesh

    p = save_mesh(sphere_mesh(2), tmp_path / "s.off")
    m = load_mesh(p)
    assert "report" in m.metadata
    s = simplify(m, 60)
    assert "report" not in s.metadata and s.metadata["source"] == str(p)


# -- components -------------------------------------------------------------------------------


def two_pieces():
    big = sphere_mesh(1)  # 42 vertices
    V = np.vstack([OCTA_V + 5.0, big.V, [[9.0, 9.0, 9.0]]])
    F = np.vstack([OCTA_F, big.F + 6])
    return Mesh(V, F, "pair"), big


def test_connected_components_labels():
    m, big = two_pieces()
    n, lab = connected_components(m)
    assert n == 2
    assert lab.tolist() == [0] * 6 + [1] * big.n_vertices + [-1]


def test_largest_component_and_map():
    m, big = two_pieces()
    L = largest_component(m)
    assert L.n_vertices == big.n_vertices and L.n_faces == big.n_faces
    assert np.array_equal(L.V, big.V) and np.array_equal(L.F, big.F)
    vm = L.metadata["vertex_map"]
    assert vm.shape == (m.n_vertices,)
    assert (vm[:6] == -1).all() and vm[-1] == -1
    assert vm[6:-1].tolist() == list(range(big.n_vertices))
    kept = np.flatnonzero(vm >= 0)
    assert np.array_equal(L.V[vm[kept]], m.V[kept])
    assert L.metadata["n_components_input"] == 2


def test_remove_unreferenced():
    V = np.vstack([[[7.0, 7, 7]], OCTA_V[:3], [[8.0, 8, 8]], OCTA_V[3:]])
    F = np.where(OCTA_F >= 3, OCTA_F + 2, OCTA_F + 1)
    m = Mesh(V, F)
    r = remove_unreferenced(m)
    assert np.array_equal(r.V, OCTA_V) and np.array_equal(r.F, OCTA_F)
    assert r.metadata["vertex_map"].tolist() == [-1, 0, 1, 2, -1, 3, 4, 5]


# -- merging ---------------------------------------------------------------------------------


def soup(mesh):
    """Every face with its own three corners (what an STL file holds)."""
    return Mesh(mesh.V[mesh.F].reshape(-1, 3), np.arange(3 * mesh.n_faces).reshape(-1, 3))


def test_merge_exact_duplicates():
    m = Mesh(OCTA_V, OCTA_F)
    w = merge_duplicate_vertices(soup(m), 0.0)
    assert w.n_vertices == 6 and w.n_faces == 8
    np.testing.assert_array_equal(w.V[w.F], m.V[m.F])
    assert validate_mesh(w).is_watertight
    vm = w.metadata["vertex_map"]
    np.testing.assert_array_equal(w.V[vm], soup(m).V)


def test_merge_signed_zero():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [-0.0, 0, 0]])
    w = merge_duplicate_vertices(Mesh(V, [[0, 1, 2], [3, 2, 1]]))
    assert w.n_vertices == 3


def test_merge_with_tolerance(rng):
    m = sphere_mesh(2)
    s = soup(m)
    jitter = s.with_vertices(s.V + rng.uniform(-1e-7, 1e-7, size=s.V.shape))
    assert merge_duplicate_vertices(jitter, 0.0).n_vertices == s.n_vertices  # nothing exactly equal
    w = merge_duplicate_vertices(jitter, 1e-5)
    assert w.n_vertices == m.n_vertices
    assert validate_mesh(w).is_watertight
    # lowest-index member's position is kept
    vm = w.metadata["vertex_map"]
    first = np.array([np.flatnonzero(vm == k)[0] for k in range(w.n_vertices)])
    np.testing.assert_array_equal(w.V, jitter.V[first])
    with pytest.raises(ValueError, match="tol must be >= 0"):
        merge_duplicate_vertices(m, -1.0)


def test_compose_vertex_maps():
    a = np.array([0, -1, 1, 2])
    b = np.array([1, -1, 0])
    assert compose_vertex_maps(a, b).tolist() == [1, -1, -1, 0]
    with pytest.raises(ValueError, match="do not chain"):
        compose_vertex_maps(np.array([5]), b)
