"""``sweep`` and ``lanes``: the block fast iterative method for the GPU.

Both follow Fu, Kirby & Whitaker, "A fast iterative method for solving the
eikonal equation on triangulated surfaces" (SIAM J. Sci. Comput., 2011) and
its block form (Fu, Kirby & Whitaker, 2013): vertices in Morton order are cut
into blocks of :data:`~.topology.BLOCK_VERTICES`; each sweep builds a work list
of the (row, block) pairs next to a block that changed in the previous sweep,
and persistent threads update only those, so converged regions cost nothing.
Inside a visited block only cells one of whose inputs changed since they were
last looked at are recomputed (dirty ticks written by the neighbour that
changed). A value is committed only below a threshold that grows by
``delta_edges`` mean edge lengths per sweep -- the buckets of Meyer &
Sanders, "Delta-stepping: a parallelizable shortest path algorithm" (J.
Algorithms, 2003) -- so fronts advance in distance order instead of along hop
counts; a block holding values above the threshold stays on the work list.
The host reads the work-list length only every ``check_every`` sweeps; on
CUDA the sweeps between two reads are one captured graph.

``sweep``
    one thread a vertex, layout ``(row, vertex)``; ``inner`` in-place
    iterations per visited block.
``lanes``
    layout ``(vertex, row)``: a CUDA warp's 32 lanes are 32 source rows (a
    *group*, consecutive in Morton order, so their fronts are close) walking
    the vertices of one block together; every topology read is a broadcast,
    every distance read ``D[a, r0:r0 + 32]`` one coalesced line. Inside a
    visited block each lane runs Gauss-Seidel passes in Morton order,
    alternating direction, until a pass without a change (capped at
    ``inner``; dirty ticks = sweep x :data:`~.update.TICKS_PER_SWEEP` + pass).
    The work list is per (group, block).

Both reach the fixed point of ``march`` up to ``rtol``-sized differences in
the order of relaxation. On a GPU they are not bit-reproducible: the blocks of
one sweep race on their halos (monotone updates, so the fixed point is the
same), and values differ by ``rtol``-sized steps between runs and batch
compositions. Every writer of a stamp stores the same sweep number, so those
races are benign.
"""

from __future__ import annotations

import types

import numpy as np

from ..device import warp
from ..variants import for_device
from .topology import BLOCK_VERTICES
from .update import BIG, QUARTER_BIG_W, TICKS_PER_SWEEP, TICKS_W, corner_at

__all__ = ["LANE_ROWS", "SweepRunner", "sweep_update_kernel", "lanes_update_kernel"]

wp = warp()

#: source rows per work item of ``lanes``: one CUDA warp, one lane a row
LANE_ROWS = 32


