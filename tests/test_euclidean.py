"""Rows euclidean_random / euclidean_normalised (canon/methods/euclidean.py)."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import METHODS, Mesh, canonical_form
from canonforms.canon.meshops import icosphere
from canonforms.canon.methods.euclidean import euclidean_embedding, euclidean_pairs, feature_points
from canonforms.canon.quality import edge_length_distortion, pose_residual
from canonforms.retrieval.synthetic import generate_model
from conftest import BACKENDS

#: the first backend present (the Warp CPU here; CUDA where the GPU box's Warp has no CPU compiler)
DEV = BACKENDS[0]

ROWS = ["euclidean_random", "euclidean_normalised"]
#: mean relative edge-length error stated for the default beta on the built-in meshes
#: (docs/perf_euclidean.md measures it over the whole data set)
EDGE_BOUND = {"euclidean_random": 0.08, "euclidean_normalised": 0.08}


def test_registered_in_paper_order():
    keys = list(METHODS)
    assert keys.index("gps") < keys.index("euclidean_random") < keys.index("euclidean_normalised")
    assert METHODS["euclidean_random"].defaults["beta"] > 0


@pytest.fixture(scope="module")
def poses():
    # two poses of one subject share the faces (ground-truth correspondence)
    return [generate_model("humanoid", 0, p, n_vertices=1500) for p in (0, 1)]


@pytest.mark.parametrize("method", ROWS)
def test_form_keeps_edges_and_reduces_pose_residual(method, poses):
    a, b = poses
    fa = canonical_form(a, method, device=DEV)
    fb = canonical_form(b, method, device=DEV)
    for m, f in ((a, fa), (b, fb)):
        assert np.array_equal(f.faces, m.faces)
        assert np.all(np.isfinite(f.vertices))
        assert edge_length_distortion(m, f)["mean"] < EDGE_BOUND[method]
    # the forms of two poses are closer (after similarity alignment) than the poses themselves
    assert pose_residual(fa.vertices, fb.vertices) < pose_residual(a.vertices, b.vertices)


@pytest.mark.parametrize("variant", [None, "noise", "topo_noise"])
def test_finite_form_on_dataset_sample(variant):
    m = generate_model("quadruped", 1, 2, n_vertices=1200, variant=variant)
    for method in ROWS:
        f = canonical_form(m, method, device=DEV)
        assert np.array_equal(f.faces, m.faces)
        assert np.all(np.isfinite(f.vertices))


def test_disconnected_components_are_placed_apart():
    V, F = icosphere(2)
    Vs = V * np.array([1.5, 0.6, 0.6])
    mesh = Mesh(np.r_[V, Vs + 0.5], np.r_[F, F + len(V)])  # overlapping in the input
    st = []
    X = euclidean_embedding(mesh, beta=1.0, normalised=False, device=DEV, stats=st)
    assert len(st) == 2 and all(s["n"] == len(V) for s in st)
    A, B = X[: len(V)], X[len(V):]
    # disjoint along x
    assert A[:, 0].max() < B[:, 0].min() or B[:, 0].max() < A[:, 0].min()
    # each part got its own SMACOF: its edges are kept as well as in a one-part mesh
    for part, Vp in ((A, V), (B, Vs)):
        assert edge_length_distortion(Mesh(Vp, F), part)["mean"] < 0.3
    # the largest part (ties: the first) sits at the origin
    assert np.abs(A.mean(axis=0)).max() < 1e-9


def test_few_feature_points_still_give_a_form():
    # a tetrahedron: n = 4, round(sqrt(4)) = 2 feature points at most
    V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]])
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    for method in ROWS:
        f = canonical_form(Mesh(V, F), method, device=DEV)
        assert np.all(np.isfinite(f.vertices))
        assert edge_length_distortion(Mesh(V, F), f)["mean"] < 0.5
    # a round sphere has (almost) no dominant maxima; with a single feature point there is no
    # feature pair and the form is the scaled input
    Vs, Fs = icosphere(2)
    idx, phi = feature_points(Vs, Fs, count=1, pad=False)
    pairs, delta, w = euclidean_pairs(Vs, Fs, idx, np.ones(len(Vs)), beta=1.0, normalised=True)
    assert len(pairs) == len(Fs) * 3 // 2
    st = []
    euclidean_embedding(Mesh(Vs * 3.0, Fs), beta=1.0, normalised=False, device=DEV, stats=st)
    assert st[0]["features"] == round(np.sqrt(len(Vs)))


def test_feature_padding_random_vs_normalised():
    V, F = icosphere(2)
    idx_r, phi = feature_points(V, F, pad=True, seed=3)
    idx_n, _ = feature_points(V, F, pad=False, phi=phi)
    k = round(np.sqrt(len(V)))
    assert len(idx_r) == k and len(np.unique(idx_r)) == k
    assert len(idx_n) <= k
    np.testing.assert_array_equal(idx_r[: len(idx_n)], idx_n)


def test_normalised_weights_sum():
    V, F = icosphere(2)
    idx = np.arange(0, 60, 5)
    phin = np.linspace(0, 1, len(V))
    P, d, w = euclidean_pairs(V, F, idx, phin, beta=2.0, normalised=True)
    ne = len(F) * 3 // 2
    le = d[:ne]
    np.testing.assert_allclose(w[:ne], 2.0 / le**2 / ne)
    np.testing.assert_allclose(w[ne:].sum(), 1.0)
    np.testing.assert_allclose(d[ne:], 10.0)
    a, b = P[ne:, 0], P[ne:, 1]
    Pr, dr, wr = euclidean_pairs(V, F, idx, phin, beta=2.0, normalised=False)
    np.testing.assert_allclose(wr[ne:], 0.5 * (phin[a] + phin[b]))
    np.testing.assert_allclose(wr[:ne], 2.0 / le**2)


def test_bad_parameters():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="beta"):
        canonical_form(Mesh(V, F), "euclidean_random", beta=-1.0)
    with pytest.raises(ValueError, match="solver"):
        canonical_form(Mesh(V, F), "euclidean_normalised", solver="dense")
