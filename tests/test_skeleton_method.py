"""The ``skeleton`` canonical-form row (Pickup et al. 2016) through the registry."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import METHODS, Mesh, canonical_form
from canonforms.canon.meshops import icosphere
from canonforms.canon.skeleton import curve_skeleton
from canonforms.canon.quality import edge_length_distortion, laplacian_detail_error, pose_residual
from canonforms.retrieval.synthetic import generate_model

from conftest import BACKENDS  # the run's backends (CANONFORMS_TEST_BACKENDS)
from skeleton_shapes import capsule, star

HOST = BACKENDS[0]  # Warp CPU here; the GPU box's Warp cannot compile for the CPU


def test_registered():
    info = METHODS["skeleton"]
    assert info.label == "Skeleton"
    assert info.defaults["simplify_to"] == 2000 and info.defaults["smacof_rtol"] == 1e-3
    assert info.defaults["smacof_max_iter"] == 3 and info.defaults["smacof_init"] == "straightened"


@pytest.mark.parametrize("cls,variant", [("man", None), ("cat", "noise"), ("snake", "topo_noise"), ("octopus", None)])
def test_finite_form_with_the_input_faces_and_details_kept(cls, variant):
    mesh = generate_model(cls, 1, 2, variant=variant)
    form = canonical_form(mesh, "skeleton", device=HOST)
    assert np.array_equal(form.faces, mesh.faces)
    assert np.all(np.isfinite(form.vertices))
    assert form.metadata["canonical_form"]["method"] == "skeleton"
    # triangles are moved by rotations: edge lengths change little (classic MDS: about 0.17-0.25 here)
    assert edge_length_distortion(mesh, form)["mean"] < 0.12
    assert laplacian_detail_error(mesh, form) < 0.5


def test_straightens_a_pose_pair():
    # two poses of one subject (shared connectivity): their forms are closer than the inputs
    a = generate_model("man", 0, 0)
    b = generate_model("man", 0, 1)
    fa, fb = canonical_form(a, "skeleton", device=HOST), canonical_form(b, "skeleton", device=HOST)
    assert pose_residual(fa, fb) < 0.75 * pose_residual(a, b)


@pytest.mark.parametrize("cls", ["octopus", "spider"])
def test_many_armed_pose_pair_is_not_made_worse(cls):
    # eight legs at one junction: SMACOF from the posed nodes (the MATLAB start, 100 updates) put the
    # forms of two poses further apart than the poses; the straightened start with 3 updates does not
    a, b = generate_model(cls, 0, 0), generate_model(cls, 0, 1)
    fa, fb = canonical_form(a, "skeleton", device=HOST), canonical_form(b, "skeleton", device=HOST)
    assert pose_residual(fa, fb) < pose_residual(a, b)
    old = [canonical_form(m, "skeleton", device=HOST, smacof_init="nodes", smacof_max_iter=100) for m in (a, b)]
    assert pose_residual(fa, fb) < pose_residual(*old)


def test_same_form_on_every_backend(device):
    m = star(3, n_vertices=700, grid=44)
    ref = canonical_form(m, "skeleton", device=HOST).vertices
    got = canonical_form(m, "skeleton", device=device).vertices
    assert np.all(np.isfinite(got))
    # SMACOF runs in float32 on the device; everything else is the same host code
    assert np.abs(got - ref).max() < 1e-3 * np.ptp(ref, axis=0).max()


def test_a_blob_falls_back_to_the_input():
    V, F = icosphere(3)  # a sphere contracts to a point: a skeleton of <= 2 nodes, no pose to undo
    form = canonical_form(Mesh(V * 2.0, F), "skeleton", device=HOST)
    assert np.array_equal(form.vertices, V * 2.0)


def test_disconnected_mesh_gives_a_finite_form():
    a = capsule(half_length=2.0, n_around=16)
    V = np.vstack([a.vertices, a.vertices + np.array([5.0, 0.0, 0.0])])
    two = Mesh(V, np.vstack([a.faces, a.faces + a.n_vertices]))
    form = canonical_form(two, "skeleton", device=HOST)
    assert np.all(np.isfinite(form.vertices))
    # each piece is moved by rotations of its triangles: its edge lengths change little
    for sl in (slice(0, a.n_vertices), slice(a.n_vertices, None)):
        assert edge_length_distortion(Mesh(V[sl], a.faces), form.vertices[sl])["mean"] < 0.1


def test_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="no face"):  # curve_skeleton itself; canonical_form strips such vertices
        curve_skeleton(Mesh(np.vstack([V, [[4.0, 0, 0]]]), F))
    with pytest.raises(ValueError, match="simplify_to"):
        canonical_form(Mesh(V, F), "skeleton", device=HOST, simplify_to=1)
    with pytest.raises(ValueError, match="smacof_init"):
        canonical_form(Mesh(V, F), "skeleton", device=HOST, smacof_init="random")
    with pytest.raises(ValueError, match="smacof_max_iter"):
        canonical_form(Mesh(V, F), "skeleton", device=HOST, smacof_max_iter=-1)