@wp.kernel
def sweep_seed_kernel(src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
                      block: int, D: wp.array2d(dtype=float), stamp: wp.array2d(dtype=wp.int32)):
    r = wp.tid()
    for s in range(src_ptr[r], src_ptr[r + 1]):
        v = src_idx[s]
        D[r, v] = 0.0
        stamp[r, v // block] = 1


@wp.func
def block_active(k: int, r: int, b: int, stamp: wp.array2d(dtype=wp.int32),
                 pend: wp.array2d(dtype=wp.int32), bptr: wp.array(dtype=wp.int32),
                 badj: wp.array(dtype=wp.int32)) -> int:
    # active: a neighbouring block (or itself) changed in the last sweep, or it has values
    # waiting for the threshold
    if pend[r, b] >= k - 1:
        return 1
    for e in range(bptr[b], bptr[b + 1]):
        if stamp[r, badj[e]] >= k - 1:
            return 1
    return 0


@wp.kernel
def sweep_worklist_kernel(kbuf: wp.array(dtype=wp.int32), chunk: int, stamp: wp.array2d(dtype=wp.int32),
                          pend: wp.array2d(dtype=wp.int32),
                          bptr: wp.array(dtype=wp.int32), badj: wp.array(dtype=wp.int32),
                          count: wp.array(dtype=wp.int32), items: wp.array(dtype=wp.int32)):
    # one thread per (row, chunk of blocks): one atomic per chunk, not per block
    r, ch = wp.tid()
    k = kbuf[0]
    nblk = stamp.shape[1]
    b0 = ch * chunk
    b1 = wp.min(b0 + chunk, nblk)
    m = int(0)
    for b in range(b0, b1):
        m += block_active(k, r, b, stamp, pend, bptr, badj)
    if m > 0:
        base = wp.atomic_add(count, k, m)
        for b in range(b0, b1):
            if block_active(k, r, b, stamp, pend, bptr, badj) != 0:
                items[base] = r * nblk + b
                base += 1


@wp.func
def sweep_threshold(delta: float, k: int) -> float:
    # Delta-stepping: values up to this distance may be committed in sweep k
    return wp.min(delta * float(k - 1), QUARTER_BIG_W)


@wp.kernel
def sweep_advance_kernel(kbuf: wp.array(dtype=wp.int32)):
    # the sweep number lives on the device, so a sequence of sweeps is one replayable CUDA graph
    kbuf[0] = kbuf[0] + 1


@wp.kernel
def sweep_update_kernel(
    kbuf: wp.array(dtype=wp.int32), inner: int, block: int, nthreads: int, delta: float,
    count: wp.array(dtype=wp.int32), items: wp.array(dtype=wp.int32),
    ptr: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
    lb: wp.array(dtype=float),
    relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32),
    tri: int, rtol: float,
    D: wp.array2d(dtype=float), stamp: wp.array2d(dtype=wp.int32), pend: wp.array2d(dtype=wp.int32),
    dirty: wp.array2d(dtype=wp.int32),
):
    t = wp.tid()
    k = kbuf[0]
    thresh = sweep_threshold(delta, k)
    n = D.shape[1]
    nblk = stamp.shape[1]
    total = count[k] * block
    j = t
    while j < total:
        item = items[j / block]
        r = item / nblk
        b = item - r * nblk
        v = b * block + j % block
        # a cell is recomputed only if an input changed in this or the previous sweep (or it
        # waits for the threshold): most cells of an active block are skipped.  The stamp is
        # re-read every inner iteration, so a change propagates inside the block within the
        # sweep; stamps are sweep numbers, not iteration numbers, so a write not yet visible
        # inside this launch is still seen by the next one.
        if v < n:
            changed = int(0)
            waiting = int(0)
            for it in range(inner):
                if dirty[r, v] >= k - 1:
                    old = D[r, v]
                    best = old
                    for q in range(ptr[v], ptr[v + 1]):
                        best = wp.min(best, corner_at(D, r, q, cab, geo, lb, tri))
                    if best < old - rtol * old:
                        if best < thresh:
                            D[r, v] = best
                            changed = 1
                            # every cell that reads v (its distinct neighbours) must look again
                            for e in range(relv_ptr[v], relv_ptr[v + 1]):
                                dirty[r, relv[e]] = k
                        else:
                            # Delta-stepping: a value beyond this sweep's threshold waits, so
                            # that fronts advance in distance order instead of along hop counts
                            waiting = 1
            # every writer stores the same k: the races are benign
            if changed != 0:
                stamp[r, b] = k
            if waiting != 0:
                pend[r, b] = k
                dirty[r, v] = k
        j += nthreads

