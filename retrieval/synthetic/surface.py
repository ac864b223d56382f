"""The implicit surface of a body and its mesh: smooth union of primitives, marching cubes, decimation.

A body's surface is the zero level set of a smooth union (polynomial
smooth-min) of tapered capsules and ellipsoids.  It is sampled on a grid,
meshed by marching cubes (scikit-image), decimated with fast-simplification
to the target vertex count (exact for genus 0: ``F = 2V - 4``), relaxed (a
few tangential Laplacian steps, each projected back onto the implicit
surface, so quadric decimation's slivers become well-shaped triangles), then
checked by :func:`canonforms.canon.validate_mesh` to be a single closed,
oriented, manifold surface (deterministic retries with other decimation
settings or a shifted grid otherwise).
"""

from __future__ import annotations

import numpy as np

from ...canon.mesh import Mesh
from ...canon.validate import validate_mesh, vertex_components
from .templates import _Prim

_BIG = 1e3  # field value far from every primitive (positive: outside)


def _prim_distance(q: _Prim, P: np.ndarray):
    """Approximate signed distance of points ``P (N, 3)`` to one primitive, and the local radius."""
    if q.kind == "capsule":
        ba = q.b - q.a
        L2 = float(ba @ ba)
        t = np.clip(((P - q.a) @ ba) / max(L2, 1e-30), 0.0, 1.0)
        r = q.ra + t * (q.rb - q.ra)
        d = np.linalg.norm(P - q.a - t[:, None] * ba, axis=1) - r
        return d, r
    # Quilez's ellipsoid bound: exact on the surface, a good distance estimate near it
    Q = (P - q.a) @ q.rot  # (N, 3) local coordinates
    k0 = np.linalg.norm(Q / q.radii, axis=1)
    k1 = np.linalg.norm(Q / q.radii**2, axis=1)
    d = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
    d = np.where(k1 < 1e-12, -q.radii.min(), d)  # at the centre
    return d, np.full(len(P), q.radii.min())


def _prim_bounds(q: _Prim):
    if q.kind == "capsule":
        r = max(q.ra, q.rb)
        return np.minimum(q.a, q.b) - r, np.maximum(q.a, q.b) + r
    # the rotated ellipsoid's axis-aligned box
    ext = np.sqrt(((q.rot * q.radii) ** 2).sum(1))
    return q.a - ext, q.a + ext


def _prim_min_radius(q: _Prim) -> float:
    return min(q.ra, q.rb) if q.kind == "capsule" else float(q.radii.min())


