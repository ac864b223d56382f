"""The conformal-factor system assembled on a Warp device (kernels.cotan_system) against its numpy twin."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.conformal import (
    _corner_geometry,
    _defect,
    _pinned_laplacian,
    conformal_factor,
    edge_topology,
    local_maxima,
)
from canonforms.canon.tolerances import TOL
from meshes import icosphere, spiked_sphere


def _system(V, F, pinned, device):
    from canonforms.kernels.cotan_system import CotanSystem

    topo = edge_topology(F, len(V))
    eoff = np.r_[0, np.cumsum(topo.edge_faces)]
    return topo, CotanSystem(V, F, edge_offsets=eoff, edge_corners=topo.edge_corners,
                             vertex_offsets=topo.vertex_corners[0], vertex_corners=topo.vertex_corners[1],
                             nbr_offsets=topo.neighbours[0], nbr=topo.neighbours[1],
                             nbr_edges=topo.neighbour_edges, boundary=topo.boundary, pinned=pinned,
                             max_cot=TOL.max_cot, device=device)


def _warp_only(device):
    if device.startswith("opencl"):
        from canonforms.kernels.cotan_system import CotanSystem

        with pytest.raises(ValueError, match="Warp devices"):
            CotanSystem(*icosphere(0), edge_offsets=[0], edge_corners=[], vertex_offsets=[0], vertex_corners=[],
                        nbr_offsets=[0], nbr=[], nbr_edges=[], boundary=[], pinned=[], max_cot=1e8, device=device)
        pytest.skip("the system is assembled on Warp devices only (checked: OpenCL is refused by name)")


def test_device_system_equals_the_numpy_twin(device):
    _warp_only(device)
    # an open star (a boundary), a second component, a vertex in no face and a sliver triangle
    V, F = spiked_sphere(3)
    F = F[np.all(V[F][:, :, 2] > -0.5, axis=1)]
    Vb, Fb = icosphere(1)
    n1 = len(V)
    V2 = np.r_[V, [[9.0, 9.0, 9.0]], Vb + 4.0, [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.5, 1e-9, 5.0]]]
    F2 = np.r_[F, Fb + n1 + 1, [[len(V2) - 3, len(V2) - 2, len(V2) - 1]]]
    n = len(V2)
    pinned = np.zeros(n, dtype=bool)
    pinned[[0, n1, n1 + 1]] = True
    topo, cs = _system(V2, F2, pinned, device)
    angles, cot, dbl = _corner_geometry(V2, F2)
    np.testing.assert_allclose(cs.K, _defect(F2, n, angles, topo), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cs.area, np.bincount(F2.ravel(), weights=np.repeat(dbl / 6, 3), minlength=n),
                               rtol=1e-12, atol=0)
    assert cs.K[n1] == 0.0 and cs.area[n1] == 0.0  # the vertex in no face
    # the device rows of the unpinned vertices equal the host's pinned Laplacian
    keep = np.flatnonzero(~pinned)
    ref = _pinned_laplacian(topo, cot, keep).toarray()
    off, col = topo.neighbours
    val = cs.system.values.numpy()
    dense = np.zeros((n, n))
    for i in range(n):
        dense[i, col[off[i]:off[i + 1]]] = val[off[i]:off[i + 1]]
    dense[np.arange(n), np.arange(n)] = cs.diag
    scale = np.abs(ref).max()
    assert np.abs(dense[np.ix_(keep, keep)] - ref).max() <= 1e-12 * scale
    # pinned rows are the identity
    np.testing.assert_array_equal(dense[pinned], np.eye(n)[pinned])


def test_conformal_factor_on_the_device_equals_the_lu(device):
    _warp_only(device)
    V, F = spiked_sphere(3)
    lu = conformal_factor(V, F, solver="factor")
    cg = conformal_factor(V, F, solver="cg", device=device)
    np.testing.assert_allclose(cg, lu, atol=1e-8 * np.ptp(lu))
    # the six tips (equal by symmetry: their order is rounding noise under either solver)
    assert set(local_maxima(cg, F)[:6].tolist()) == set(local_maxima(lu, F)[:6].tolist())
