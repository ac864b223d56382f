"""Rows constrained_mds and lian: finite forms with the input's faces, details kept, poses brought together."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import METHODS, Mesh, canonical_form
from canonforms.canon.geodesics import reuse_all_pairs
from canonforms.canon.quality import edge_length_distortion, laplacian_detail_error, pose_residual
from canonforms.retrieval.synthetic import generate_model

from conftest import BACKENDS

DEV = BACKENDS[0]  # the run's first backend: the GPU box's Warp has no CPU compiler

ROWS = ("constrained_mds", "lian")


@pytest.fixture(scope="module")
def pair():
    """Two poses of one subject (shared faces) and their classic / constrained / lian forms."""
    a = generate_model("humanoid", 0, 0)
    b = generate_model("humanoid", 0, 1)
    forms = {}
    for mesh in (a, b):
        with reuse_all_pairs():  # lian's guide reuses classic_mds's matrix
            for meth in ("classic_mds",) + ROWS:
                forms[(mesh.name, meth)] = canonical_form(mesh, meth, device=DEV)
    return a, b, forms


def test_rows_are_registered():
    for meth in ROWS:
        assert meth in METHODS and METHODS[meth].approximation


@pytest.mark.parametrize("meth", ROWS)
def test_details_kept_better_than_classic_mds(pair, meth):
    a, _, forms = pair
    cm, cf = forms[(a.name, "classic_mds")], forms[(a.name, meth)]
    e_cm, e_cf = edge_length_distortion(a, cm)["mean"], edge_length_distortion(a, cf)["mean"]
    d_cm, d_cf = laplacian_detail_error(a, cm), laplacian_detail_error(a, cf)
    assert e_cf < 0.75 * e_cm, f"{meth} edge distortion {e_cf:.3f} vs classic {e_cm:.3f}"
    assert d_cf < 0.9 * d_cm, f"{meth} detail error {d_cf:.3f} vs classic {d_cm:.3f}"


@pytest.mark.parametrize("meth", ROWS)
def test_pose_residual_reduced(pair, meth):
    a, b, forms = pair
    before = pose_residual(a.vertices, b.vertices)
    after = pose_residual(forms[(a.name, meth)].vertices, forms[(b.name, meth)].vertices)
    assert after < 0.6 * before, f"{meth}: pose residual {after:.3f}, originals {before:.3f}"


@pytest.mark.parametrize("variant", ["noise", "topo_noise"])
@pytest.mark.parametrize("meth", ROWS)
def test_finite_form_with_input_faces_on_variants(meth, variant):
    mesh = generate_model("quadruped", 1, 2, variant=variant)
    cf = canonical_form(mesh, meth, device=DEV)
    assert np.array_equal(cf.faces, mesh.faces)
    assert np.all(np.isfinite(cf.vertices))
    # a form, not a collapse: the size stays that of the mesh within a factor 2
    r0 = np.linalg.norm(mesh.vertices - mesh.vertices.mean(0), axis=1).mean()
    r1 = np.linalg.norm(cf.vertices - cf.vertices.mean(0), axis=1).mean()
    assert 0.5 < r1 / r0 < 2.0


@pytest.mark.parametrize("meth", ROWS)
def test_disconnected_mesh(meth):
    from canonforms.canon.meshops import icosphere

    V, F = icosphere(2)
    mesh = Mesh(np.r_[V, V * 0.5 + [4.0, 0, 0]], np.r_[F, F + len(V)], "two spheres")
    cf = canonical_form(mesh, meth, device=DEV)
    assert np.all(np.isfinite(cf.vertices))
    # each sphere is moved as a near-rigid piece: its edges keep their lengths
    assert edge_length_distortion(mesh, cf)["mean"] < 0.05


def test_rigid_shape_is_kept():
    # a sphere is its own canonical form: both rows return it up to a rigid motion
    from canonforms.canon.meshops import icosphere

    V, F = icosphere(3)
    mesh = Mesh(V, F, "sphere")
    for meth in ROWS:
        cf = canonical_form(mesh, meth, device=DEV)
        assert pose_residual(V, cf.vertices, scale=False, reflection=False) < 0.05, meth


@pytest.mark.parametrize("meth,bad", [
    ("constrained_mds", {"n_landmarks": 3}),
    ("constrained_mds", {"handle_weight": 0.0}),
    ("constrained_mds", {"n_steps": 0}),
    ("constrained_mds", {"geodesic_method": "exact"}),
    ("lian", {"n_seeds": 0}),
    ("lian", {"guide_vertices": 2}),
    ("lian", {"handle_weight": float("nan")}),
    ("lian", {"seam_width": -1.0}),
])
def test_bad_parameters(meth, bad):
    from canonforms.canon.meshops import icosphere

    V, F = icosphere(1)
    with pytest.raises(ValueError, match=next(iter(bad))):
        canonical_form(Mesh(V, F), meth, device=DEV, **bad)


def test_lian_form_agrees_at_two_resolutions():
    # the seam band has a geometric width, so a simplification of the mesh gets the same form: compare
    # the fine form at every vertex with the coarse form at the vertex it was collapsed into, after a
    # similarity alignment, against the same comparison of the two inputs (the collapse's own offset)
    from canonforms.canon.meshops import simplify

    fine = generate_model("man", 0, 0, n_vertices=3000)
    coarse = simplify(fine, 1200)
    vm = np.asarray(coarse.metadata["vertex_map"])
    ff = canonical_form(fine, "lian", device=DEV).vertices
    fc = canonical_form(coarse, "lian", device=DEV).vertices
    base = pose_residual(fine.vertices, coarse.vertices[vm])
    assert pose_residual(ff, fc[vm]) < base + 0.03  # measured 0.048 against 0.039
