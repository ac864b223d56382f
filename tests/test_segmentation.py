"""Random-walk segmentation: the dual graph's weights, two boxes joined by a neck, merging, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.meshops import icosphere
from canonforms.canon.segmentation import face_dual_graph, random_walk_segmentation

from conftest import BACKENDS
from meshes_detail import dumbbell

DEV = BACKENDS[0]  # the farthest-point seeds' geodesics run there (the GPU box has no Warp CPU compiler)


@pytest.fixture(scope="module")
def bells():
    V, F = dumbbell(24)
    return V, F, V[F].mean(axis=1)


def _box_faces(C):
    # faces of the boxes proper, away from the neck (the neck itself may go either way)
    return np.flatnonzero(C[:, 0] < -0.55), np.flatnonzero(C[:, 0] > 0.55)


def test_two_boxes_joined_by_a_neck_give_two_parts(bells):
    V, F, C = bells
    seg = random_walk_segmentation(V, F, n_seeds=2, min_area=0.0, device=DEV)
    assert seg.n_segments == 2
    left, right = _box_faces(C)
    lab_l = np.bincount(seg.face_labels[left], minlength=2)
    lab_r = np.bincount(seg.face_labels[right], minlength=2)
    assert lab_l.argmax() != lab_r.argmax(), "the boxes must get different labels"
    assert lab_l.max() / len(left) > 0.99 and lab_r.max() / len(right) > 0.99, (lab_l, lab_r)


def test_more_seeds_never_cross_the_neck(bells):
    # over-segmentation splits the boxes, but no part may hold faces of both boxes
    V, F, C = bells
    seg = random_walk_segmentation(V, F, n_seeds=8, min_area=0.0, device=DEV)
    left, right = _box_faces(C)
    for k in range(seg.n_segments):
        nl = np.count_nonzero(seg.face_labels[left] == k)
        nr = np.count_nonzero(seg.face_labels[right] == k)
        assert min(nl, nr) <= 0.01 * max(nl, nr, 1), f"segment {k} spans the neck: {nl} left, {nr} right"


def test_explicit_seeds_keep_their_label(bells):
    V, F, C = bells
    left, right = _box_faces(C)
    seeds = np.array([left[0], right[0]])
    seg = random_walk_segmentation(V, F, seed_faces=seeds, min_area=0.0)
    assert seg.face_labels[seeds[0]] != seg.face_labels[seeds[1]]
    # a flat box side walled in by sharp creases hangs on floored weights (condition ~1e6): 1e-6
    np.testing.assert_allclose(seg.probabilities.sum(axis=1), 1.0, atol=1e-6, err_msg="probabilities sum to 1")
    assert np.all(seg.probabilities >= -1e-12)


def _folded_strip():
    # a strip along x, extruded along y, normals up: a valley fold at x = 1 (concave) and a ridge
    # fold of the same angle at x = 2 (convex)
    prof = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.5), (3.0, 0.5)]
    V = np.array([[x, y, z] for x, z in prof for y in (0.0, 1.0)])
    F = []
    for k in range(3):
        a, b, c, d = 2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3  # (x_k, 0), (x_k, 1), (x_k+1, 0), (x_k+1, 1)
        F += [[a, c, d], [a, d, b]]
    return V, np.array(F)


def test_concave_edges_cost_five_times_more():
    V, F = _folded_strip()
    from canonforms.canon.operators import face_normals

    assert np.all(face_normals(V, F)[:, 2] > 0)
    W, pairs, length = face_dual_graph(V, F)
    C = V[F].mean(axis=1)
    mid = C[pairs].mean(axis=1)[:, 0]  # x of the shared edge's neighbourhood
    valley = np.flatnonzero(np.abs(mid - 1.0) < 0.4)
    ridge = np.flatnonzero(np.abs(mid - 2.0) < 0.4)
    valley = [p for p in valley if abs(C[pairs[p, 0], 0] - C[pairs[p, 1], 0]) > 0.5]
    ridge = [p for p in ridge if abs(C[pairs[p, 0], 0] - C[pairs[p, 1], 0]) > 0.5]
    assert len(valley) == 1 and len(ridge) == 1
    wv = W[pairs[valley[0], 0], pairs[valley[0], 1]] / length[valley[0]]
    wr = W[pairs[ridge[0], 0], pairs[ridge[0], 1]] / length[ridge[0]]
    # -log(w / l) = d / (sigma mean d) and d = eta / 2 |n_f - n_g|^2 with the same |n_f - n_g|
    assert -np.log(wv) / -np.log(wr) == pytest.approx(1.0 / 0.2, rel=1e-9)
    flat = np.flatnonzero(np.abs(W[pairs[:, 0], pairs[:, 1]].A1 - length) < 1e-12)
    assert flat.size == 3, "the diagonal inside each flat quad costs nothing (d = 0)"


def test_merge_removes_tiny_segments():
    V, F = icosphere(2)
    seg = random_walk_segmentation(V, F, n_seeds=30, min_area=0.08, device=DEV)
    from canonforms.canon.operators import face_areas

    A = face_areas(V, F)
    seg_area = np.bincount(seg.face_labels, weights=A) / A.sum()
    assert seg.n_segments < 30
    assert seg_area.min() >= 0.08
    assert set(np.unique(seg.face_labels)) == set(range(seg.n_segments)), "labels are consecutive"


def test_vertex_labels_follow_the_faces(bells):
    V, F, C = bells
    seg = random_walk_segmentation(V, F, n_seeds=2, min_area=0.0, device=DEV)
    vl = seg.vertex_labels(F, len(V))
    assert vl.shape == (len(V),) and vl.min() >= 0
    far = np.abs(V[:, 0]) > 0.6
    assert len(np.unique(vl[far & (V[:, 0] < 0)])) == 1 and len(np.unique(vl[far & (V[:, 0] > 0)])) == 1


def test_bad_input(bells):
    V, F, _ = bells
    with pytest.raises(ValueError, match="n_seeds"):
        random_walk_segmentation(V, F, n_seeds=0)
    with pytest.raises(ValueError, match="seed_faces"):
        random_walk_segmentation(V, F, seed_faces=[0, len(F)])
    with pytest.raises(ValueError, match="seed_faces"):
        random_walk_segmentation(V, F, seed_faces=[3, 3])
    with pytest.raises(ValueError, match="min_area"):
        random_walk_segmentation(V, F, n_seeds=2, min_area=1.5, device=DEV)
    with pytest.raises(ValueError, match="eta_concave"):
        face_dual_graph(V, F, eta_concave=0.0)
