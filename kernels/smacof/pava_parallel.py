"""Pool-adjacent violators in parallel on a Warp device: chunks, a merge tree, a scan expansion.

The isotonic (non-decreasing) weighted least-squares fit of group points
``(s_g, w_g)`` (mean ``s_g / w_g``, weight ``w_g > 0``), ``g = g_first .. G-1``,
as :func:`~.nonmetric_kernels.pava_kernel` computes it with one thread, but
with work spread over many:

1. ``_chunk_pava``: thread ``t`` runs the sequential PAVA on groups
   ``[g_first + t C, g_first + (t + 1) C)`` (``C`` = ``chunk``).  Its blocks
   (float64 sum and weight, first and one-past-last group) are written to
   the slots of its own groups, linked as a doubly linked list; a chunk is
   one *segment* ``(first slot, last slot)``.
2. ``_merge_level`` (``ceil(log2 T)`` launches for ``T`` chunks): at level
   ``l`` thread ``i`` joins segment ``k = 2^(l+1) i`` with segment
   ``k + 2^l``.  Both are solved, so only blocks next to the seam can
   violate: the right segment's first block absorbs the left segment's last
   blocks while their mean is not below its own, and its own successors
   while its mean is not below theirs, until neither holds.  Pooling
   adjacent violators in any order ends at the one isotonic solution
   (Barlow et al. 1972), so the result equals the sequential pass up to the
   float64 rounding of the sums.  Absorbed slots are marked dead.
3. Expansion without a search: each live block flags its first group,
   an inclusive scan numbers the blocks, each live block writes its scaled
   mean at its number, each group reads the value of its number.  The
   Stress-1 normalisation ``sum over pairs of dhat^2 = target_ss`` (0: no
   scaling) comes from a float64 atomic sum over the live blocks, so the
   scale can differ from the sequential pass in its last float64 bits.

Ties are pooled (a block absorbs a neighbour of equal mean), as in the
sequential kernel.  A merge touches only the blocks it absorbs, so the work
is the chunks' plus the absorptions; a data set whose fit is one long
decreasing run degrades to one thread absorbing it at the top level, still
exact.  Kernels return at once when ``state[0] >= 0`` (a converged run).
"""

from __future__ import annotations

from ..device import warp
from .nonmetric_kernels import _group_point
from .nonmetric_kernels import _group_range as _range

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["ParallelPava"]


@wp.func
def _not_below(sa: wp.float64, wa: wp.float64, sb: wp.float64, wb: wp.float64):
    # mean a >= mean b (weights > 0): a and b violate when a precedes b
    return sa * wb >= sb * wa


@wp.kernel
def _chunk_pava(gsum: wp.array(dtype=wp.float32), gw: wp.array(dtype=wp.float32), weighted: int,
                starts: wp.array(dtype=wp.int32), grouped: int, g_first: int, G: int, chunk: int,
                state: wp.array(dtype=wp.int32),
                bsum: wp.array(dtype=wp.float64), bw: wp.array(dtype=wp.float64),
                bfirst: wp.array(dtype=wp.int32), bend: wp.array(dtype=wp.int32),
                prev: wp.array(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32),
                seg_first: wp.array(dtype=wp.int32), seg_last: wp.array(dtype=wp.int32)):
    t = wp.tid()
    if state[0] >= 0:
        return
    a = g_first + t * chunk
    b = wp.min(a + chunk, G)
    top = a - 1  # slots a .. top hold the chunk's finished blocks
    for g in range(a, b):
        s, w = _group_point(gsum, gw, weighted, starts, grouped, g)
        first = g
        # pool back while the block below is not below the new one (no short-circuit `and` in
        # kernels: the index is tested before the slot is read)
        while top >= a:
            if not _not_below(bsum[top], bw[top], s, w):
                break
            s += bsum[top]
            w += bw[top]
            first = bfirst[top]
            top -= 1
        top += 1
        bsum[top] = s
        bw[top] = w
        bfirst[top] = first
        bend[top] = g + 1
    for p in range(a, b):
        live = int(p <= top)
        alive[p] = live
        prev[p] = wp.where(p > a and live != 0, p - 1, -1)
        nxt[p] = wp.where(p < top, p + 1, -1)
    seg_first[t] = a
    seg_last[t] = top


@wp.kernel
def _merge_level(half: int, n_seg: int, state: wp.array(dtype=wp.int32),
                 bsum: wp.array(dtype=wp.float64), bw: wp.array(dtype=wp.float64),
                 bfirst: wp.array(dtype=wp.int32), bend: wp.array(dtype=wp.int32),
                 prev: wp.array(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32),
                 seg_first: wp.array(dtype=wp.int32), seg_last: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if state[0] >= 0:
        return
    k = 2 * half * i
    r = k + half
    if r >= n_seg:
        return
    l_first = seg_first[k]
    l_last = seg_last[k]
    cur = seg_first[r]
    r_last = seg_last[r]
    cs = bsum[cur]
    cw = bw[cur]
    changed = int(1)
    while changed != 0:
        changed = int(0)
        # the left segment's last blocks into cur
        while l_last >= 0:
            if not _not_below(bsum[l_last], bw[l_last], cs, cw):
                break
            cs += bsum[l_last]
            cw += bw[l_last]
            bfirst[cur] = bfirst[l_last]
            alive[l_last] = 0
            if l_last == l_first:
                l_last = int(-1)
            else:
                l_last = prev[l_last]
            changed = int(1)
        # cur's successors into cur
        while cur != r_last:
            q = nxt[cur]
            if not _not_below(cs, cw, bsum[q], bw[q]):
                break
            cs += bsum[q]
            cw += bw[q]
            bend[cur] = bend[q]
            alive[q] = 0
            if q == r_last:
                r_last = cur
            nq = nxt[q]
            nxt[cur] = nq
            if nq >= 0:
                prev[nq] = cur
            changed = int(1)
    bsum[cur] = cs
    bw[cur] = cw
    if l_last >= 0:
        nxt[l_last] = cur
        prev[cur] = l_last
        seg_first[k] = l_first
    else:
        prev[cur] = -1
        seg_first[k] = cur
    seg_last[k] = r_last


@wp.kernel
def _mark_starts(g_first: int, state: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32),
                 bsum: wp.array(dtype=wp.float64), bw: wp.array(dtype=wp.float64),
                 bfirst: wp.array(dtype=wp.int32), bend: wp.array(dtype=wp.int32),
                 starts: wp.array(dtype=wp.int32), grouped: int,
                 flag: wp.array(dtype=wp.int32), ss: wp.array(dtype=wp.float64)):
    p = g_first + wp.tid()
    if state[0] >= 0 or alive[p] == 0:
        return
    f = bfirst[p]
    flag[f] = 1
    v = bsum[p] / bw[p]
    lo, _h = _range(starts, grouped, f)
    _l, hi = _range(starts, grouped, bend[p] - 1)
    wp.atomic_add(ss, 0, wp.float64(hi - lo) * v * v)


