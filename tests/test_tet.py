"""Tetrahedral Yusuf (optional extra ``tet``: pytetwild): FE stiffness, barycentric embedding, the volumetric row."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.tet import embed, have_tetwild, tet_edges_and_weights

needs_tet = pytest.mark.skipif(not have_tetwild(), reason="optional extra 'tet' (pytetwild) not installed")


def _cube_tets():
    # the unit cube split into 6 tets around the diagonal 0-6 (Kuhn / Freudenthal)
    P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    T = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])
    return P, T


def test_fe_weights_reproduce_the_stiffness_matrix():
    P, T = _cube_tets()
    E, w = tet_edges_and_weights(P, T)
    n = len(P)
    K = np.zeros((n, n))
    K[E[:, 0], E[:, 1]] = K[E[:, 1], E[:, 0]] = -w
    K[np.diag_indices(n)] = np.bincount(np.r_[E[:, 0], E[:, 1]], np.r_[w, w], minlength=n)
    # P1 elements reproduce linear functions exactly: x^T K x = int |grad x|^2 = the cube's volume
    for a in range(3):
        x = P[:, a]
        assert x @ K @ x == pytest.approx(1.0, rel=1e-12)
    # and the Kuhn split's stiffness by hand: diagonal 0-6 has weight 0 (right dihedral angles), the
    # face diagonals 0-2, 0-5, 0-7 ... 1/6 * 0 as well; the cube edges at vertex 0 carry 1/3
    assert K[0, 1] == pytest.approx(-1.0 / 3.0) and K[0, 3] == pytest.approx(-1.0 / 3.0)
    assert K[0, 6] == pytest.approx(0.0, abs=1e-12)


def test_embedding_reproduces_points(rng):
    P, T = _cube_tets()
    X = rng.uniform(0, 1, (50, 3))
    B = embed(X, P, T)
    assert np.allclose(B @ P, X, atol=1e-12)
    assert B.data.min() >= -1e-12  # inside the cube: a containing tet (no extrapolation)
    assert np.allclose(np.asarray(B.sum(axis=1)).ravel(), 1.0)


def test_bad_volume_argument():
    from canonforms.canon.meshops import icosphere
    from canonforms.canon.methods.yusuf import yusuf_form

    V, F = icosphere(1)
    with pytest.raises(ValueError, match="volume"):
        yusuf_form(V, F, volume="cube")


@needs_tet
def test_tetrahedral_yusuf(device):
    from canonforms.canon.methods.yusuf import yusuf_form
    from canonforms.canon.quality import edge_length_distortion, pose_residual
    from canonforms.retrieval.synthetic import generate_model

    a, b = (generate_model("snake", 0, p, n_vertices=500) for p in (0, 1))
    fa, ia = yusuf_form(a.vertices, a.faces, volume="tet", device=device)
    fb, _ = yusuf_form(b.vertices, b.faces, volume="tet", device=device)
    assert np.all(np.isfinite(fa)) and fa.shape == a.vertices.shape
    assert ia.mean_violation <= 1e-2
    assert edge_length_distortion(a, fa)["mean"] <= 1e-2
    assert pose_residual(fa, fb) < 0.5 * pose_residual(a, b)
