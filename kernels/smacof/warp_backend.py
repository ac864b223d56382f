"""The Warp backend of the SMACOF operators (Warp CPU and CUDA)."""

from __future__ import annotations

import numpy as np

from ..device import Device, warp
from .nonmetric_kernels import (
    finish_update_kernel,
    group_distances_kernel,
    group_sums_kernel,
    guttman_groups_kernel,
    pava_expand_kernel,
    pava_kernel,
    record_stress_kernel,
    scatter_groups_kernel,
    ungroup_kernel,
)
from .passes import launch_config, matvec_pass_kernel, reduce_stress_kernel
from .tuning import GUTTMAN_ROWS, GUTTMAN_THREADS, SmacofTuning

__all__ = ["WarpBackend"]

wp = warp()


class WarpBackend:
    """:class:`~.backend.SmacofBackend` on a Warp device (CPU or CUDA), with the pair-list form."""

    def __init__(self, dev: Device, n: int, tuning: SmacofTuning):
        self.dev = dev
        self.d = dev.warp_name
        self.n = n
        self.tuning = tuning
        self.nblk = (n + GUTTMAN_ROWS - 1) // GUTTMAN_ROWS

    def matrix(self, A32):
        return wp.array(A32, dtype=wp.float32, device=self.d)

    def empty_matrix(self):
        return wp.zeros((self.n, self.n), dtype=wp.float32, device=self.d)

    def config(self, X32=None):
        if X32 is None:
            return wp.zeros(self.n, dtype=wp.vec3, device=self.d)
        return wp.array(X32, dtype=wp.vec3, device=self.d)

    def scratch(self, n_hist):
        self.rowstat = wp.zeros((self.n, 2), dtype=wp.float32, device=self.d)
        self.history = wp.zeros((n_hist, 2), dtype=wp.float64, device=self.d)
        self.state = wp.array(np.array([-1], np.int32), dtype=wp.int32, device=self.d)
        self.dummy_w = wp.zeros((1, 1), dtype=wp.float32, device=self.d)

    def reset_state(self):
        self.state.fill_(-1)

    def step(self, D, W, X_in, scale, X_out):
        """One Guttman pass; ``D`` a ``warp.array2d`` or the row tiles of a
        :class:`~canonforms.kernels.tiles.DeviceDistances` (one launch a tile)."""
        kern, rows, threads = launch_config(self.dev, self.tuning)
        parts = [(0, D)] if isinstance(D, wp.array) else list(zip(D.row_starts[:-1], D.tiles))
        for row0, A in parts:
            wp.launch_tiled(
                kern,
                dim=[(int(A.shape[0]) + rows - 1) // rows],
                inputs=[A, W if W is not None else self.dummy_w, int(W is not None), int(row0), X_in,
                        float(scale), self.state, X_out, self.rowstat],
                block_dim=threads,
                device=self.d,
            )

    def matvec(self, A, Y, X_out):
        wp.launch_tiled(matvec_pass_kernel(GUTTMAN_ROWS), dim=[self.nblk], inputs=[A, Y, self.state, X_out],
                        block_dim=GUTTMAN_THREADS, device=self.d)

    def reduce(self, it, max_iter, rtol, stress1=False):
        wp.launch_tiled(reduce_stress_kernel, dim=[1],
                        inputs=[self.rowstat, int(it), int(max_iter), float(rtol), int(stress1), self.history,
                                self.state],
                        block_dim=GUTTMAN_THREADS, device=self.d)

    def read_state(self) -> int:
        return int(self.state.numpy()[0])

    def read_history(self, m):
        return self.history.numpy()[:m].copy()

    def read_config(self, X):
        return X.numpy().astype(np.float64)

    # ----------------------------------------------------------------- non-metric (sorted pairs)

    def _threads(self, G):
        # group-walking kernels: one thread on the CPU, one a group (capped) on a GPU
        return 1 if self.d == "cpu" else max(1, min(int(G), 1 << 20))

    def nm_setup(self, pairs):
        d = self.d
        G = pairs.n_groups
        self.nm = pairs
        self.ij = wp.array(pairs.ij, dtype=wp.uint32, device=d)
        self.starts = self.i32(pairs.starts if pairs.starts is not None else np.zeros(1, np.int32))
        self.gsum = wp.zeros(G, dtype=wp.float32, device=d)
        self.gfit = wp.zeros(G, dtype=wp.float32, device=d)
        self.gfit0 = self.f32(pairs.initial_disparities())
        self.nm_scratch(G)
        self.acc = wp.zeros(self.n, dtype=wp.vec3d, device=d)
        self.stats = wp.zeros(2, dtype=wp.float64, device=d)
        blocks = (G + GUTTMAN_THREADS - 1) // GUTTMAN_THREADS
        self.nm_blocks = 1 if d == "cpu" else max(1, min(blocks, 4096))

    def nm_scratch(self, G):
        d = self.d
        self.blk = wp.zeros(G, dtype=wp.vec3d, device=d)
        self.info = wp.zeros(2, dtype=wp.float64, device=d)
        self.dummy_f = wp.zeros(1, dtype=wp.float32, device=d)
        self.dummy_u = wp.zeros(1, dtype=wp.uint32, device=d)
        self.dummy_x = wp.zeros(1, dtype=wp.vec3, device=d)
        self.dummy_acc = wp.zeros(1, dtype=wp.vec3d, device=d)
        self.dummy_stats = wp.zeros(2, dtype=wp.float64, device=d)

    def _grp(self):
        return self.starts, int(self.nm.starts is not None)

    def nm_gather(self, X):
        st, grouped = self._grp()
        G = self.nm.n_groups
        wp.launch(group_distances_kernel, dim=self._threads(G),
                  inputs=[self.ij, st, grouped, self.nm.g_first, self._threads(G), X, self.state, self.gsum],
                  device=self.d)

    def nm_pava(self, target_ss, *, X=None, mode=1, gsum=None, gw=None, gfit=None):
        """PAVA over the group sums (mode 0: blocks only + parallel expansion; 1: write gfit; 2: Guttman, needs X)."""
        st, grouped = self._grp()
        gsum = self.gsum if gsum is None else gsum
        gfit = self.gfit if gfit is None else gfit
        uses_x = X is not None
        wp.launch(pava_kernel, dim=1,
                  inputs=[gsum, self.dummy_f if gw is None else gw, int(gw is not None), st, grouped,
                          self.nm.g_first, float(target_ss), self.ij if uses_x else self.dummy_u,
                          X if uses_x else self.dummy_x, int(mode), self.state, self.blk,
                          self.info, gfit, self.acc if mode == 2 else self.dummy_acc,
                          self.stats if mode == 2 else self.dummy_stats],
                  device=self.d)
        if mode == 0:
            wp.launch(pava_expand_kernel, dim=self.nm.n_groups,
                      inputs=[self.blk, self.info, self.nm.g_first, self.state, gfit],
                      device=self.d)

    def nm_pava_parallel(self, target_ss, *, chunk):
        """The parallel PAVA (:mod:`.pava_parallel`) over the group sums into ``gfit``, normalised to ``target_ss``."""
        from .pava_parallel import ParallelPava

        pv = getattr(self, "_ppava", None)
        if pv is None or pv.chunk != int(chunk):
            pv = self._ppava = ParallelPava(self.nm.n_groups, self.nm.g_first, self.d, chunk=chunk)
        st, grouped = self._grp()
        pv.run(self.gsum, self.dummy_f, 0, st, grouped, float(target_ss), self.state, self.gfit)

    def nm_reset_pairs(self):
        self.acc.zero_()
        self.stats.zero_()

    def nm_guttman(self, X_in, gfit):
        st, grouped = self._grp()
        threads = self.nm_blocks * (1 if self.d == "cpu" else GUTTMAN_THREADS)
        wp.launch_tiled(guttman_groups_kernel, dim=[self.nm_blocks],
                        inputs=[self.ij, st, grouped, threads, X_in, gfit, self.state, self.acc, self.stats],
                        block_dim=GUTTMAN_THREADS, device=self.d)

    def nm_finish(self, X_out, it, max_iter, rtol):
        wp.launch(finish_update_kernel, dim=self.n, inputs=[self.acc, 1.0 / self.n, self.state, X_out], device=self.d)
        wp.launch(record_stress_kernel, dim=1,
                  inputs=[self.stats, int(it), int(max_iter), float(rtol), 1, self.history, self.state],
                  device=self.d)

    def nm_scatter(self, gfit, M):
        st, grouped = self._grp()
        G = self.nm.n_groups
        wp.launch(scatter_groups_kernel, dim=self._threads(G),
                  inputs=[self.ij, st, grouped, self.n, self._threads(G), gfit, self.state, M.flatten()],
                  device=self.d)

    def f32(self, a):
        return wp.array(np.ascontiguousarray(a, np.float32), dtype=wp.float32, device=self.d)

    def i32(self, a):
        return wp.array(np.ascontiguousarray(a, np.int32), dtype=wp.int32, device=self.d)

    def empty_f32(self, m):
        return wp.zeros(max(int(m), 1), dtype=wp.float32, device=self.d)

    def group_sums(self, y, w, starts, grouped, G, gsum, gw):
        wp.launch(group_sums_kernel, dim=G, inputs=[y, self.dummy_f if w is None else w, int(w is not None), starts,
                                              grouped, gsum, gw], device=self.d)

    def ungroup(self, starts, grouped, G, gfit, out):
        wp.launch(ungroup_kernel, dim=G, inputs=[starts, grouped, gfit, out], device=self.d)

    def assign_f32(self, dst, host):
        dst.assign(wp.array(np.ascontiguousarray(host, np.float32), dtype=wp.float32, device="cpu"))

    def copy(self, dst, src):
        wp.copy(dst, src)

    def host_f32(self, a):
        return a.numpy()

    def sync(self):
        wp.synchronize_device(self.d)
