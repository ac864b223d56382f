"""Subjects and poses: a class's proportions drawn into a skeleton, joint rotations drawn into a pose.

A *subject* scales the class's plan (:mod:`.templates`) by the class profile
times a seeded spread per body part (left/right symmetric), so the subjects
of a class vary around the class's proportions.  Scaling moves each joint
along its rest bone direction, so bone directions (and hence every joint's
swing axes) are the plan's: a pose drawn on one subject applies unchanged to
any other subject of the plan (:func:`_pose_local`, then :func:`_globals`).

A *pose* rotates each joint within its limits, scaled by ``strength``:
always a swing about an axis perpendicular to the bone, never a twist (a
cone for ball joints, an anisotropic range about two axes for swing joints
such as shoulders, hips, wing, leg, finger and tentacle roots, a fixed axis
for hinges such as elbows and knees), redrawing a joint's angle where its
subtree would pass through another part (sample balls inside the primitives).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .surface import _prim_distance, _rest_genus0
from .templates import CLASS_PROFILES, PLANS, _Prim, _Template

def _class_code(cls: str) -> int:
    return zlib.crc32(cls.encode())


def _rng(seed: int, cls: str, *stream: int) -> np.random.Generator:
    """One independent, reproducible stream per (seed, class, purpose, indices)."""
    return np.random.default_rng([int(seed), _class_code(cls), *map(int, stream)])


@lru_cache(maxsize=None)
def _template(plan: str) -> _Template:
    return PLANS[plan]()


@dataclass
class _Skeleton:
    parent: np.ndarray  # (J,) int
    pos: np.ndarray  # (J, 3) rest positions
    radius: np.ndarray  # (J,)
    limits: list
    prims: list  # list[_Prim] in rest pose
    depth_from: list  # per joint: dict joint -> tree distance (for fusion eligibility)
    leaf: np.ndarray  # (J,) bool


def _subject_skeleton(cls: str, subject: int, seed: int, attempt: int = 0, *,
                      neutral: bool = False) -> _Skeleton:
    """Scale the class's plan into one body variant (seeded, left/right symmetric).

    Each joint group's length and thickness factor is the class profile's
    times a uniform draw in ``[1 - spread, 1 + spread]``, and the whole body
    is scaled by a draw in ``[0.9, 1.1]``.  ``neutral=True`` gives the plan's
    template itself (every factor 1), the reference body that shared
    connectivity and shared poses are built on.  ``attempt > 0`` draws other
    proportions (a subject whose parts touch at rest is redrawn).
    """
    prof = CLASS_PROFILES[cls]
    t = _template(prof.plan)
    rng = _rng(seed, cls, 1, subject) if attempt == 0 else _rng(seed, cls, 1, subject, attempt)
    groups = sorted({j.group for j in t.joints})
    u_len = {g: rng.uniform(-1.0, 1.0) for g in groups}
    u_thick = {g: rng.uniform(-1.0, 1.0) for g in groups}
    scale = rng.uniform(0.9, 1.1)
    if neutral:
        f_len = [1.0] * len(t.joints)
        f_thick = [1.0] * len(t.joints)
        scale = 1.0
    else:
        sp = prof.spread
        f_len = [prof.length_of(j.group, j.name) * (1.0 + sp * u_len[j.group]) for j in t.joints]
        f_thick = [prof.thickness_of(j.group, j.name) * (1.0 + sp * u_thick[j.group]) for j in t.joints]
    J = len(t.joints)
    parent = np.array([j.parent for j in t.joints])
    pos = np.zeros((J, 3))
    radius = np.zeros(J)
    for i, j in enumerate(t.joints):
        if j.parent < 0:
            pos[i] = j.pos * scale
        else:
            off = j.pos - t.joints[j.parent].pos
            pos[i] = pos[j.parent] + off * f_len[i] * scale
        radius[i] = j.radius * f_thick[i] * scale
    prims = []
    for i, j in enumerate(t.joints):
        if j.parent >= 0 and j.bone:
            p = j.parent
            prims.append(_Prim("capsule", p, pos[p].copy(), pos[i].copy(), radius[p], radius[i], np.ones(3), np.eye(3)))
    for e in t.extras:
        o = e.owner
        fl = f_len[o] * scale
        f_th = f_thick[o] * scale
        P0 = t.joints[o].pos
        a = pos[o] + (e.a - P0) * fl
        b = pos[o] + (e.b - P0) * fl
        prims.append(_Prim(e.kind, o, a, b, e.ra * f_th, e.rb * f_th, e.radii * f_th, e.rot.copy()))
    # tree distances between joints (BFS on the undirected joint tree)
    adj = [[] for _ in range(J)]
    for i in range(J):
        if parent[i] >= 0:
            adj[i].append(parent[i])
            adj[parent[i]].append(i)
    dist = []
    for s in range(J):
        d = {s: 0}
        frontier = [s]
        while frontier:
            nxt = []
            for u in frontier:
                for v in adj[u]:
                    if v not in d:
                        d[v] = d[u] + 1
                        nxt.append(v)
            frontier = nxt
        dist.append(d)
    leaf = np.ones(J, bool)
    leaf[parent[parent >= 0]] = False
    return _Skeleton(parent, pos, radius, [j.limit for j in t.joints], prims, dist, leaf)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (rad) about unit ``axis``."""
    x, y, z = axis
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


