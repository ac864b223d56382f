"""GPS (Rustamov 2007): eigenpairs against a dense reference, invariances, conventions."""

import numpy as np
import pytest
import scipy.linalg as la
import trimesh

from canonforms.canon import Mesh, canonical_form
from canonforms.canon.methods.spectral import gps_embedding, laplace_beltrami_eigenpairs
from canonforms.canon.operators import cotan_laplacian, mass_matrix


def _ellipsoid(subdiv=3, axes=(1.0, 0.7, 0.4)):
    s = trimesh.creation.icosphere(subdivisions=subdiv)
    return np.asarray(s.vertices) * np.asarray(axes), np.asarray(s.faces)


def _lumpy(subdiv=3):
    """An ellipsoid with its symmetries broken: distinct eigenvalues, non-zero third moments.

    (On a symmetric shape every third moment vanishes and the sign falls back to the
    largest entry, which is ambiguous between symmetric vertices.)
    """
    V, F = _ellipsoid(subdiv)
    return V + 0.25 * np.c_[V[:, 1] ** 2, V[:, 2] ** 2, V[:, 0] ** 2], F


def test_eigenpairs_match_dense_eigh():
    V, F = _ellipsoid(2)
    evals, evecs = laplace_beltrami_eigenpairs(V, F, 5)
    L, M = cotan_laplacian(V, F).toarray(), mass_matrix(V, F).toarray()
    ref = la.eigh(L, M, eigvals_only=True)
    np.testing.assert_allclose(evals, ref[1:6], rtol=1e-8, err_msg="ARPACK vs dense eigh")
    np.testing.assert_allclose(evecs.T @ M @ evecs, np.eye(5), atol=1e-8)
    np.testing.assert_allclose(L @ evecs, M @ evecs * evals, atol=1e-8 * np.abs(L).max())


def test_gps_is_rigid_and_pose_invariant():
    V, F = _lumpy(3)
    X0 = gps_embedding(V, F)
    R = la.expm(np.cross(np.eye(3), [0.3, -0.2, 0.9]))  # a rotation matrix
    X1 = gps_embedding(V @ R.T + [1.0, 2.0, -3.0], F)
    # intrinsic and with deterministic signs: identical up to rounding
    np.testing.assert_allclose(X1, X0, atol=1e-6 * np.abs(X0).max())


def test_sign_convention_positive_third_moment():
    V, F = _lumpy(3)
    X = gps_embedding(V, F)
    m = mass_matrix(V, F).diagonal()
    assert np.all(np.sum(m[:, None] * X**3, axis=0) > 0)


def test_registered_method_returns_finite_form_with_same_faces():
    V, F = _ellipsoid(2)
    mesh = Mesh(V, F, "ellipsoid")
    cf = canonical_form(mesh, "gps")
    assert np.array_equal(cf.faces, mesh.faces)
    assert np.all(np.isfinite(cf.vertices)) and cf.vertices.std(0).min() > 0
    assert cf.metadata["canonical_form"]["method"] == "gps"


def test_disconnected_skips_every_constant_vector():
    V, F = _ellipsoid(2)
    V2 = np.vstack([V, V + [5, 0, 0]])
    F2 = np.vstack([F, F + len(V)])
    evals, _ = laplace_beltrami_eigenpairs(V2, F2, 3)
    ref = laplace_beltrami_eigenpairs(V, F, 2)[0]
    # two copies: every non-trivial eigenvalue of one copy appears twice
    np.testing.assert_allclose(evals[:2], [ref[0], ref[0]], rtol=1e-6)


def test_zero_area_vertex_is_a_clear_error():
    V, F = _ellipsoid(1)
    V = np.vstack([V, [[9.0, 9.0, 9.0]]])  # unreferenced vertex: zero mass
    with pytest.raises(ValueError, match="zero area"):
        gps_embedding(V, F)


def test_repeatable_on_a_symmetric_shape():
    # a sphere's first non-trivial eigenspace is three-fold degenerate: the basis ARPACK returns
    # depends on its start vector, which is fixed, so repeated calls agree exactly
    s = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    X0 = gps_embedding(V, F)
    for _ in range(2):
        np.testing.assert_array_equal(gps_embedding(V, F), X0)
