"""``march``: one thread per source row runs a label-correcting, heap-ordered march.

Dijkstra order with re-insertion when a value later improves (the
point-source update of :mod:`.update` is not strictly causal): the
work-efficient schedule for the single-threaded Warp CPU backend and for
OpenCL (PoCL spreads the rows over the cores; on the Warp CPU the launcher
splits the rows over a few Python threads, since Warp releases the GIL during
a CPU launch). Scratch: an indexed binary heap per row. Every corner of a
popped vertex is re-evaluated, popped neighbours too: a vertex first reached
by an edge update is corrected by the triangle update of a later pop, which
keeps flat regions exact. A value is replaced only when it drops by more than
``rtol`` relative. Warp and OpenCL (``kernels/cl/geodesic.cl``, kernel
``march``) run the same operations in the same order and agree to float32
rounding.
"""

from __future__ import annotations

import numpy as np

from ..device import opencl_program, warp
from .update import BIG_W, corner_at, heap_place, heap_sift_down, heap_sift_up

__all__ = ["march_kernel", "MarchRunner"]

wp = warp()


@wp.kernel
def march_kernel(
    src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
    cv: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
    lb: wp.array(dtype=float),
    rel_ptr: wp.array(dtype=wp.int32), rel_k: wp.array(dtype=wp.int32),
    tri: int, rtol: float,
    D: wp.array2d(dtype=float), heap: wp.array2d(dtype=wp.int32), pos: wp.array2d(dtype=wp.int32),
    npop: wp.array(dtype=wp.int32),
):
    r = wp.tid()
    n = D.shape[1]
    for v in range(n):
        D[r, v] = BIG_W
        pos[r, v] = -1
    size = int(0)
    for s in range(src_ptr[r], src_ptr[r + 1]):
        v = src_idx[s]
        if pos[r, v] < 0:
            D[r, v] = 0.0
            heap_place(heap, pos, r, size, v)
            heap_sift_up(D, heap, pos, r, size)
            size += 1
    pops = int(0)
    while size > 0:
        u = heap[r, 0]
        pos[r, u] = -1
        size -= 1
        pops += 1
        if size > 0:
            heap[r, 0] = heap[r, size]
            heap_sift_down(D, heap, pos, r, size)
        # every corner of u is re-evaluated, popped neighbours too: a vertex first reached by
        # an edge update is corrected by the triangle update of a later pop (this keeps flat
        # regions exact; skipping popped vertices costs 1e-4 relative there)
        for e in range(rel_ptr[u], rel_ptr[u + 1]):
            k = rel_k[e]
            w = cv[k]
            old = D[r, w]
            val = corner_at(D, r, k, cab, geo, lb, tri)
            if val < old - rtol * old:
                D[r, w] = val
                i = pos[r, w]
                if i < 0:
                    # first reach, or a later improvement of a popped vertex (label correcting)
                    i = size
                    heap[r, i] = w
                    size += 1
                heap_sift_up(D, heap, pos, r, i)
    # pops / n - 1 = re-insertions per vertex: the price of the non-causal update
    npop[r] = pops


class MarchRunner:
    """The ``march`` runs of :class:`~canonforms.kernels.geodesic.Propagator` (Warp and OpenCL)."""

    def _run_march(self, sp, si, tri):
        t, d = self._wtopo, self.dev.name
        batch, n = sp.shape[0] - 1, self.topo.n
        D = wp.empty((batch, n), dtype=wp.float32, device=d)
        heap = wp.empty((batch, n), dtype=wp.int32, device=d)
        pos = wp.empty((batch, n), dtype=wp.int32, device=d)
        npop = wp.empty(batch, dtype=wp.int32, device=d)
        self._npop = npop
        sid = wp.array(si, dtype=wp.int32, device=d)

        def launch(a, b):
            # rows a..b-1: views of the batch arrays, the source CSR re-based to row a
            wp.launch(march_kernel, dim=b - a, device=d, inputs=[
                wp.array(sp[a:b + 1], dtype=wp.int32, device=d), sid,
                t.cv, t.cab, t.geo, t.lb, t.rel_ptr, t.rel_k,
                int(tri), self.rtol, D[a:b], heap[a:b], pos[a:b], npop[a:b]])

        nthr = min(self.threads, batch) if self.dev.is_cpu else 1
        if nthr <= 1:
            launch(0, batch)
            return D
        # Warp runs a CPU launch on one thread but releases the GIL while it runs: launches on
        # disjoint row ranges from a few Python threads use the other cores
        from concurrent.futures import ThreadPoolExecutor

        cuts = np.linspace(0, batch, nthr + 1).astype(int)
        with ThreadPoolExecutor(nthr) as ex:
            list(ex.map(lambda i: launch(cuts[i], cuts[i + 1]), range(nthr)))
        return D

    def _run_cl(self, sp, si, tri):
        import pyopencl as cl

        t = self._cltopo
        batch, n = sp.shape[0] - 1, self.topo.n
        if self._cl_march is None:
            self._cl_march = cl.Kernel(opencl_program(self.dev.index, "geodesic.cl"), "march")
        mf = cl.mem_flags
        spb = cl.Buffer(t.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=sp)
        sib = cl.Buffer(t.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=si) if si.size else \
            cl.Buffer(t.ctx, mf.READ_ONLY, 4)
        D = np.empty((batch, n), dtype=np.float32)
        Db = cl.Buffer(t.ctx, mf.READ_WRITE, max(D.nbytes, 4))
        heap = cl.Buffer(t.ctx, mf.READ_WRITE, max(batch * n * 4, 4))
        pos = cl.Buffer(t.ctx, mf.READ_WRITE, max(batch * n * 4, 4))
        npop = np.empty(batch, dtype=np.int32)
        npb = cl.Buffer(t.ctx, mf.READ_WRITE, max(batch * 4, 4))
        self._cl_march(t.queue, (batch,), None, spb, sib, t.cv, t.cab, t.geo, t.lb, t.rel_ptr,
                       t.rel_k, np.int32(n), np.int32(int(tri)), np.float32(self.rtol), Db, heap, pos, npb)
        cl.enqueue_copy(t.queue, D, Db)
        cl.enqueue_copy(t.queue, npop, npb)
        self._npop = npop
        t.queue.finish()
        return D
