"""The conformal-factor system of a triangle mesh, assembled on a Warp device.

For the Poisson solve of the conformal factor
(:func:`canonforms.canon.conformal.conformal_factor`) the device computes, in
three launches and without atomics:

1. per face: the three corner angles (atan2 form), the three cotangents
   (clamped to ``+-max_cot`` exactly as
   :func:`canonforms.canon.operators.cotangents`) and twice the area, from
   one cross product;
2. per edge: the cotangent weight ``w_e = 1/2 (cot a + cot b)``, summed over
   the corners opposite the edge (one for a boundary edge);
3. per vertex: the angle defect ``K_i = 2 pi - sum of its angles`` (``pi -``
   on the boundary, ``0`` for a vertex in no face), the barycentric area
   (a third of each incident face) and its row of the PSD cotangent
   Laplacian ``L`` -- the diagonal ``sum_j w_ij`` and the entries ``-w_ij``
   over the 1-ring -- with pinned rows replaced by the identity.

Every sum walks a fixed list (the corners of a vertex, the corners of an
edge, the 1-ring) in the order the host gave it, so the result is
deterministic on a device and equals the float64 numpy twin
(``canon.conformal._corner_geometry`` / ``_defect`` / ``_pinned_laplacian``)
to rounding (tests/test_conformal_device.py).  The matrix stays on the device
as a :class:`canonforms.kernels.sparse_solve.DeviceSystem` for the CG solve.

Warp devices only (``cpu``, ``cuda``); on OpenCL the host twin assembles the
system for the host LU.
"""

from __future__ import annotations

import numpy as np

from .device import resolve_device, warp
from .sparse_solve import DeviceSystem

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["CotanSystem"]


@wp.kernel
def _faces(V: wp.array(dtype=wp.vec3d), F: wp.array2d(dtype=wp.int32), max_cot: wp.float64,
           ang: wp.array(dtype=wp.float64), cot: wp.array(dtype=wp.float64), dbl: wp.array(dtype=wp.float64)):
    f = wp.tid()
    p0 = V[F[f, 0]]
    p1 = V[F[f, 1]]
    p2 = V[F[f, 2]]
    e0 = p2 - p1
    e1 = p0 - p2
    e2 = p1 - p0
    d = wp.length(wp.cross(e2, -e1))
    dbl[f] = d
    for k in range(3):
        c = wp.float64(0.0)
        if k == 0:
            c = -wp.dot(e2, e1)
        elif k == 1:
            c = -wp.dot(e0, e2)
        else:
            c = -wp.dot(e1, e0)
        ang[3 * f + k] = wp.atan2(d, c)
        s = wp.max(d, wp.abs(c) / max_cot + wp.float64(1e-300))
        cot[3 * f + k] = wp.clamp(c / s, -max_cot, max_cot)


@wp.kernel
def _edges(eoff: wp.array(dtype=wp.int32), ecorner: wp.array(dtype=wp.int32), cot: wp.array(dtype=wp.float64),
           w: wp.array(dtype=wp.float64)):
    e = wp.tid()
    s = wp.float64(0.0)
    for k in range(eoff[e], eoff[e + 1]):
        s += cot[ecorner[k]]
    w[e] = wp.float64(0.5) * s


@wp.kernel
def _vertices(voff: wp.array(dtype=wp.int32), vcorner: wp.array(dtype=wp.int32), ang: wp.array(dtype=wp.float64),
              dbl: wp.array(dtype=wp.float64), full: wp.array(dtype=wp.float64), noff: wp.array(dtype=wp.int32),
              nedge: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float64), pinned: wp.array(dtype=wp.int32),
              K: wp.array(dtype=wp.float64), area: wp.array(dtype=wp.float64), diag: wp.array(dtype=wp.float64),
              val: wp.array(dtype=wp.float64)):
    i = wp.tid()
    a = wp.float64(0.0)
    s = wp.float64(0.0)
    for k in range(voff[i], voff[i + 1]):
        c = vcorner[k]
        a += ang[c]
        s += dbl[c / 3]
    if voff[i + 1] > voff[i]:
        K[i] = full[i] - a
    else:
        K[i] = wp.float64(0.0)
    area[i] = s / wp.float64(6.0)
    d = wp.float64(0.0)
    for k in range(noff[i], noff[i + 1]):
        we = w[nedge[k]]
        d += we
        if pinned[i] != 0:
            val[k] = wp.float64(0.0)
        else:
            val[k] = -we
    if pinned[i] != 0:
        diag[i] = wp.float64(1.0)
    else:
        diag[i] = d


class CotanSystem:
    """Angle defect, vertex areas and the pinned cotangent Laplacian of one mesh on a Warp device.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    edge_offsets, edge_corners : the corners opposite each edge, grouped by edge (CSR)
    vertex_offsets, vertex_corners : the corners at each vertex, grouped by vertex (CSR)
    nbr_offsets, nbr, nbr_edges : the 1-ring by vertex (CSR) and the edge of every entry
    boundary : (n,) bool
    pinned : (n,) bool
        Rows replaced by the identity (the solve keeps them at their start, 0).
    max_cot : float
        The cotangent clamp.
    device : None or str
        A Warp device.

    Attributes
    ----------
    K, area : (n,) float64 host arrays (read back once)
    diag : (n,) float64 host array, the Laplacian's diagonal (1 on pinned rows)
    system : DeviceSystem, the pinned Laplacian on the device
    """

    def __init__(self, V, F, *, edge_offsets, edge_corners, vertex_offsets, vertex_corners, nbr_offsets, nbr,
                 nbr_edges, boundary, pinned, max_cot: float, device=None):
        dev = resolve_device(device)
        if not dev.is_warp:
            raise ValueError(f"CotanSystem runs on Warp devices (cpu / cuda), got {dev.name}")
        d = self.device = dev.warp_name
        V = np.ascontiguousarray(V, dtype=np.float64)
        n, m = len(V), len(F)
        e = len(edge_offsets) - 1

        def i32(a):
            return wp.array(np.ascontiguousarray(a, dtype=np.int32), dtype=wp.int32, device=d)

        f64 = wp.float64
        Fd = wp.array(np.ascontiguousarray(F, dtype=np.int32), dtype=wp.int32, ndim=2, device=d)
        ang, cot = (wp.empty(3 * m, dtype=f64, device=d) for _ in range(2))
        dbl = wp.empty(m, dtype=f64, device=d)
        w = wp.empty(max(e, 1), dtype=f64, device=d)
        K, area, diag = (wp.empty(n, dtype=f64, device=d) for _ in range(3))
        val = wp.empty(max(len(nbr), 1), dtype=f64, device=d)
        full = np.where(np.asarray(boundary, dtype=bool), np.pi, 2.0 * np.pi)
        noff, col = i32(nbr_offsets), i32(nbr)
        wp.launch(_faces, dim=m, inputs=[wp.array(V, dtype=wp.vec3d, device=d), Fd, f64(max_cot), ang, cot, dbl],
                  device=d)
        if e:
            wp.launch(_edges, dim=e, inputs=[i32(edge_offsets), i32(edge_corners), cot, w], device=d)
        wp.launch(_vertices, dim=n, inputs=[i32(vertex_offsets), i32(vertex_corners), ang, dbl,
                                            wp.array(full, dtype=f64, device=d), noff, i32(nbr_edges), w,
                                            i32(np.asarray(pinned, dtype=bool)), K, area, diag, val], device=d)
        self.K, self.area, self.diag = K.numpy(), area.numpy(), diag.numpy()
        self.system = DeviceSystem(noff, col, val, diag, d)