def _smin(a, b, k):
    """Polynomial smooth minimum (C1), blending over a width ``k``."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


_BLEND = 0.6  # smooth-union width as a fraction of the primitive's smaller radius


def _bulge(prims) -> np.ndarray:
    """Per primitive, how far the smooth union may reach beyond it: ``(p,)``.

    Each polynomial smooth-min lowers the field by at most ``k / 4``, and
    the lowerings of primitives blending at one place add up (a star's
    centre, a palm), so the surface can lie up to the sum of ``k / 4`` over
    the primitives whose blend zones overlap this one's outside its own box.
    """
    ks = np.array([_BLEND * _prim_min_radius(q) for q in prims])
    B = np.array([_prim_bounds(q) for q in prims])  # (p, 2, 3)
    lo, hi = B[:, 0] - ks[:, None], B[:, 1] + ks[:, None]
    overlap = np.all((lo[:, None] <= hi[None]) & (lo[None] <= hi[:, None]), axis=2)  # (p, p)
    return ks + overlap @ (ks / 4)


def _field(prims, h, offset):
    """Sample the smooth union on a grid of spacing ``h``; returns (values, origin).

    Each primitive only updates the grid block its bounding box (grown by the
    blend width, the accumulated smooth-min bulge and two cells) covers:
    outside it the primitive is farther than the blend width from any point
    where the union is near zero, so it cannot change the surface there.
    The grid is padded by the largest bulge plus three cells, so the surface
    never touches the grid's border.
    """
    reach = _bulge(prims)
    lo = np.min([_prim_bounds(q)[0] - r for q, r in zip(prims, reach)], axis=0)
    hi = np.max([_prim_bounds(q)[1] + r for q, r in zip(prims, reach)], axis=0)
    origin = lo - 3 * h + offset * h
    shape = np.ceil((hi + 3 * h - origin) / h).astype(int) + 1
    # float32 and coordinates relative to the origin: half the memory traffic, and a cell is
    # ~1e-2 of the shape, far above float32 resolution
    vol = np.full(tuple(shape), _BIG, dtype=np.float32)
    for q, r in zip(prims, reach):
        k = np.float32(_BLEND * _prim_min_radius(q))
        qlo, qhi = _prim_bounds(q)
        i0 = np.maximum(np.floor((qlo - r - 2 * h - origin) / h).astype(int), 0)
        i1 = np.minimum(np.ceil((qhi + r + 2 * h - origin) / h).astype(int) + 1, shape)
        ax = [(h * np.arange(i0[c], i1[c])).astype(np.float32) for c in range(3)]
        d = _grid_distance(q, origin, ax)
        blk = (slice(i0[0], i1[0]), slice(i0[1], i1[1]), slice(i0[2], i1[2]))
        vol[blk] = _smin(vol[blk], d, k)
    return vol, origin


def _grid_distance(q: _Prim, origin: np.ndarray, ax) -> np.ndarray:
    """:func:`_prim_distance` on the grid block ``ax`` (three 1-D axes relative to ``origin``).

    Broadcasts the axes instead of building an (N, 3) point list: the same
    formulas, a fraction of the temporaries.
    """
    f32 = np.float32
    a = (q.a - origin).astype(f32)
    px = ax[0][:, None, None] - a[0]
    py = ax[1][None, :, None] - a[1]
    pz = ax[2][None, None, :] - a[2]
    if q.kind == "capsule":
        ba = (q.b - q.a).astype(f32)
        L2 = max(float(ba @ ba), 1e-30)
        t = np.clip((px * ba[0] + py * ba[1] + pz * ba[2]) / f32(L2), 0.0, 1.0)
        ex, ey, ez = px - t * ba[0], py - t * ba[1], pz - t * ba[2]
        return np.sqrt(ex * ex + ey * ey + ez * ez) - (f32(q.ra) + t * f32(q.rb - q.ra))
    R = q.rot.astype(f32)
    r = q.radii.astype(f32)
    k0 = np.zeros(np.broadcast_shapes(px.shape, py.shape, pz.shape), f32)
    k1 = np.zeros_like(k0)
    for j in range(3):
        qj = px * R[0, j] + py * R[1, j] + pz * R[2, j]
        k0 += (qj / r[j]) ** 2
        k1 += (qj / r[j] ** 2) ** 2
    k0, k1 = np.sqrt(k0), np.sqrt(k1)
    return np.where(k1 < 1e-12, -r.min(), k0 * (k0 - 1.0) / np.maximum(k1, f32(1e-12)))


def _union(prims, P: np.ndarray, margin: float, offsets=(np.zeros(3),)) -> np.ndarray:
    """The smooth union at ``P + o`` for each offset ``o``: ``(len(offsets), N)``.

    The same fold as :func:`_field`, and it agrees with the grid wherever the
    result is below ``margin``: a primitive is evaluated only at points inside
    its bounding box grown by its reach (:func:`_bulge`) plus ``margin``, the
    blocks the grid uses.  Offsets (finite-difference steps, much smaller
    than ``margin``) share one selection of points per primitive.
    """
    offsets = [np.asarray(o, float) for o in offsets]
    f = np.full((len(offsets), len(P)), _BIG)
    ks = np.array([_BLEND * _prim_min_radius(q) for q in prims])
    reach = _bulge(prims)
    B = np.array([_prim_bounds(q) for q in prims])  # (p, 2, 3)
    lo = B[:, 0] - (reach + margin)[:, None]
    hi = B[:, 1] + (reach + margin)[:, None]
    inside = np.all((P[:, None, :] >= lo[None]) & (P[:, None, :] <= hi[None]), axis=2)  # (N, p)
    for i, q in enumerate(prims):
        sel = np.nonzero(inside[:, i])[0]
        if sel.size:
            Q = P[sel]
            for j, o in enumerate(offsets):
                d, _ = _prim_distance(q, Q + o)
                f[j, sel] = _smin(f[j, sel], d, ks[i])
    return f


def _union_grad(prims, P: np.ndarray, eps: float, margin: float):
    """Value and forward-difference gradient of the smooth union; ``(N,), (N, 3)``."""
    vals = _union(prims, P, margin, offsets=(np.zeros(3), *(eps * np.eye(3))))  # (4, N)
    return vals[0], ((vals[1:] - vals[0]) / eps).T


def _vertex_normals(V, F):
    N = np.zeros_like(V)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area-weighted
    for c in range(3):
        np.add.at(N, F[:, c], fn)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


_SMOOTH_ITERS = 8  # tangential relaxation steps after decimation


def _relax(V, F, prims, h):
    """Even out the decimated triangles: tangential Laplacian steps, each followed by a
    Newton projection back onto the implicit surface (so the shape does not shrink).

    Quadric decimation leaves slivers and near-zero edges; they would make the
    cotangent Laplacian and edge-length statistics needlessly bad.  Returns the
    input unchanged if any step would flip a triangle against the surface normal.
    """
    import scipy.sparse as sp

    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    A = sp.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A
    eps = 0.05 * h

    def normals(X):
        return np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])  # (m, 3) area-weighted

    def flipped(X):
        _, G = _union_grad(prims, X[F].mean(1), eps, 2 * h)
        return (normals(X) * G).sum(1) <= 0  # (m,) face normal against the outward gradient

    def project(Y):
        f, G = _union_grad(prims, Y, eps, 2 * h)
        return Y - (f / np.maximum((G * G).sum(1), 1e-12))[:, None] * G

    bad_start = flipped(V)  # faces decimation left against the gradient are not the relaxation's doing
    X = V.copy()
    for _ in range(_SMOOTH_ITERS):
        Nv = _vertex_normals(X, F)
        D = A @ X - X
        # one Newton step a relaxation step: the tangential moves are small, so the points stay
        # within the Newton step's quadratic range of the surface (a last step follows the loop)
        Y = project(X + 0.5 * (D - (D * Nv).sum(1, keepdims=True) * Nv))
        # where a step folds a triangle (thin parts, tight blends) keep those vertices where they were;
        # compare with the corners' smooth normals: a sliver's own normal is too noisy to judge by
        n_ref = Nv[F].sum(1)

        def folded(Z):
            # the face turned more than ~80 degrees away from the surface around it
            n = normals(Z)
            return (n_ref * n).sum(1) <= 0.2 * np.linalg.norm(n_ref, axis=1) * np.linalg.norm(n, axis=1)

        was_folded = folded(X)  # slivers already askew are judged by the gradient test below
        for _ in range(8):
            bad = folded(Y) & ~was_folded
            if not bad.any():
                break
            idx = np.unique(F[bad])
            Y[idx] = X[idx]
        else:
            break  # could not make this step fold-free: keep the last positions
        X = Y
    X = project(X)
    # faces that ended up against the outward gradient (and were not so before): put their
    # vertices and those vertices' neighbours back where decimation left them
    for _ in range(10):
        bad = flipped(X) & ~bad_start
        if not bad.any():
            return X
        idx = np.unique(F[bad])
        idx = np.unique(np.concatenate([idx, (A[idx] > 0).nonzero()[1]]))
        X[idx] = V[idx]
    return V


def _grid_spacing(prims) -> float:
    lo = np.min([_prim_bounds(q)[0] for q in prims], axis=0)
    hi = np.max([_prim_bounds(q)[1] for q in prims], axis=0)
    ext = float((hi - lo).max())
    rmin = min(_prim_min_radius(q) for q in prims)
    # about 2.5 cells across the thinnest radius, between 60 and 150 cells across the shape
    return float(np.clip(0.4 * rmin, ext / 150.0, ext / 60.0))


def _rest_genus0(prims, coarsen: float = 1.5) -> bool:
    """Whether the union of ``prims`` is one genus-0 surface, judged on a grid ``coarsen`` x coarser.

    A cheap screen for subjects whose drawn proportions make parts touch at
    rest: marching cubes (no decimation) on a coarser grid, which fuses
    near-contacts sooner than the real grid does, so it errs on the side of
    redrawing.
    """
    from skimage.measure import marching_cubes

    h = coarsen * _grid_spacing(prims)
    vol, origin = _field(prims, h, np.zeros(3))
    verts, faces, _, _ = marching_cubes(vol, 0.0, spacing=(h, h, h), allow_degenerate=False)
    V, F = _largest_component(verts.astype(np.float64), faces.astype(np.int64))
    return validate_mesh(V, F).euler_characteristic == 2


def _closed_manifold_problem(F: np.ndarray, n: int, V: np.ndarray | None = None) -> str | None:
    """Why ``F`` is not a single closed, consistently oriented 2-manifold (None if it is).

    The project's validator (:func:`canonforms.canon.validate_mesh`) decides;
    only faces with a repeated index count as degenerate here (tiny slivers
    that decimation leaves are evened out by :func:`_relax`).
    """
    if len(F) == 0:
        return "no faces"
    if np.any((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])):
        return "degenerate face with a repeated vertex"
    rep = validate_mesh(np.zeros((n, 3)) if V is None else V, F)
    if rep.n_duplicate_faces:
        return f"{rep.n_duplicate_faces} duplicate face(s)"
    if not rep.is_edge_manifold:
        return "non-manifold edge"
    if rep.n_boundary_edges:
        return "boundary edge (not watertight)"
    if not rep.is_oriented:
        return "inconsistent orientation"
    if rep.n_unreferenced_vertices:
        return f"{rep.n_unreferenced_vertices} unreferenced vertices"
    if rep.n_nonmanifold_vertices:
        return f"non-manifold vertex {int(rep.nonmanifold_vertices[0])}"
    if rep.n_components != 1:
        return f"{rep.n_components} connected components"
    return None


def _largest_component(V, F):
    """The component with the most vertices (marching cubes can leave specks where a blend dips below zero)."""
    n_comp, lab = vertex_components(F, len(V))
    if n_comp > 1:
        best = np.bincount(lab[lab >= 0], minlength=n_comp).argmax()
        F = F[lab[F[:, 0]] == best]
    used = np.unique(F)
    remap = -np.ones(len(V), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def _signed_volume(V, F) -> float:
    return float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0)


def _mesh_prims(prims, n_vertices: int, offset=None, expect_genus0: bool = True):
    """Marching cubes + decimation to a closed manifold of about ``n_vertices`` vertices.

    Deterministic retries: if a decimation result fails the manifold check,
    the aggressiveness and then the target are changed in a fixed sequence;
    if none passes, the grid is shifted by a fixed fraction of a cell and
    marching cubes runs again.
    """
    from skimage.measure import marching_cubes  # heavy: imported only when generating
    import fast_simplification

    h = _grid_spacing(prims)
    offset = np.zeros(3) if offset is None else np.asarray(offset, float)
    problem = "not tried"
    for shift in ((0.0, 0.0, 0.0), (0.37, 0.21, 0.13), (0.71, 0.53, 0.29)):
        vol, origin = _field(prims, h, offset + shift)
        verts, faces, _, _ = marching_cubes(vol, 0.0, spacing=(h, h, h), allow_degenerate=False)
        V0 = verts.astype(np.float64) + origin
        F0 = faces.astype(np.int64)
        V0, F0 = _largest_component(V0, F0)
        if _signed_volume(V0, F0) < 0:
            F0 = F0[:, ::-1].copy()  # outward normals (counter-clockwise seen from outside)
        for agg, target in ((7.0, n_vertices), (5.0, n_vertices), (3.0, n_vertices), (7.0, n_vertices + 7)):
            n_faces_target = 2 * target - 4  # Euler: a closed genus-0 mesh has F = 2V - 4
            if n_faces_target >= len(F0):
                V, F = V0, F0
            else:
                V, F = fast_simplification.simplify(V0, F0.astype(np.int32), target_count=n_faces_target, agg=agg)
                V = np.asarray(V, np.float64)
                F = np.asarray(F, np.int64)
            V, F = _largest_component(V, F)
            problem = _closed_manifold_problem(F, len(V), V)
            if problem is None and expect_genus0:
                chi = _euler_characteristic(F, len(V))
                if chi != 2:
                    problem = f"Euler characteristic {chi}, expected 2 (genus 0)"
            if problem is None:
                if _signed_volume(V, F) < 0:
                    F = F[:, ::-1].copy()
                return _relax(V, F, prims, h), F
    raise RuntimeError(f"synthetic mesher could not produce a closed manifold: {problem}")


def _euler_characteristic(F, n) -> int:
    return int(validate_mesh(np.zeros((n, 3)), F).euler_characteristic)


def mesh_topology(mesh: Mesh) -> dict:
    """Topological facts of a mesh: ``n_vertices, n_edges, n_faces, euler, genus, problem``.

    ``genus`` is ``(2 - euler) / 2`` (meaningful for a closed connected
    orientable manifold, i.e. when ``problem`` is None).  Computed by
    :func:`canonforms.canon.validate_mesh`.
    """
    F, n = np.asarray(mesh.faces), mesh.n_vertices
    rep = validate_mesh(mesh)
    chi = int(rep.euler_characteristic)
    return {
        "n_vertices": n,
        "n_edges": int(rep.n_edges),
        "n_faces": int(len(F)),
        "euler": chi,
        "genus": (2 - chi) / 2,
        "problem": _closed_manifold_problem(F, n, mesh.vertices),
    }
