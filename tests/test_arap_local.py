"""ARAP local-step kernel (kernels/arap_local.py): Horn rotations and the global step's right-hand side against numpy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from canonforms.canon.operators import cotan_laplacian
from canonforms.canon.quality import unique_edges
from canonforms.canon.unfold_global import _HostArapLocal, arap_local_global, best_rotations
from canonforms.kernels.arap_local import ArapLocalStep
from canonforms.kernels.unfold import UnfoldTuning
from meshes import bumpy, icosphere

#: float64 kernels against float64 numpy (sums in another order), relative to the values' magnitude
F64 = 1e-10


def _blob():
    m = bumpy(0, sub=2)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces)


def _graph(V, F):
    E = unique_edges(F)
    w = np.maximum(-np.asarray(cotan_laplacian(V, F).tocsr()[E[:, 0], E[:, 1]]).ravel(), 1e-3)
    n = len(V)
    W = sp.coo_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n)).tocsr()
    W.sort_indices()
    return E, w, W


def test_rotations_and_rhs_match_numpy(device, rng):
    V, F = icosphere(2)
    E, w, W = _graph(V, F)
    K = ArapLocalStep(V, W.indptr, W.indices, W.data, device=device)
    host = _HostArapLocal(V, E, w)
    X = V @ np.linalg.qr(rng.standard_normal((3, 3)))[0].T + 0.05 * rng.standard_normal(V.shape)
    for step in range(3):  # the quaternions are warm-started from the previous call on both sides
        b = K.rhs(X)
        ref = host.rhs(X)
        assert np.abs(b - ref).max() <= F64 * np.abs(ref).max(), step
        R, q = K.rotations()
        assert np.abs(R - best_rotations(_covariances(V, E, w, X), host._q)[0]).max() <= 1e-8
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        assert np.allclose(np.linalg.det(R), 1.0, atol=1e-10)
        X = X + 0.02 * rng.standard_normal(X.shape)


def _covariances(V, E, w, X):
    i, j = E[:, 0], E[:, 1]
    P = w[:, None, None] * (X[i] - X[j])[:, :, None] * (V[i] - V[j])[:, None, :]
    C = np.zeros((len(V), 3, 3))
    np.add.at(C, i, P)
    np.add.at(C, j, P)
    return C


def test_rigid_motion_gives_its_rotation(device):
    # X = Q V + t: every 1-ring covariance is Q times a PSD matrix, so every R_i is Q and b = L (Q V)
    V, F = _blob()
    E, w, W = _graph(V, F)
    Q = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 degrees about z
    K = ArapLocalStep(V, W.indptr, W.indices, W.data, device=device)
    b = K.rhs(V @ Q.T + [1.0, 2.0, 3.0])
    R, _ = K.rotations()
    assert np.abs(R - Q).max() < 1e-9
    L = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    assert np.abs(b - L @ (V @ Q.T)).max() < 1e-9 * np.abs(b).max()


def test_local_global_on_device_matches_host(device):
    V, F = _blob()
    host = arap_local_global(V, F, kappa=0.3, iterations=8, device="cpu", tuning=UnfoldTuning(host_on_cpu=True))
    dev = arap_local_global(V, F, kappa=0.3, iterations=8, device=device)
    assert np.abs(dev - host).max() < 1e-8 * np.abs(host).max()
    assert np.var(dev, axis=0).sum() > np.var(V - V.mean(0), axis=0).sum()  # the spread term pushed it apart


def test_bad_input_is_refused():
    V, F = icosphere(1)
    E, w, W = _graph(V, F)
    with pytest.raises(ValueError, match="rowptr"):
        ArapLocalStep(V, W.indptr[:-1], W.indices, W.data, device="cpu")
    with pytest.raises(ValueError, match="out of range"):
        ArapLocalStep(V, W.indptr, W.indices + len(V), W.data, device="cpu")
    with pytest.raises(ValueError, match="NaN"):
        ArapLocalStep(V, W.indptr, W.indices, np.full_like(W.data, np.nan), device="cpu")
    K = ArapLocalStep(V, W.indptr, W.indices, W.data, device="cpu")
    with pytest.raises(ValueError, match=r"X must be \(42, 3\), got shape \(41, 3\)"):
        K.rhs(V[:-1])
    with pytest.raises(ValueError, match="X contains NaN"):
        K.rhs(np.full_like(V, np.nan))
