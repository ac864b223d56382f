"""The OpenCL backend of the SMACOF operators (pyopencl; PoCL on the CPU)."""

from __future__ import annotations

import functools

import numpy as np

from ..device import Device, opencl_context, opencl_has_fp64, opencl_program
from .tuning import GUTTMAN_ROWS, GUTTMAN_THREADS, SmacofTuning

__all__ = ["OpenCLBackend"]


@functools.lru_cache(maxsize=None)
def _cl_kernels(index: int, fp64: bool) -> dict:
    # one Kernel object per name and device: pyopencl makes a new one on every attribute access
    import pyopencl as cl

    prg = opencl_program(index, "smacof.cl", ROWS=GUTTMAN_ROWS, ACC_FP64=int(fp64))
    names = ("guttman_rows", "matvec3_rows", "reduce_stress", "group_distances", "group_sums", "pava",
             "pava_expand", "ungroup", "scatter_groups")
    return {name: cl.Kernel(prg, name) for name in names}


class OpenCLBackend:
    """:class:`~.backend.SmacofBackend` on an OpenCL device (``kernels/cl/smacof.cl``); matrix form only
    (OpenCL 1.2 has no float atomics for the pair-list form)."""

    def __init__(self, dev: Device, n: int, tuning: SmacofTuning):
        import pyopencl as cl

        self.cl = cl
        self.ctx, self.queue, self.dev = opencl_context(dev.index)
        self.fp64 = opencl_has_fp64(dev.index)
        self.n = n
        self.tuning = tuning
        self.nblk = (n + GUTTMAN_ROWS - 1) // GUTTMAN_ROWS
        # PoCL and GPUs both accept 64..256; stay within the device's limit
        # (the tree reductions need a power of two)
        self.wg = 1 << (int(min(GUTTMAN_THREADS, self.dev.max_work_group_size)).bit_length() - 1)
        self._k = _cl_kernels(dev.index, self.fp64)

    def _buf(self, host=None, nbytes=None):
        mf = self.cl.mem_flags
        if host is not None:
            return self.cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(host))
        return self.cl.Buffer(self.ctx, mf.READ_WRITE, size=max(int(nbytes), 4))

    def matrix(self, A32):
        return self._buf(A32)

    def empty_matrix(self):
        return self._buf(np.zeros((self.n, self.n), np.float32))

    def config(self, X32=None):
        if X32 is None:
            return self._buf(nbytes=self.n * 12)
        return self._buf(X32)

    def scratch(self, n_hist):
        self.rowstat = self._buf(nbytes=self.n * 8)
        acc = np.float64 if self.fp64 else np.float32
        self.acc_dtype = acc
        self.history = self._buf(np.zeros((n_hist, 2), acc))
        self.state = self._buf(np.array([-1], np.int32))
        self.dummy_w = self._buf(np.zeros(1, np.float32))

    def reset_state(self):
        self.cl.enqueue_copy(self.queue, self.state, np.array([-1], np.int32))

    def step(self, D, W, X_in, scale, X_out):
        self._k["guttman_rows"](
            self.queue, (self.nblk * self.wg,), (self.wg,),
            D, W if W is not None else self.dummy_w, np.int32(W is not None), np.int32(self.n),
            X_in, np.float32(scale), self.state, X_out, self.rowstat,
        )

    def matvec(self, A, Y, X_out):
        self._k["matvec3_rows"](self.queue, (self.nblk * self.wg,), (self.wg,),
                                A, Y, np.int32(self.n), self.state, X_out)

    def reduce(self, it, max_iter, rtol, stress1=False):
        self._k["reduce_stress"](self.queue, (self.wg,), (self.wg,), self.rowstat, np.int32(self.n),
                                 np.int32(it), np.int32(max_iter), self.acc_dtype(rtol), np.int32(stress1),
                                 self.history, self.state)

    def read_state(self) -> int:
        out = np.empty(1, np.int32)
        self.cl.enqueue_copy(self.queue, out, self.state)
        return int(out[0])

    def read_history(self, m):
        out = np.empty((max(m, 1), 2), self.acc_dtype)
        self.cl.enqueue_copy(self.queue, out, self.history)  # copies the buffer's head
        return out[:m].astype(np.float64)

    def read_config(self, X):
        out = np.empty((self.n, 3), np.float32)
        self.cl.enqueue_copy(self.queue, out, X)
        return out.astype(np.float64)

    # ----------------------------------------------------------------- non-metric (sorted pairs)

    def _threads(self, G):
        # PoCL spreads work-items over the cores: parallel launches on CPU devices too
        return max(1, min(int(G), 1 << 20))

    def nm_setup(self, pairs):
        G = pairs.n_groups
        self.nm = pairs
        self.ij = self._buf(pairs.ij)
        self.starts = self._buf(pairs.starts if pairs.starts is not None else np.zeros(1, np.int32))
        self.gsum = self._buf(nbytes=4 * G)
        self.gfit = self._buf(np.zeros(G, np.float32))
        self.gfit0 = self._buf(pairs.initial_disparities())
        self.nm_scratch(G)

    def nm_scratch(self, G):
        acc = 8 if self.fp64 else 4
        if not self.fp64 and G >= 2**24:
            # block ends are stored in the accumulator type: float holds integers exactly below 2^24
            raise ValueError(f"{G} tie groups need an OpenCL device with cl_khr_fp64 (float keeps < 2^24)")
        self.blk = self._buf(nbytes=3 * acc * G)
        self.info = self._buf(nbytes=2 * acc)
        self.dummy_f = self._buf(np.zeros(1, np.float32))

    def _grp(self):
        return self.starts, np.int32(self.nm.starts is not None)

    def nm_gather(self, X):
        st, grouped = self._grp()
        G = self.nm.n_groups
        self._k["group_distances"](self.queue, (self._threads(G),), None, self.ij, st, grouped,
                                   np.int32(self.nm.g_first), np.int32(G), np.int32(self._threads(G)),
                                   X, self.state, self.gsum)

    def nm_pava(self, target_ss, *, X=None, mode=1, gsum=None, gw=None, gfit=None):
        """PAVA over the group sums (mode 0: blocks only + parallel expansion; 1: write gfit). The fused
        Guttman pass of mode 2 belongs to the pair-list form, which OpenCL does not have."""
        if mode == 2 or X is not None:
            raise ValueError("the OpenCL backend has no pair-list Guttman pass (mode 2): use form='matrix'")
        st, grouped = self._grp()
        gsum = self.gsum if gsum is None else gsum
        gfit = self.gfit if gfit is None else gfit
        G = np.int32(self.nm.n_groups)
        self._k["pava"](self.queue, (1,), (1,), gsum, self.dummy_f if gw is None else gw, np.int32(gw is not None),
                        st, grouped, np.int32(self.nm.g_first), G, self.acc_dtype(target_ss), np.int32(mode),
                        self.state, self.blk, self.info, gfit)
        if mode == 0:
            self._k["pava_expand"](self.queue, (self.nm.n_groups,), None, self.blk, self.info,
                                   np.int32(self.nm.g_first), G, self.state, gfit)

    def nm_scatter(self, gfit, M):
        st, grouped = self._grp()
        G = self.nm.n_groups
        self._k["scatter_groups"](self.queue, (self._threads(G),), None, self.ij, st, grouped, np.int32(G),
                                  np.int32(self.n), np.int32(self._threads(G)), gfit, self.state, M)

    def f32(self, a):
        return self._buf(np.ascontiguousarray(a, np.float32))

    def i32(self, a):
        return self._buf(np.ascontiguousarray(a, np.int32))

    def empty_f32(self, m):
        return self._buf(nbytes=4 * max(int(m), 1))

    def group_sums(self, y, w, starts, grouped, G, gsum, gw):
        self._k["group_sums"](self.queue, (G,), None, y, self.dummy_f if w is None else w, np.int32(w is not None),
                              starts, np.int32(grouped), gsum, gw)

    def ungroup(self, starts, grouped, G, gfit, out):
        self._k["ungroup"](self.queue, (G,), None, starts, np.int32(grouped), gfit, out)

    def assign_f32(self, dst, host):
        self.cl.enqueue_copy(self.queue, dst, np.ascontiguousarray(host, np.float32))

    def copy(self, dst, src):
        self.cl.enqueue_copy(self.queue, dst, src)

    def host_f32(self, a):
        out = np.empty(a.size // 4, np.float32)
        self.cl.enqueue_copy(self.queue, out, a)
        return out

    def sync(self):
        self.queue.finish()