#: default pose strength: the fraction of every joint's limit its angle is drawn in (0 gives the
#: rest pose, 1 each joint's full range).  The data sets use the full range: the paper's sets are
#: hard because articulation within a class is strong
POSE_STRENGTH = 1.0

_POSE_TRIES = 12  # draws per joint before it falls back to its rest angle
_CLEAR_REST = 0.25  # a sample this far (x its radius) outside another part at rest is checked ...
_CLEAR_POSED = 0.1  # ... and must stay this far outside it in the pose


def _joint_rotation(sk: _Skeleton, j: int, children, u: np.ndarray, strength: float) -> np.ndarray:
    """The local rotation of joint ``j`` for the uniforms ``u (2,)``: a swing, never a twist."""
    lim = sk.limits[j]
    if lim[0] == "hinge":
        return _rotation(lim[1], strength * np.radians(lim[2] + (lim[3] - lim[2]) * u[1]))
    if lim[0] not in ("ball", "swing") or not len(children[j]):
        return np.eye(3)
    d = sk.pos[children[j]].mean(0) - sk.pos[j]
    d /= np.linalg.norm(d)
    if lim[0] == "ball":
        # an axis perpendicular to the bone: swings without twist (twist gives candy-wrapper
        # skinning artefacts); sqrt: uniform over the disc of swing vectors, so large swings
        # are as common as their area says
        e1 = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        phi = 2 * np.pi * u[0]
        w = np.radians(lim[1]) * np.sqrt(u[1]) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    else:
        _, ax, lo, hi, lo2, hi2, side = lim
        e1 = ax - (ax @ d) * d  # perpendicular to the bone: no twist
        e1 /= np.linalg.norm(e1)
        e2 = side * np.cross(d, e1)  # mirrored side: mirrored angle (see _swing)
        w = np.radians(lo + (hi - lo) * u[0]) * e1 + np.radians(lo2 + (hi2 - lo2) * u[1]) * e2
    ang = strength * float(np.linalg.norm(w))
    return np.eye(3) if ang < 1e-12 else _rotation(w / np.linalg.norm(w), ang)


def _globals(sk: _Skeleton, Rl: np.ndarray):
    """Global transforms ``(R (J,3,3), t (J,3))`` from local rotations about the rest joints."""
    J = len(sk.parent)
    Rg = np.zeros((J, 3, 3))
    tg = np.zeros((J, 3))
    for j in range(J):  # templates list parents before children
        P = sk.pos[j]
        tl = P - Rl[j] @ P  # local: x -> R x + tl
        p = sk.parent[j]
        if p < 0:
            Rg[j], tg[j] = Rl[j], tl
        else:
            Rg[j] = Rg[p] @ Rl[j]
            tg[j] = Rg[p] @ tl + tg[p]
    return Rg, tg


def _collision_samples(prims):
    """Points inside each primitive with the radius of the ball around them that it contains.

    Capsules: 9 points along the axis.  Ellipsoids: the centre and 6 points
    half-way to the surface along the axes (inscribed-ball radii, approximate).
    Returns ``(P (N,3), r (N,), prim index (N,))``.
    """
    P, r, k = [], [], []
    ts = np.linspace(0.0, 1.0, 9)
    for i, q in enumerate(prims):
        if q.kind == "capsule":
            P.append(q.a + ts[:, None] * (q.b - q.a))
            r.append(q.ra + ts * (q.rb - q.ra))
        else:
            off = 0.5 * (q.rot * q.radii).T  # (3, 3) half semi-axes as rows
            P.append(np.vstack([q.a, q.a + off, q.a - off]))
            r.append(np.r_[0.9, np.full(6, 0.45)] * q.radii.min())
        k.append(np.full(len(P[-1]), i))
    return np.vstack(P), np.concatenate(r), np.concatenate(k)