@wp.kernel
def _block_values(g_first: int, target_ss: float, state: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32),
                  bsum: wp.array(dtype=wp.float64), bw: wp.array(dtype=wp.float64),
                  bfirst: wp.array(dtype=wp.int32), rank: wp.array(dtype=wp.int32), ss: wp.array(dtype=wp.float64),
                  val: wp.array(dtype=wp.float32)):
    p = g_first + wp.tid()
    if state[0] >= 0 or alive[p] == 0:
        return
    scale = wp.float64(1.0)
    if target_ss > 0.0 and ss[0] > wp.float64(0.0):
        scale = wp.sqrt(wp.float64(target_ss) / ss[0])
    val[rank[bfirst[p]] - 1] = wp.float32(scale * bsum[p] / bw[p])


@wp.kernel
def _expand(g_first: int, state: wp.array(dtype=wp.int32), rank: wp.array(dtype=wp.int32),
            val: wp.array(dtype=wp.float32), gfit: wp.array(dtype=wp.float32)):
    g = g_first + wp.tid()
    if state[0] >= 0:
        return
    gfit[g] = val[rank[g] - 1]


class ParallelPava:
    """Scratch and launches of the parallel PAVA for ``G`` groups on one Warp device.

    Parameters
    ----------
    G : int
        Number of groups (``>= 1``).
    g_first : int
        Groups below it are left out (their ``gfit`` is not written).
    device : str
        A Warp device name.
    chunk : int
        Groups a thread of the first pass solves sequentially (``>= 1``).

    The scratch is 48 bytes a group (float64 block sums and weights; int32
    block bounds, links, live flags, start flags, ranks; float32 values),
    allocated once here and reused by every :meth:`run`.
    """

    def __init__(self, G: int, g_first: int, device: str, chunk: int = 256):
        if int(chunk) < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        if not 0 <= int(g_first) < int(G):
            raise ValueError(f"need 0 <= g_first < G, got g_first={g_first}, G={G}")
        self.G, self.g_first, self.d, self.chunk = int(G), int(g_first), device, int(chunk)
        m = self.G - self.g_first
        self.T = (m + self.chunk - 1) // self.chunk
        def f64(k):
            return wp.zeros(k, dtype=wp.float64, device=device)

        def i32(k):
            return wp.zeros(k, dtype=wp.int32, device=device)

        self.bsum, self.bw = f64(self.G), f64(self.G)
        self.bfirst, self.bend, self.prev, self.nxt, self.alive = (i32(self.G) for _ in range(5))
        self.seg_first, self.seg_last = i32(self.T), i32(self.T)
        self.flag, self.rank = i32(self.G), i32(self.G)
        self.ss = f64(1)
        self.val = wp.zeros(self.G, dtype=wp.float32, device=device)
        self.levels = []
        half = 1
        while half < self.T:
            self.levels.append(half)
            half *= 2

    def run(self, gsum, gw, weighted: int, starts, grouped: int, target_ss: float, state, gfit) -> None:
        """Fit the groups' points into ``gfit`` (float32, normalised to ``target_ss`` over the pairs; 0: no scaling)."""
        d, m, g0 = self.d, self.G - self.g_first, self.g_first
        blocks = [self.bsum, self.bw, self.bfirst, self.bend, self.prev, self.nxt, self.alive,
                  self.seg_first, self.seg_last]
        wp.launch(_chunk_pava, dim=self.T, device=d,
                  inputs=[gsum, gw, int(weighted), starts, int(grouped), g0, self.G, self.chunk, state] + blocks)
        for half in self.levels:
            n_pairs = (self.T + 2 * half - 1) // (2 * half)
            wp.launch(_merge_level, dim=n_pairs, device=d, inputs=[half, self.T, state] + blocks)
        self.flag.zero_()
        self.ss.zero_()
        wp.launch(_mark_starts, dim=m, device=d,
                  inputs=[g0, state, self.alive, self.bsum, self.bw, self.bfirst, self.bend, starts, int(grouped),
                          self.flag, self.ss])
        wp.utils.array_scan(self.flag, self.rank, inclusive=True)
        wp.launch(_block_values, dim=m, device=d,
                  inputs=[g0, float(target_ss), state, self.alive, self.bsum, self.bw, self.bfirst, self.rank,
                          self.ss, self.val])
        wp.launch(_expand, dim=m, device=d, inputs=[g0, state, self.rank, self.val, gfit])