@wp.func
def relax_cell(D: wp.array2d(dtype=float), dirty: wp.array2d(dtype=wp.int32), r: int, v: int, need: int,
               tick0: int, tick: int, thresh: float, rtol: float, tri: int,
               ptr: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
               lb: wp.array(dtype=float), relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32)):
    """One Gauss-Seidel visit of cell ``(r, v)`` in the ``lanes`` schedule:
    ``(moved, waiting, corner evaluations)``.

    ``D`` and ``dirty`` are indexed ``[row, vertex]``; ``lanes`` passes transposed views of its
    ``(vertex, row)`` arrays (same strides, so the same addresses as indexing them directly).
    The cell is looked at only if an input changed at tick ``need`` or later; a value that drops
    by more than ``rtol`` is committed below ``thresh`` (its distinct neighbours marked with
    ``tick``), else it waits for a later threshold (marked ``tick0``, the start of this pass).
    """
    res = wp.vec3i(0, 0, 0)
    if dirty[r, v] >= need:
        old = D[r, v]
        best = old
        q0 = ptr[v]
        q1 = ptr[v + 1]
        res[2] = q1 - q0
        for q in range(q0, q1):
            best = wp.min(best, corner_at(D, r, q, cab, geo, lb, tri))
        if best < old - rtol * old:
            if best < thresh:
                D[r, v] = best
                res[0] = 1
                # one write per distinct neighbour (a corner list holds each twice)
                for e in range(relv_ptr[v], relv_ptr[v + 1]):
                    dirty[r, relv[e]] = tick
            else:
                # Delta-stepping: beyond this pass's threshold, wait for the next
                res[1] = 1
                if dirty[r, v] < tick0:
                    dirty[r, v] = tick0
    return res


# ---------------------------------------------------------------------------- lanes schedule
# Transposed layout D[v, r] (vertex, source row): a CUDA warp's 32 lanes are 32 source rows of
# one group and walk the same vertex of the same block together, so every topology read is one
# broadcast, every distance read D[ca, r0:r0+32] one coalesced 128-byte line, and all lanes run
# the same corner loop (no divergence from differing valences).

@wp.kernel
def lanes_seed_kernel(src_ptr: wp.array(dtype=wp.int32), src_idx: wp.array(dtype=wp.int32),
                      block: int, lanes: int, D: wp.array2d(dtype=float),
                      stamp: wp.array2d(dtype=wp.int32)):
    r = wp.tid()
    for s in range(src_ptr[r], src_ptr[r + 1]):
        v = src_idx[s]
        D[v, r] = 0.0
        stamp[r / lanes, v / block] = 1


@wp.kernel
def lanes_update_kernel(
    kbuf: wp.array(dtype=wp.int32), inner: int, block: int, lanes: int, nwarps: int, batch: int, delta: float,
    count: wp.array(dtype=wp.int32), items: wp.array(dtype=wp.int32),
    ptr: wp.array(dtype=wp.int32), cab: wp.array(dtype=wp.vec2i), geo: wp.array(dtype=wp.vec4),
    lb: wp.array(dtype=float),
    relv_ptr: wp.array(dtype=wp.int32), relv: wp.array(dtype=wp.int32),
    tri: int, rtol: float,
    D: wp.array2d(dtype=float), stamp: wp.array2d(dtype=wp.int32), pend: wp.array2d(dtype=wp.int32),
    dirty: wp.array2d(dtype=wp.int32), evals: wp.array(dtype=wp.int32),
):
    # D and dirty: transposed views [row, vertex] of the (vertex, row) arrays (see relax_cell);
    # every topology read in relax_cell is a broadcast (all lanes at the same vertex)
    # one warp (``lanes`` consecutive threads) per work item (group g, block b); lane = row
    t = wp.tid()
    k = kbuf[0]
    thresh = sweep_threshold(delta, k)
    lane = t % lanes
    w = t / lanes
    n = D.shape[1]
    nblk = stamp.shape[1]
    total = count[k]
    # dirty ticks: sweep * TICKS_PER_SWEEP + pass.  Pass 0 looks at every cell an input of which changed
    # since the start of the previous sweep; pass p > 0 only at cells changed during pass p - 1
    # or later (so a converged cell is not recomputed every pass); a lane stops at its first
    # pass without a change (local convergence, Fu-Kirby-Whitaker's block iteration)
    tick0 = k * TICKS_W
    ev = int(0)
    j = w
    while j < total:
        item = items[j]
        g = item / nblk
        b = item - g * nblk
        r = g * lanes + lane
        v0 = b * block
        v1 = wp.min(v0 + block, n)
        changed = int(0)
        waiting = int(0)
        if r < batch:
            it = int(0)
            while it < inner:
                need = (k - 1) * TICKS_W
                if it > 0:
                    need = tick0 + it - 1
                moved = int(0)
                for s in range(v1 - v0):
                    # Gauss-Seidel in Morton order, alternating direction: a front crosses the
                    # block in one or two passes instead of one vertex ring per pass
                    v = v0 + s
                    if it % 2 == 1:
                        v = v1 - 1 - s
                    c = relax_cell(D, dirty, r, v, need, tick0, tick0 + it, thresh, rtol, tri, ptr, cab, geo, lb,
                                   relv_ptr, relv)
                    moved = wp.max(moved, c[0])
                    waiting = wp.max(waiting, c[1])
                    ev += c[2]
                if moved == 0:
                    break
                changed = 1
                it += 1
        # every writer stores the same k: the races are benign
        if changed != 0:
            stamp[g, b] = k
        if waiting != 0:
            pend[g, b] = k
        j += nwarps
    evals[t] = evals[t] + ev


