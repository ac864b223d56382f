"""The one local update of the geodesic kernels (Warp ``@wp.func``), shared by every schedule.

For a corner ``(v, a, b)`` laid in the plane as ``a = (0, 0)``, ``b = (c, 0)``,
``v = (x, y)`` with ``y > 0`` (see :mod:`.topology`), the update of ``v``
from the distances ``da``, ``db`` is a *point-source* (circular wavefront)
update: the virtual source ``s`` is the point below the edge at distance
``da`` from ``a`` and ``db`` from ``b`` (two circles intersected), and
``d(v) = |v - s|`` when the segment ``s -> v`` crosses the edge ``[a, b]``;
otherwise the triangle gives nothing and the two edge updates ``da + |va|``,
``db + |vb|`` (always evaluated) carry the front through the vertex.

This is the update of Novotni & Klein, "Computing geodesic distances on
triangular meshes" (WSCG 2002), with the source re-derived in each
triangle's unfolding from the two distances instead of being stored. Unlike
the planar-wavefront update of Kimmel & Sethian, "Computing geodesic paths
on manifolds" (PNAS 1998), it is exact whenever ``da`` and ``db`` are exact
distances from one point in a flat (developable) region, so no special
source initialisation is needed, and obtuse triangles need no splitting: a
ray that misses the opposite edge falls back to the edge updates, and the
neighbouring triangle whose edge it does cross gives the value. On curved
regions the two distances come from slightly different virtual sources;
that error is what the tests bound and the benchmark reports.

``tri = 0`` keeps only the edge updates: the result is then the edge-graph
(Dijkstra) metric. All values are float32; ``BIG = 1e30`` means "not reached".
The OpenCL twin (``kernels/cl/geodesic.cl``) computes the same operations in
the same order.
"""

from __future__ import annotations

from ..device import warp

__all__ = ["BIG", "TICKS_PER_SWEEP", "corner_value", "corner_at", "heap_less", "heap_place", "heap_sift_up",
           "heap_sift_down"]

wp = warp()

#: "not reached"; launchers turn it into ``inf``
BIG = 1.0e30
#: dirty ticks a sweep owns in ``lanes`` (tick = sweep * TICKS_PER_SWEEP + pass): bounds ``inner``
TICKS_PER_SWEEP = 64
BIG_W = wp.constant(BIG)
HALF_BIG_W = wp.constant(0.5 * BIG)
QUARTER_BIG_W = wp.constant(0.25 * BIG)
TICKS_W = wp.constant(TICKS_PER_SWEEP)


@wp.func
def corner_value(da: float, db: float, g: wp.vec4, lb: float, tri: int) -> float:
    """Best value corner ``(v, a, b)`` offers ``v``: two edge updates and the point-source update.

    ``g = (c, x, y, |va|)``, ``lb = |vb|`` (the packed corner).
    """
    c = g[0]
    x = g[1]
    y = g[2]
    best = wp.min(da + g[3], db + lb)
    if tri != 0 and c > 0.0 and da < HALF_BIG_W and db < HALF_BIG_W:
        # source abscissa, written as a product so that da ~ db >> c keeps its digits
        sx = 0.5 * c + (da - db) * (da + db) / (2.0 * c)
        h2 = (da - sx) * (da + sx)
        if h2 >= 0.0:
            sy = -wp.sqrt(h2)
            # the segment s -> v meets the edge's line at xc = sx + t (x - sx), t = -sy / (y - sy)
            # in (0, 1] (y > 0 >= sy); 0 <= xc <= c is tested multiplied by y - sy > 0, where
            # xc (y - sy) = sx y - sy x: no division
            xn = sx * y - sy * x
            if xn >= 0.0 and xn <= c * (y - sy):
                dx = x - sx
                dy = y - sy
                best = wp.min(best, wp.sqrt(dx * dx + dy * dy))
    return best


@wp.func
def corner_at(D: wp.array2d(dtype=float), r: int, q: int, cab: wp.array(dtype=wp.vec2i),
              geo: wp.array(dtype=wp.vec4), lb: wp.array(dtype=float), tri: int) -> float:
    """:func:`corner_value` of packed corner ``q`` for row ``r`` of ``D`` (``[row, vertex]``)."""
    ab = cab[q]
    return corner_value(D[r, ab[0]], D[r, ab[1]], geo[q], lb[q], tri)


@wp.func
def heap_less(D: wp.array2d(dtype=float), r: int, u: int, w: int) -> bool:
    # ties broken by vertex id so that Warp and OpenCL pop in the same order
    du = D[r, u]
    dw = D[r, w]
    return du < dw or (du == dw and u < w)


@wp.func
def heap_place(heap: wp.array2d(dtype=wp.int32), pos: wp.array2d(dtype=wp.int32), r: int, i: int, v: int):
    # vertex v at slot i of row r's heap, and its position recorded
    heap[r, i] = v
    pos[r, v] = i


@wp.func
def heap_sift_up(D: wp.array2d(dtype=float), heap: wp.array2d(dtype=wp.int32),
                 pos: wp.array2d(dtype=wp.int32), r: int, i0: int):
    i = i0
    v = heap[r, i]
    while i > 0:
        p = (i - 1) // 2
        q = heap[r, p]
        if heap_less(D, r, v, q):
            heap_place(heap, pos, r, i, q)
            i = p
        else:
            break
    heap_place(heap, pos, r, i, v)


@wp.func
def heap_sift_down(D: wp.array2d(dtype=float), heap: wp.array2d(dtype=wp.int32),
                   pos: wp.array2d(dtype=wp.int32), r: int, size: int):
    i = int(0)
    v = heap[r, 0]
    while True:
        ch = 2 * i + 1
        if ch >= size:
            break
        if ch + 1 < size:
            if heap_less(D, r, heap[r, ch + 1], heap[r, ch]):
                ch = ch + 1
        q = heap[r, ch]
        if heap_less(D, r, q, v):
            heap_place(heap, pos, r, i, q)
            i = ch
        else:
            break
    heap_place(heap, pos, r, i, v)
