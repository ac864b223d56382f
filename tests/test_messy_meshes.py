"""Every registered method on messy meshes: a finite form with the input's faces, or a clear error.

The meshes a user hands over: two disconnected pieces, a vertex in no face,
degenerate faces, a non-manifold fin, faces of flipped orientation, a far
translation and a tiny scale, a hole, an unwelded triangle soup and a mesh
that is mostly loose triangles.  The registry's own fallbacks are checked
exactly (a vertex in no face keeps its place, a soup is refused by name);
each method's handling of the rest is that its form is finite and of the
input's shape, or that it raises a ``ValueError`` / ``NonManifoldError``
that says what is wrong.  Runs on the first test backend.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from canonforms.canon import METHODS, Mesh, NonManifoldError, canonical_form
from canonforms.canon.meshops import icosphere
from canonforms.retrieval.synthetic import generate_model
from conftest import BACKENDS

DEV = BACKENDS[0]
_BASE = generate_model("man", 0, 1, n_vertices=300)
V0, F0 = np.asarray(_BASE.vertices, dtype=np.float64), np.asarray(_BASE.faces, dtype=np.int64)
N0 = len(V0)


def _two_parts():
    Vs, Fs = icosphere(2)
    return Mesh(np.r_[V0, 0.3 * Vs + [3.0, 0.0, 0.0]], np.r_[F0, Fs + N0], "two_parts")


def _hole():
    top = V0[np.argmax(V0[:, 1])]
    d = np.linalg.norm(V0[F0].mean(axis=1) - top, axis=1)
    return Mesh(V0, F0[d > np.quantile(d, 0.03)], "hole")  # its 2-ring's vertices are left in no face


def _fin():
    a, b = F0[0, 0], F0[0, 1]
    tip = 0.5 * (V0[a] + V0[b]) + [0.0, 0.0, 0.05]
    return Mesh(np.r_[V0, [tip]], np.r_[F0, [[a, b, N0]]], "fin")  # a third face on one edge


def _flipped():
    F = F0.copy()
    F[:20] = F[:20, ::-1]
    return Mesh(V0, F, "flipped")


CASES = {
    "two_parts": _two_parts,
    "loose_vertex": lambda: Mesh(np.r_[V0, [[5.0, 5.0, 5.0]]], F0, "loose_vertex"),
    "degenerate_faces": lambda: Mesh(V0, np.r_[F0, [[0, 0, 1], [2, 3, 3]]], "degenerate_faces"),
    "hole": _hole,
    "fin": _fin,
    "flipped": _flipped,
    "far": lambda: Mesh(V0 * 1e3 + 1e5, F0, "far"),
    "tiny": lambda: Mesh(V0 * 1e-6, F0, "tiny"),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("method", [m for m in METHODS if m != "original"])
def test_messy_mesh_gives_a_form_or_a_clear_error(method, case):
    mesh = CASES[case]()
    try:
        out = canonical_form(mesh, method, device=DEV)
    except NonManifoldError as exc:
        assert case == "fin" and "non-manifold" in str(exc)
        return
    X = out.vertices
    assert X.shape == mesh.vertices.shape and np.all(np.isfinite(X))
    np.testing.assert_array_equal(out.faces, mesh.faces)
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces.ravel()] = True
    # the registry's fallback: vertices in no face are not computed on and stay where they were
    np.testing.assert_array_equal(X[~used], mesh.vertices[~used])
    # a form, not the input handed back: the surface moved (the far and tiny cases relative to their size)
    moved = np.linalg.norm(X[used] - X[used].mean(0) - (mesh.vertices[used] - mesh.vertices[used].mean(0)), axis=1)
    size = np.linalg.norm(mesh.vertices[used] - mesh.vertices[used].mean(0), axis=1).max()
    assert moved.max() > 1e-3 * size


def test_soup_is_refused_by_name():
    soup = Mesh(V0[F0].reshape(-1, 3), np.arange(3 * len(F0)).reshape(-1, 3), "soup")
    for method in ("classic_mds", "gps", "yusuf"):
        with pytest.raises(ValueError, match="soup.*merge_duplicate_vertices"):
            canonical_form(soup, method, device=DEV)
    # the original is its own form, soup or not
    np.testing.assert_array_equal(canonical_form(soup, "original").vertices, soup.vertices)


def test_mostly_loose_triangles_warn_and_keep_their_place():
    rng = np.random.default_rng(0)
    k = 400  # 1,200 loose vertices against the body's 300
    tri = rng.normal(size=(k, 1, 3)) * 3.0 + rng.normal(size=(k, 3, 3)) * 0.05
    mesh = Mesh(np.r_[V0, tri.reshape(-1, 3)], np.r_[F0, N0 + np.arange(3 * k).reshape(-1, 3)], "littered")
    with pytest.warns(UserWarning, match="1200 of 1500 vertices"):
        X = canonical_form(mesh, "gps", device=DEV).vertices
    np.testing.assert_array_equal(X[N0:], mesh.vertices[N0:])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        canonical_form(_two_parts(), "gps", device=DEV)  # a second real piece is not litter
