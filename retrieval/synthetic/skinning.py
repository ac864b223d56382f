"""Skinning: smooth weights from the primitives, dual-quaternion skinning, and the proportion morph.

Poses move a rest mesh by dual-quaternion skinning (Kavan et al. 2008) with
smooth weights, so every pose of a body shares its connectivity (vertex
``i`` of one pose corresponds to vertex ``i`` of any other) and edge lengths
change little: edges inside a rigid part keep their length exactly, edges
in a joint's blend region stretch on the outside of a bend and shrink on
the inside.  :func:`_morph` carries the plan's reference mesh onto another
subject's proportions with the same faces.
"""

from __future__ import annotations

import numpy as np

from .surface import _prim_distance
from .templates import _Prim

_WEIGHT_WIDTH = 1.0  # blend width of the skinning weights, in local radii


def _ring_average(F: np.ndarray, n: int):
    """Row-stochastic one-ring averaging operator (self included), ``(n, n)`` sparse."""
    import scipy.sparse as sp

    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64) + sp.identity(n)
    return sp.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A


def _prim_weights(V: np.ndarray, F: np.ndarray, prims) -> np.ndarray:
    """Smooth per-primitive weights ``(n, P)`` (rows sum to 1) from distances to the rest primitives.

    Primitive ``i`` gets ``exp(-(s_i / (w r))^2)`` with ``s_i`` the vertex's
    distance to it minus its distance to the nearest primitive and ``r`` the
    nearest primitive's local radius; the weights are averaged four times
    over the one-ring so they vary smoothly across the mesh.
    """
    D = np.empty((len(V), len(prims)))
    Rl = np.empty_like(D)
    for i, q in enumerate(prims):
        D[:, i], Rl[:, i] = _prim_distance(q, V)
    near = D.argmin(1)
    r = Rl[np.arange(len(V)), near]
    S = D - D[np.arange(len(V)), near][:, None]  # (n, P) >= 0
    W = np.exp(-((S / (_WEIGHT_WIDTH * r[:, None])) ** 2))
    A = _ring_average(F, len(V))
    W /= W.sum(1, keepdims=True)
    for _ in range(4):
        W = A @ W
    return W / W.sum(1, keepdims=True)


def _skin_weights(V: np.ndarray, F: np.ndarray, sk) -> np.ndarray:
    """Skinning weights ``W (n, J)`` (rows sum to 1): :func:`_prim_weights` summed per owning joint."""
    Wp = _prim_weights(V, F, sk.prims)
    owners = np.array([q.owner for q in sk.prims])
    W = np.zeros((len(V), len(sk.parent)))
    np.add.at(W.T, owners, Wp.T)
    return W


def _prim_map(q: _Prim, q2: _Prim, V: np.ndarray) -> np.ndarray:
    """Carry points ``V (n, 3)`` from primitive ``q`` to its proportioned copy ``q2``; ``(n, 3)``.

    Capsule: the point's axial parameter is kept and its radial offset is
    scaled by the ratio of the local radii.  Ellipsoid: the point's
    coordinates in the ellipsoid's frame are scaled axis by axis.
    """
    if q.kind == "capsule":
        ba = q.b - q.a
        t = np.clip(((V - q.a) @ ba) / max(float(ba @ ba), 1e-30), 0.0, 1.0)
        foot = q.a + t[:, None] * ba
        r = q.ra + t * (q.rb - q.ra)
        r2 = q2.ra + t * (q2.rb - q2.ra)
        return q2.a + t[:, None] * (q2.b - q2.a) + (V - foot) * (r2 / np.maximum(r, 1e-12))[:, None]
    Q = (V - q.a) @ q.rot
    return q2.a + (Q * (q2.radii / q.radii)) @ q2.rot.T