def _clearance(prims, P: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``C[i, p]``: distance from sample ball ``i`` to primitive ``p`` (negative: overlapping); ``(N, p)``."""
    C = np.empty((len(P), len(prims)))
    for p, q in enumerate(prims):
        C[:, p] = _prim_distance(q, P)[0] - r
    return C


def _pose_transforms(sk: _Skeleton, cls: str, subject: int, pose: int, seed: int,
                     strength: float = POSE_STRENGTH):
    """Global rigid transforms ``(R (J,3,3), t (J,3))`` of every joint for one pose (see :func:`_pose_local`)."""
    return _globals(sk, _pose_local(sk, _rng(seed, cls, 2, subject, pose), strength))


def _pose_local(sk: _Skeleton, rng: np.random.Generator, strength: float = POSE_STRENGTH) -> np.ndarray:
    """Local joint rotations ``Rl (J, 3, 3)`` of one pose drawn from ``rng``.

    Joint ``j`` with parent ``p`` maps a rest point ``x`` of the parts it owns
    to ``G_p(P_j + R_j (x - P_j))``: ``R_j`` is drawn within the joint's limit
    (angles scaled by ``strength``) in rest coordinates and the parent's
    motion is applied after it.

    Joints are drawn in tree order, each checked against self-intersection:
    sample balls inside every primitive (:func:`_collision_samples`) that lie
    clearly outside another primitive at rest (``> 0.25`` x their radius) must
    stay outside it (``> 0.1`` x) once the joint has moved, for every pair
    where one side moves with the joint's subtree (its descendants at their
    rest angles, which their own draws check later).  A colliding draw is
    redrawn (up to 12 times, each try's angles shrunk a little more), then
    the joint keeps its rest angle.  Approximate: parts are checked at
    sample balls, not exactly, and only through primitives (the blend
    bulges are not modelled), so near-contacts can remain.
    """
    J = len(sk.parent)
    # every joint draws the same number of uniforms whatever happens, so one joint's retries or a
    # limit added elsewhere do not shift other joints' angles
    U = rng.uniform(size=(J, _POSE_TRIES, 2))
    children = [np.nonzero(sk.parent == j)[0] for j in range(J)]
    Rl = np.repeat(np.eye(3)[None], J, axis=0)
    if strength == 0.0:
        return Rl
    owner = np.array([q.owner for q in sk.prims])
    Ps, rs, ks = _collision_samples(sk.prims)
    checked = _clearance(sk.prims, Ps, rs) > _CLEAR_REST * rs[:, None]  # (N, p)
    checked &= owner[ks][:, None] != owner[None, :]
    # subtree membership per joint (parents listed before children)
    sub = np.eye(J, dtype=bool)
    for j in range(J - 1, 0, -1):
        if sk.parent[j] >= 0:
            sub[sk.parent[j]] |= sub[j]
    for j in range(J):
        if sk.limits[j][0] == "none" or not len(children[j]) or not sub[j][owner].any():
            continue
        in_s = sub[j][owner]  # (p,) primitives that move with j
        pairs = checked & (in_s[ks][:, None] != in_s[None, :])
        if not pairs.any():
            Rl[j] = _joint_rotation(sk, j, children, U[j, 0], strength)
            continue
        for k in range(_POSE_TRIES):
            Rl[j] = _joint_rotation(sk, j, children, U[j, k], strength * (1.0 - 0.5 * k / _POSE_TRIES))
            Rg, tg = _globals(sk, Rl)
            P = np.einsum("nab,nb->na", Rg[owner[ks]], Ps) + tg[owner[ks]]
            C = _clearance(_pose_prims(sk.prims, Rg, tg), P, rs)
            if not np.any(pairs & (C < _CLEAR_POSED * rs[:, None])):
                break
        else:
            Rl[j] = np.eye(3)
    return Rl


def _pose_prims(prims, Rg, tg):
    out = []
    for q in prims:
        R, t = Rg[q.owner], tg[q.owner]
        out.append(_Prim(q.kind, q.owner, R @ q.a + t, R @ q.b + t, q.ra, q.rb, q.radii, R @ q.rot))
    return out


_SUBJECT_TRIES = 6  # proportion draws per subject before giving up


def _rest_clear(sk: _Skeleton, ref: _Skeleton) -> bool:
    """Whether parts apart in the plan's reference body stay apart in ``sk`` (same plan) at rest."""
    owner = np.array([q.owner for q in ref.prims])
    P0, r0, k0 = _collision_samples(ref.prims)
    apart = (_clearance(ref.prims, P0, r0) > _CLEAR_REST * r0[:, None]) & (owner[k0][:, None] != owner[None, :])
    P, r, _ = _collision_samples(sk.prims)
    C = _clearance(sk.prims, P, r)
    return not np.any(apart & (C < _CLEAR_POSED * r[:, None]))


@lru_cache(maxsize=256)
def _subject(cls: str, subject: int, seed: int) -> _Skeleton:
    """The subject's skeleton: the first proportion draw whose parts apart in the plan stay apart.

    Apart means: clear at the collision samples (:func:`_rest_clear`) and a
    genus-0 rest surface (:func:`._rest_genus0`; the blend can fuse parts
    that the samples find clear).
    """
    ref = _reference(CLASS_PROFILES[cls].plan)
    for attempt in range(_SUBJECT_TRIES):
        sk = _subject_skeleton(cls, subject, seed, attempt)
        if _rest_clear(sk, ref) and _rest_genus0(sk.prims):
            return sk
    return sk  # every draw touches somewhere: the last one is kept (a near-contact at rest)


@lru_cache(maxsize=None)
def _reference(plan: str) -> _Skeleton:
    """The plan's reference body: its template at neutral proportions."""
    return _subject_skeleton(plan, 0, 0, neutral=True)
