"""Angle-defect curvature, the conformal factor and 2-ring maxima (canonforms.canon.conformal)."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.conformal import (
    _corner_geometry,
    _pinned_laplacian,
    angle_defect,
    boundary_vertices,
    conformal_factor,
    edge_topology,
    local_maxima,
    normalise_factor,
)
from canonforms.canon.mesh import sorted_unique
from canonforms.canon.operators import cotan_laplacian, cotangents, vertex_areas
from canonforms.canon.validate import vertex_components
from canonforms.kernels._order import stable_order
from canonforms.canon.quality import unique_edges
from meshes import SPIKE_TIPS, icosphere, spiked_sphere


def test_single_triangle_by_hand():
    # right isosceles triangle: every vertex is on the boundary, K = pi - angle
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    F = np.array([[0, 1, 2]])
    K = angle_defect(V, F)
    np.testing.assert_allclose(K, [np.pi - np.pi / 2, np.pi - np.pi / 4, np.pi - np.pi / 4], atol=1e-14)
    assert boundary_vertices(F, 3).all()


def test_flat_disc_has_zero_curvature():
    # a fan of 6 equilateral triangles: the centre is interior (2 pi - 6 * pi/3 = 0), the rim
    # vertices are boundary with pi - 2 * pi/3 = pi/3 (the turning of the hexagon's boundary)
    ang = np.arange(6) * np.pi / 3
    V = np.r_[[[0, 0, 0]], np.c_[np.cos(ang), np.sin(ang), np.zeros(6)]]
    F = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    K = angle_defect(V, F)
    assert abs(K[0]) < 1e-14
    np.testing.assert_allclose(K[1:], np.pi / 3, atol=1e-14)
    assert not boundary_vertices(F, 7)[0] and boundary_vertices(F, 7)[1:].all()
    # Gauss-Bonnet with the boundary turning: 2 pi chi (disc: chi = 1)
    assert abs(K.sum() - 2 * np.pi) < 1e-12


@pytest.mark.parametrize("mesh", ["sphere", "star", "ellipsoid"])
def test_closed_genus0_total_curvature_is_4pi(mesh):
    V, F = icosphere(3) if mesh != "star" else spiked_sphere()
    if mesh == "ellipsoid":
        V = V * np.array([2.0, 1.0, 0.4])
    K = angle_defect(V, F)
    assert not boundary_vertices(F, len(V)).any()
    assert abs(K.sum() - 4 * np.pi) < 1e-10


def test_conformal_factor_constant_on_sphere_not_on_star():
    V, F = icosphere(3)
    phi = conformal_factor(V, F)
    Vs, Fs = spiked_sphere()
    phis = conformal_factor(Vs, Fs)
    # a round sphere has uniform curvature: phi is constant up to the discretisation
    assert np.ptp(phi) < 2e-3
    assert np.ptp(phis) > 100 * np.ptp(phi)
    # zero area-weighted mean
    assert abs(np.dot(vertex_areas(V, F), phi)) < 1e-12


def test_conformal_factor_solves_the_poisson_equation():
    V, F = spiked_sphere(2)
    phi = conformal_factor(V, F)
    K = angle_defect(V, F)
    A = vertex_areas(V, F)
    KT = K.sum() * A / A.sum()
    L = cotan_laplacian(V, F)
    np.testing.assert_allclose(L @ phi, K - KT, atol=1e-10)


def test_conformal_factor_per_component():
    V, F = icosphere(2)
    Vs, Fs = spiked_sphere(2)
    V2 = np.r_[V, Vs + 5.0]
    F2 = np.r_[F, Fs + len(V)]
    phi = conformal_factor(V2, F2)
    np.testing.assert_allclose(phi[: len(V)], conformal_factor(V, F), atol=1e-10)
    np.testing.assert_allclose(phi[len(V):], conformal_factor(Vs, Fs), atol=1e-10)


def test_feature_points_on_the_star_tips():
    V, F = spiked_sphere()
    phi = conformal_factor(V, F)
    mx = local_maxima(phi, F, rings=2)
    top = V[mx[:6]]
    dirs = top / np.linalg.norm(top, axis=1, keepdims=True)
    # each of the six strongest maxima sits on a different tip, at its apex
    hit = np.argmax(dirs @ SPIKE_TIPS.T, axis=1)
    assert sorted(hit) == list(range(6))
    assert np.all(np.max(dirs @ SPIKE_TIPS.T, axis=1) > np.cos(0.05))
    # and they are the six largest values of phi overall
    np.testing.assert_array_equal(np.sort(mx[:6]), np.sort(np.argsort(-phi)[:6]))


def test_local_maxima_ties_and_rings():
    # a triangle strip (faces k, k+1, k+2): vertex k's 1-ring is k-2 .. k+2
    F = np.array([[k, k + 1, k + 2] for k in range(6)])
    vals = np.array([0, 1, 5, 1, 0, 1, 2, 0.0])
    mx = local_maxima(vals, F, rings=1)
    assert list(mx) == [2, 6]
    # vertex 2 is two edges from 6 (through 4): 6 is a 1-ring maximum only
    assert list(local_maxima(vals, F, rings=2)) == [2]
    assert list(local_maxima(np.ones(8), F, rings=2)) == [0]  # a plateau gives one maximum (lowest index)
    with pytest.raises(ValueError, match="NaN"):
        local_maxima(np.r_[np.nan, np.ones(7)], F)


def test_normalise_factor():
    np.testing.assert_allclose(normalise_factor([2.0, 4.0, 3.0]), [0, 1, 0.5])
    np.testing.assert_array_equal(normalise_factor([3.0, 3.0]), [0, 0])
    with pytest.raises(ValueError):
        normalise_factor([])


def test_unique_edges_match_a_row_unique():
    V, F = spiked_sphere(2)
    F = np.vstack([F, [[0, 0, 1]]])  # a face with a repeated index adds no self edge
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    ref = np.unique(E[E[:, 0] != E[:, 1]], axis=0)
    np.testing.assert_array_equal(unique_edges(F), ref)


def test_sorted_unique_equals_numpy_unique():
    rng = np.random.default_rng(3)
    for a in (rng.integers(0, 50, 1000), rng.integers(-5, 5, (7, 9)), np.array([4]), np.zeros(0, np.int64)):
        out = sorted_unique(a)
        np.testing.assert_array_equal(out, np.unique(a))
        assert out.dtype == np.asarray(a).dtype


def test_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="NaN"):
        conformal_factor(np.where(np.arange(len(V))[:, None] == 3, np.nan, V), F)
    with pytest.raises(ValueError, match="no faces"):
        angle_defect(V, np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="zero area"):
        conformal_factor(np.zeros_like(V), F)


def test_edge_topology_matches_the_separate_computations():
    # two components, a vertex in no face, and a face with a repeated index
    V, F = spiked_sphere(2)
    Vb, Fb = icosphere(1)
    n1 = len(V)
    F2 = np.vstack([F, Fb + n1 + 1, [[0, 0, 1]]])
    n = n1 + 1 + len(Vb)
    topo = edge_topology(F2, n)
    np.testing.assert_array_equal(topo.edges, unique_edges(F2))
    # the edge opposite corner k joins the other two corners; -1 only for the self "edge" of (0, 0, 1)
    for k in range(3):
        i, j = F2[:, (k + 1) % 3], F2[:, (k + 2) % 3]
        ce = topo.corner_edge[:, k]
        ok = i != j
        assert np.all(ce[~ok] == -1)
        np.testing.assert_array_equal(topo.edges[ce[ok]], np.sort(np.c_[i[ok], j[ok]], axis=1))
    count, labels = topo.components
    ref_count, ref_labels = vertex_components(F2, n)
    assert count == ref_count == 2
    np.testing.assert_array_equal(labels, ref_labels)
    assert labels[n1] == -1
    # an open mesh: its rim is the boundary, as the edge-count rule says
    keep = np.all(V[F][:, :, 2] > -0.2, axis=1)
    assert not edge_topology(F, n1).boundary.any()
    rim = edge_topology(F[keep], n1).boundary
    assert rim.any() and not rim[np.argmax(V[:, 2])]
    offsets, nbr = topo.neighbours
    assert set(nbr[offsets[0]:offsets[1]].tolist()) == set(np.r_[topo.edges[topo.edges[:, 0] == 0, 1],
                                                                 topo.edges[topo.edges[:, 1] == 0, 0]].tolist())


def test_edge_topology_orders_and_bad_faces():
    V, F = spiked_sphere(2)
    n = len(V)
    topo = edge_topology(F, n)
    # corners by vertex and by edge come grouped and ascending, the neighbours in edge order
    offsets, corners = topo.vertex_corners
    np.testing.assert_array_equal(corners, np.argsort(F.ravel(), kind="stable"))
    np.testing.assert_array_equal(np.diff(offsets), np.bincount(F.ravel(), minlength=n))
    eoff = np.r_[0, np.cumsum(topo.edge_faces)]
    for e in range(0, len(topo.edges), 37):
        c = topo.edge_corners[eoff[e]:eoff[e + 1]]
        assert np.all(np.diff(c) > 0) and np.all(topo.corner_edge.ravel()[c] == e)
    with pytest.raises(ValueError, match="outside"):
        edge_topology(np.r_[F, [[0, 1, n]]], n)
    with pytest.raises(ValueError, match="outside"):
        edge_topology(np.r_[F, [[0, 1, -1]]], n)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        edge_topology(F[:, :2], n)


def test_stable_order_equals_the_stable_argsort(rng):
    keys = rng.integers(0, 50, size=1000)  # many ties
    for bound in (50, 1 << 61):           # the packed value sort, and the merge sort past 62 bits
        order, sorted_keys = stable_order(keys, bound)
        np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))
        np.testing.assert_array_equal(sorted_keys, np.sort(keys))
    order, sorted_keys = stable_order(np.zeros(0, dtype=np.int64), 1)
    assert order.size == 0 and sorted_keys.size == 0
    order, _ = stable_order([7], 8)
    np.testing.assert_array_equal(order, [0])


def test_one_pass_geometry_equals_the_operators():
    V, F = spiked_sphere(3)
    angles, cot, dbl = _corner_geometry(V, F)
    np.testing.assert_allclose(cot, cotangents(V, F), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.bincount(F.ravel(), weights=np.repeat(dbl / 6, 3)), vertex_areas(V, F), rtol=1e-12)
    # the corner angles of every face sum to pi
    np.testing.assert_allclose(angles.sum(axis=1), np.pi, atol=1e-12)
    keep = np.arange(1, len(V))
    Lr = _pinned_laplacian(edge_topology(F, len(V)), cot, keep)
    ref = cotan_laplacian(V, F).tocsr()[keep][:, keep]
    assert abs(Lr - ref).max() < 1e-9 * abs(ref).max()