class SweepRunner:
    """The ``sweep`` and ``lanes`` runs of :class:`~canonforms.kernels.geodesic.Propagator`."""

    def _persistent_threads(self, work: int) -> int:
        """Threads of a persistent launch: enough to fill the GPU once, at most one per work unit."""
        if self.dev.is_cpu:
            return BLOCK_VERTICES * 16
        sm = int(getattr(wp.get_device(self.dev.name), "sm_count", 0) or 132)
        nthreads = min(work, sm * 2048)
        return max(BLOCK_VERTICES, nthreads // BLOCK_VERTICES * BLOCK_VERTICES)

    def _workspace(self, key, cells, make):
        """Device scratch of a sweep-schedule batch shape, with its recorded launches.

        Batches of at most ``self.tuning.workspace_cells`` cells keep theirs (the last shape only) for the
        next run of the same shape: farthest-point sampling and other single-row queries then
        reuse the arrays and the captured CUDA graph instead of allocating and capturing
        again.  Returns ``(ws, reused)``."""
        if cells <= self.tuning.workspace_cells and self._ws is not None and self._ws.key == key:
            return self._ws, True
        ws = make()
        ws.key, ws.graph = key, None
        self._ws = ws if cells <= self.tuning.workspace_cells else None
        return ws, False

    def _converge(self, ws, max_sweeps):
        """Host loop of the sweep schedules.

        ``ws.launches`` are the recorded launches of one sweep (work list, update, advance of
        the sweep number): the sweep number lives on the device (``ws.kbuf``), so the
        ``check_every`` sweeps between two host checks are the same launches every time.  On
        CUDA they are captured once as a CUDA graph and replayed (``GeodesicTuning.graph_sweeps``): one graph
        launch instead of 3 x ``check_every`` kernel launches, whose host cost (about 10 us
        each, 50-100 us for an unrecorded launch) was most of a sweep's time for small
        batches.  The work-list length is read every ``check_every`` sweeps.  Returns the
        counts of the sweeps run."""
        d = self.dev.name

        def block_of_sweeps():
            self._launch_sweeps(ws)

        run = block_of_sweeps
        if self.tuning.graph_sweeps and self.dev.is_cuda:
            if ws.graph is None:
                with wp.ScopedCapture(device=d) as cap:
                    block_of_sweeps()
                ws.graph = cap.graph
            run = lambda: wp.capture_launch(ws.graph)  # noqa: E731
        k = 2
        while True:
            run()
            k += self.check_every
            last = int(ws.count[k - 1:k].numpy()[0])
            if last == 0 or k > max_sweeps:
                break
        if last != 0:
            raise RuntimeError(f"geodesic sweep did not converge in {max_sweeps} sweeps")
        c = ws.count[2:k].numpy()
        # report sweeps that did work (the trailing empty ones cost only the work-list scan)
        self.last_sweeps = int(np.count_nonzero(c))
        return c

    def _sweep_launches(self, ws, worklist_dim, chunk, update, update_dim, update_inputs):
        """The recorded launches of one sweep: work list, update, sweep-number advance."""
        d = self.dev.name
        return [
            wp.launch(sweep_worklist_kernel, dim=worklist_dim, device=d, record_cmd=True,
                      inputs=[ws.kbuf, chunk, ws.stamp, ws.pend, self._wtopo.bptr, self._wtopo.badj,
                              ws.count, ws.items]),
            wp.launch(update, dim=update_dim, device=d, record_cmd=True, inputs=update_inputs),
            wp.launch(sweep_advance_kernel, dim=1, device=d, inputs=[ws.kbuf], record_cmd=True),
        ]

    def _scratch(self, D, dirty, rows, nblk, max_sweeps):
        d = self.dev.name
        return types.SimpleNamespace(
            D=D, dirty=dirty,
            stamp=wp.zeros((rows, nblk), dtype=wp.int32, device=d),
            pend=wp.zeros((rows, nblk), dtype=wp.int32, device=d),
            items=wp.empty(rows * nblk, dtype=wp.int32, device=d),
            count=wp.zeros(max_sweeps + 2 + self.check_every, dtype=wp.int32, device=d),
            kbuf=wp.zeros(1, dtype=wp.int32, device=d))

    def _launch_sweeps(self, ws):
        """The ``check_every`` sweeps between two checks of the work list (recorded launches)."""
        for _ in range(self.check_every):
            for launch in ws.launches:
                launch.launch()

    @staticmethod
    def _reset_state(ws, dirty_tick):
        """Distances BIG, dirty ticks, stamps, counts, sweep number 2 (device work only, so it
        can be captured)."""
        ws.D.fill_(BIG)
        ws.dirty.fill_(dirty_tick)
        ws.stamp.zero_()
        ws.pend.zero_()
        ws.count.zero_()
        ws.kbuf.fill_(2)

    def _reset(self, ws, dirty_tick, sp, si):
        """Fresh state for a run (:meth:`_reset_state`) and its source CSR on the device."""
        self._reset_state(ws, dirty_tick)
        d = self.dev.name
        return wp.array(sp, dtype=wp.int32, device=d), wp.array(si, dtype=wp.int32, device=d)

    def _run_sweep(self, sp, si, tri, inner, delta):
        batch = sp.shape[0] - 1
        ws, max_sweeps = self._sweep_workspace(batch, tri, inner, delta)
        # dirty tick 1: every cell is evaluated the first time its block is visited
        spd, sid = self._reset(ws, 1, sp, si)
        wp.launch(sweep_seed_kernel, dim=batch, device=self.dev.name,
                  inputs=[spd, sid, BLOCK_VERTICES, ws.D, ws.stamp])
        c = self._converge(ws, max_sweeps)
        # block visits per row and block: the sweep schedule's work relative to one pass
        self.last_block_visits = float(c.sum()) / max(1, batch * self.topo.nblk)
        self.last_evals = None
        # a kept workspace is overwritten by the next run: hand back a copy
        return wp.clone(ws.D) if self._ws is ws else ws.D

    def _sweep_workspace(self, batch, tri, inner, delta):
        """The ``sweep`` scratch and recorded launches of a batch shape (kept, see
        :meth:`_workspace`), and the sweep cap."""
        t, d = self._wtopo, self.dev.name
        n, nblk = self.topo.n, self.topo.nblk
        # Bellman-Ford needs at most n rounds; rtol-sized re-improvements are bounded as well
        max_sweeps = 4 * n + 64
        # a work-list thread scans ``chunk`` blocks one after another (dependent reads): long
        # chunks for many rows (fewer atomics), one block a thread for a few rows (latency)
        chunk = max(1, min(32, (batch * nblk) // 32768))
        nchunk = (nblk + chunk - 1) // chunk
        nthreads = BLOCK_VERTICES * 64 if self.dev.is_cpu else self._persistent_threads(batch * nblk * BLOCK_VERTICES)

        def make():
            ws = self._scratch(wp.empty((batch, n), dtype=wp.float32, device=d),
                               wp.empty((batch, n), dtype=wp.int32, device=d), batch, nblk, max_sweeps)
            ws.launches = self._sweep_launches(
                ws, (batch, nchunk), chunk, update, nthreads, [
                    ws.kbuf, inner, BLOCK_VERTICES, nthreads, float(delta), ws.count, ws.items, t.ptr, t.cab, t.geo,
                    t.lb, t.relv_ptr, t.relv, int(tri), self.rtol,
                    ws.D, ws.stamp, ws.pend, ws.dirty])
            return ws

        update = for_device(sweep_update_kernel, self.dev, fast_math=self.tuning.fast_math)
        ws, _ = self._workspace(("sweep", batch, int(tri), inner, float(delta), update), batch * n, make)
        return ws, max_sweeps

    def _run_lanes(self, sp, si, tri, inner, delta):
        t, d = self._wtopo, self.dev.name
        batch, n, nblk = sp.shape[0] - 1, self.topo.n, self.topo.nblk
        groups = (batch + LANE_ROWS - 1) // LANE_ROWS
        width = groups * LANE_ROWS  # padded lanes of the last group idle
        max_sweeps = 4 * n + 64
        # 32x fewer rows of block stamps than ``sweep``: shorter chunks keep the work-list scan
        # parallel (about 32k threads, each one atomic) instead of 32 dependent blocks a thread
        chunk = max(1, min(32, (groups * nblk) // 32768))
        nchunk = (nblk + chunk - 1) // chunk
        nthreads = self._persistent_threads(groups * nblk * LANE_ROWS)
        nwarps = nthreads // LANE_ROWS

        def make():
            ws = self._scratch(wp.empty((n, width), dtype=wp.float32, device=d),
                               wp.empty((n, width), dtype=wp.int32, device=d), groups, nblk, max_sweeps)
            ws.evals = wp.zeros(nthreads, dtype=wp.int32, device=d)
            # recorded launches (packing 25 arguments anew costs more host time per launch than a
            # sweep's GPU work at n = 2.5k); the sweep number and threshold come from the device
            ws.launches = self._sweep_launches(
                ws, (groups, nchunk), chunk, update, nthreads, [
                    ws.kbuf, inner, BLOCK_VERTICES, LANE_ROWS, nwarps, batch, float(delta), ws.count, ws.items, t.ptr, t.cab, t.geo,
                    t.lb, t.relv_ptr, t.relv, int(tri), self.rtol, ws.D.transpose(), ws.stamp, ws.pend,
                    ws.dirty.transpose(), ws.evals])
            return ws

        update = for_device(lanes_update_kernel, self.dev, fast_math=self.tuning.fast_math)
        ws, reused = self._workspace(("lanes", batch, int(tri), inner, float(delta), update), width * n, make)
        # tick of sweep 1: every cell of a block visited in sweep 2 is evaluated once
        spd, sid = self._reset(ws, TICKS_PER_SWEEP, sp, si)
        if reused:
            ws.evals.zero_()
        wp.launch(lanes_seed_kernel, dim=batch, device=d, inputs=[spd, sid, BLOCK_VERTICES, LANE_ROWS, ws.D, ws.stamp])
        c = self._converge(ws, max_sweeps)
        self.last_block_visits = float(c.sum()) * LANE_ROWS / max(1, batch * nblk)
        # corner evaluations per (row, corner): the work relative to one Jacobi pass
        self.last_evals = float(ws.evals.numpy().astype(np.int64).sum()) / max(1, batch * self.topo.n_corners)
        return wp.clone(ws.D) if self._ws is ws else ws.D
