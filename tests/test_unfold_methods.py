"""The liu and yusuf rows: finite forms with the input's faces, edge lengths kept, pose residual reduced."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import METHODS, canonical_form
from canonforms.canon.quality import edge_length_distortion, pose_residual
from canonforms.retrieval.synthetic import generate_model

from conftest import BACKENDS, needs_opencl, needs_warp_cpu

#: the rows run on the first test backend (the Warp CPU here, CUDA on the GPU box)
DEV = BACKENDS[0]


@pytest.fixture(scope="module")
def pair():
    # two poses of one subject (shared connectivity), 1,000 vertices to keep the test short
    return [generate_model("humanoid", 0, p, n_vertices=1000) for p in (0, 1)]


def test_registered_in_paper_order():
    keys = list(METHODS)
    assert "yusuf" in keys and "liu" in keys and keys.index("yusuf") < keys.index("liu")


@pytest.mark.parametrize("method", ["yusuf", "liu"])
def test_form_pose_and_edges(pair, method):
    m0, m1 = pair
    f0, f1 = canonical_form(m0, method, device=DEV), canonical_form(m1, method, device=DEV)
    for m, f in ((m0, f0), (m1, f1)):
        assert np.array_equal(f.faces, m.faces) and np.all(np.isfinite(f.vertices))
        # edge lengths kept on average to 1 % (the polish, see test_rows_polish_holds_every_edge)
        assert edge_length_distortion(m, f)["mean"] < 0.01
    # the pose is (largely) taken out: the two forms are closer than the two inputs
    assert pose_residual(f0, f1) < 0.5 * pose_residual(m0, m1)


@pytest.mark.parametrize("method", ["yusuf", "liu"])
@pytest.mark.parametrize("cls,subject,pose", [("quadruped", 1, 2), ("octopus", 0, 1)])
def test_sample_of_the_data_set(method, cls, subject, pose):
    m = generate_model(cls, subject, pose, n_vertices=1000)
    f = canonical_form(m, method, device=DEV)
    assert np.array_equal(f.faces, m.faces) and np.all(np.isfinite(f.vertices))
    assert edge_length_distortion(m, f)["mean"] < 0.15


@pytest.mark.parametrize("method", ["yusuf", "liu"])
def test_rows_polish_holds_every_edge(device, pair, method):
    """After the polish the edges hold to the rows' stated tolerance, on every backend.

    Stated (module docstrings): mean relative edge error <= 5e-3 and largest
    <= 0.1 (the 1e-2 target of ``tol`` is met on average, not on every edge:
    a closed surface is rigid, module canon.unfold).  Before the polish
    (``max_polish=0``) the same forms are 10-20 times further off.
    """
    from canonforms.canon.methods.liu import liu_form
    from canonforms.canon.methods.yusuf import yusuf_form
    from canonforms.canon.quality import unique_edges

    form = {"yusuf": yusuf_form, "liu": liu_form}[method]
    V, F = pair[0].vertices, pair[0].faces
    E = unique_edges(F)
    L0 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    X, info = form(V, F, device=device)
    err = np.abs(np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1) - L0) / L0
    assert np.all(np.isfinite(X))
    assert err.mean() <= 5e-3 and err.max() <= 0.1
    # the reported violation is the measured one (relative to the input's scale: the form is not rescaled)
    assert info.violation == pytest.approx(err.max(), rel=1e-3, abs=1e-5)
    X0, info0 = form(V, F, device=device, max_polish=0)
    err0 = np.abs(np.linalg.norm(X0[E[:, 1]] - X0[E[:, 0]], axis=1) - L0) / L0
    assert err0.mean() > 5 * err.mean() and info0.polish_sweeps == 0


def test_yusuf_topo_noise_is_finite():
    m = generate_model("quadruped", 1, 2, n_vertices=1000, variant="topo_noise")
    f = canonical_form(m, "yusuf", device=DEV)
    assert np.array_equal(f.faces, m.faces) and np.all(np.isfinite(f.vertices))


@needs_warp_cpu
@needs_opencl
def test_opencl_matches_cpu_form(pair):
    cl = [b for b in BACKENDS if b.startswith("opencl")]
    a = canonical_form(pair[0], "yusuf", device="cpu").vertices
    b = canonical_form(pair[0], "yusuf", device=cl[0]).vertices
    assert pose_residual(a, b) < 1e-2


def test_bad_params(pair):
    with pytest.raises(ValueError, match="kappa"):
        canonical_form(pair[0], "liu", kappa=1.5, device=DEV)
    with pytest.raises(ValueError, match="bending"):
        canonical_form(pair[0], "yusuf", bending=0.0, device=DEV)


def test_best_rotations_match_svd(rng):
    from canonforms.canon.unfold_global import best_rotations
    from scipy.spatial.transform import Rotation

    Rt = Rotation.random(500, random_state=1).as_matrix()
    # 1-ring-like covariances: a rotated positive diagonal (one axis small: a nearly flat ring) plus noise
    D = np.diag([1.0, 0.7, 0.05])
    S = Rt @ D + 0.05 * rng.standard_normal((500, 3, 3))
    U, _, Wt = np.linalg.svd(S)
    U[np.linalg.det(U @ Wt) < 0, :, 2] *= -1
    R, q = best_rotations(S)
    assert np.abs(R - U @ Wt).max() < 1e-6
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)


@pytest.mark.parametrize("method", ["yusuf", "liu"])
def test_disconnected_mesh_per_component(method):
    # the registered row unfolds each component on its own and moves it rigidly onto its input place;
    # the bare *_form (one connected edge graph) refuses a disconnected one
    from canonforms.canon import Mesh
    from canonforms.canon.meshops import icosphere
    from canonforms.canon.methods.liu import liu_form
    from canonforms.canon.methods.yusuf import yusuf_form
    from canonforms.canon.procrustes import procrustes

    form = {"yusuf": yusuf_form, "liu": liu_form}[method]
    V, F = icosphere(2)
    V = V * [1.5, 1.0, 0.6]
    far = np.array([4.0, 0.0, 0.0])
    two = Mesh(np.vstack([V, V + far, [[0.0, 9.0, 0.0]]]), np.vstack([F, F + len(V)]))  # + a vertex in no face
    with pytest.raises(ValueError, match="disconnected"):
        form(two.vertices, two.faces, device=DEV)
    X = canonical_form(two, method, device=DEV).vertices
    n = len(V)
    alone = form(V, F, device=DEV)[0]
    for part, offset in ((slice(0, n), 0.0), (slice(n, 2 * n), far)):
        Xp = X[part]
        # the component's own form, rigidly placed: same shape to rounding, near its input place
        T = procrustes(Xp, alone)
        assert np.abs(T.apply(alone) - Xp).max() < 1e-5 * np.abs(alone).max()  # float32 kernel rounding
        assert np.linalg.norm(Xp.mean(0) - (V + offset).mean(0)) < 0.1
    np.testing.assert_array_equal(X[-1], [0.0, 9.0, 0.0])  # the loose vertex stays where it was
