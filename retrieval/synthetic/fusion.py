"""Topological noise: a bridge capsule fusing a limb end to a distant part of the posed body."""

from __future__ import annotations

import numpy as np

from .surface import _prim_bounds, _union
from .templates import _Prim


def _bridge(sk, posed: list, rest: list) -> _Prim | None:
    """The bridge capsule that fuses the closest distal limb part to a distant part (see module doc)."""
    ts = np.linspace(0.0, 1.0, 17)

    def samples(q):
        if q.kind == "capsule":
            return q.a + ts[:, None] * (q.b - q.a), q.ra + ts * (q.rb - q.ra)
        return q.a[None, :], np.array([q.radii.min()])

    cand = []
    for i, qi in enumerate(posed):
        if qi.kind != "capsule":
            continue
        # a limb end: a bone ending in a leaf joint, or an attached appendage (fin, ear,
        # feather, beak) whose end is no joint at all
        end = np.nonzero(np.all(np.isclose(sk.pos, rest[i].b), axis=1))[0]
        if len(end) and not sk.leaf[end].any():
            continue
        Pi, ri = samples(qi)
        Pri, _ = samples(rest[i])
        for j, qj in enumerate(posed):
            if j == i or sk.depth_from[qi.owner].get(qj.owner, 99) < 3:
                continue
            Pj, rj = samples(qj)
            Prj, _ = samples(rest[j])
            gap_rest = np.linalg.norm(Pri[:, None] - Prj[None], axis=2) - ri[:, None] - rj[None]
            if gap_rest.min() < 0.5 * (ri.min() + rj.min()):
                continue  # already touching at rest: fusing them changes nothing
            gap = np.linalg.norm(Pi[:, None] - Pj[None], axis=2) - ri[:, None] - rj[None]
            a, b = np.unravel_index(np.argmin(gap), gap.shape)
            cand.append((float(gap[a, b]), i, j, a, b))
    span = np.max([_prim_bounds(q)[1] for q in posed], 0) - np.min([_prim_bounds(q)[0] for q in posed], 0)
    for _, i, j, a, b in sorted(cand):
        Pi, ri = samples(posed[i])
        Pj, rj = samples(posed[j])
        r = 0.7 * min(ri[a], rj[b])
        # the bridge must cross open air, else it lies inside the body and fuses nothing
        mid = Pi[a] + np.linspace(0.25, 0.75, 5)[:, None] * (Pj[b] - Pi[a])
        if _union(posed, mid, float(span.max()))[0].min() > r:
            return _Prim("capsule", posed[i].owner, Pi[a], Pj[b], r, r, np.ones(3), np.eye(3))
    return None