def _morph(V: np.ndarray, F: np.ndarray, prims, prims2) -> np.ndarray:
    """Carry a mesh of the union of ``prims`` onto the union of ``prims2`` (same plan, other proportions).

    Each vertex is moved by the blend, with :func:`_prim_weights`, of
    :func:`_prim_map` over the primitives, then projected onto the target
    implicit surface by Newton steps along the field's gradient.  The faces
    are kept: every subject and class of one plan shares the plan's
    connectivity, so vertex ``i`` is the same body point on all of them
    (ground-truth correspondence across subjects).  Scaling moves a joint
    along its rest bone, so no rotation is involved and a linear blend of
    the per-primitive maps is exact inside each part.
    """
    from .surface import _grid_spacing, _relax, _union_grad

    Wp = _prim_weights(V, F, prims)
    X = np.zeros_like(V)
    for i, (q, q2) in enumerate(zip(prims, prims2)):
        X += Wp[:, i:i + 1] * _prim_map(q, q2, V)
    h = _grid_spacing(prims2)
    for _ in range(3):
        f, G = _union_grad(prims2, X, 0.05 * h, 2 * h)
        X = X - (f / np.maximum((G * G).sum(1), 1e-12))[:, None] * G
    return _relax(X, F, prims2, h)


def _skin_lbs(V: np.ndarray, W: np.ndarray, Rg: np.ndarray, tg: np.ndarray) -> np.ndarray:
    """Linear blend skinning: ``x' = sum_j W[:, j] (R_j x + t_j)``; returns ``(n, 3)``."""
    M = np.einsum("nj,jab->nab", W, Rg)  # (n, 3, 3) blended linear parts
    T = W @ tg  # (n, 3)
    return np.einsum("nab,nb->na", M, V) + T


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` of rotation matrices ``R (J, 3, 3)``; ``(J, 4)``."""
    J = len(R)
    q = np.empty((J, 4))
    for j in range(J):
        m = R[j]
        tr = np.trace(m)
        if tr > 0:
            s = 2.0 * np.sqrt(tr + 1.0)
            q[j] = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
        else:
            i = int(np.argmax(np.diag(m)))
            a, b = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(1.0 + m[i, i] - m[a, a] - m[b, b])
            v = np.empty(3)
            v[i] = 0.25 * s
            v[a] = (m[a, i] + m[i, a]) / s
            v[b] = (m[b, i] + m[i, b]) / s
            q[j] = ((m[b, a] - m[a, b]) / s, *v)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternion arrays ``(..., 4)``."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _skin(V: np.ndarray, W: np.ndarray, Rg: np.ndarray, tg: np.ndarray) -> np.ndarray:
    """Dual-quaternion skinning (Kavan et al. 2008) of ``V (n, 3)`` with weights ``W (n, J)``; ``(n, 3)``.

    Linear blending of rotation matrices shrinks a joint's blend region by
    ``cos(theta / 2)`` (a 90 degree elbow loses 30 % of its radius there); the
    normalised blend of unit dual quaternions is a rigid motion at every
    vertex, so strongly bent joints keep their thickness.  Quaternion signs
    are aligned per vertex with its heaviest joint's before blending (the
    shortest-path convention).
    """
    Q = _quat_from_matrix(Rg)  # (J, 4) real parts
    Te = np.concatenate([np.zeros((len(tg), 1)), tg], axis=1)
    D = 0.5 * _qmul(Te, Q)  # (J, 4) dual parts: translation after rotation
    piv = W.argmax(1)
    sgn = np.sign(Q @ Q.T)[piv]  # (n, J)
    sgn[sgn == 0] = 1.0
    Ws = W * sgn
    b0 = Ws @ Q  # (n, 4)
    be = Ws @ D
    nrm = np.linalg.norm(b0, axis=1, keepdims=True)
    b0, be = b0 / nrm, be / nrm
    w, v = b0[:, :1], b0[:, 1:]
    # rotate: x + 2 v x (v x x + w x); translate: 2 (w_e v - w v_e + v x v_e) with be = (w_e, v_e)
    X = V + 2.0 * np.cross(v, np.cross(v, V) + w * V)
    we, ve = be[:, :1], be[:, 1:]
    return X + 2.0 * (w * ve - we * v + np.cross(v, ve))