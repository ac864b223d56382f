"""Tuning of the SMACOF kernels: one frozen dataclass, passed as ``tuning=``.

None of it changes what is computed beyond float32 rounding: it picks the
compile-time form of the CUDA Guttman pass and where non-metric SMACOF's
isotonic regression runs. Defaults are the choices measured fastest
(``docs/performance.md`` lists the figures and the command that reproduces
each). Frozen and hashable, so it can be part of a cache key.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SmacofTuning", "GUTTMAN_THREADS", "GUTTMAN_ROWS"]

#: threads a block of the Guttman pass (and work-items a work-group in OpenCL)
GUTTMAN_THREADS = 256
#: rows of the matrix one block of the host-device pass owns (each x_j loaded serves them all)
GUTTMAN_ROWS = 4


@dataclass(frozen=True)
class SmacofTuning:
    """How the Guttman pass and the non-metric update run.

    Attributes
    ----------
    fast_math : bool
        Compile the CUDA Guttman pass with fast math (approximate ``sqrt`` and
        division). The Warp CPU pass is always the precise, compensated one.
    cuda_rows : int
        Rows of the matrix a CUDA thread block owns (each ``x_j`` loaded serves them all).
    cuda_unroll : int
        Columns a CUDA thread visits per loop trip (their loads issued together).
    cuda_threads : int
        Threads a CUDA block (a power of two: the tree reduction).
    isotonic_on_cuda : {"host", "device", "parallel"}
        Where non-metric SMACOF's pool-adjacent-violators pass runs on CUDA:
        scipy on the host (a copy of the group sums there and back each
        update), the single-thread device kernel, or the chunked merge-tree
        kernels of :mod:`.pava_parallel`. Host devices (Warp CPU, OpenCL)
        always run the single-thread kernel unless told otherwise.
    pava_chunk : int
        Groups a thread of the parallel PAVA's first pass solves sequentially.
    """

    fast_math: bool = True
    cuda_rows: int = 4
    cuda_unroll: int = 1
    cuda_threads: int = GUTTMAN_THREADS
    isotonic_on_cuda: str = "parallel"
    pava_chunk: int = 256

    def __post_init__(self):
        if int(self.cuda_rows) < 1 or int(self.cuda_unroll) < 1:
            raise ValueError(f"cuda_rows and cuda_unroll must be >= 1, got {self.cuda_rows}, {self.cuda_unroll}")
        t = int(self.cuda_threads)
        if t < 32 or t & (t - 1):
            raise ValueError(f"cuda_threads must be a power of two >= 32, got {self.cuda_threads}")
        if self.isotonic_on_cuda not in ("host", "device", "parallel"):
            raise ValueError(f"isotonic_on_cuda must be 'host', 'device' or 'parallel', got {self.isotonic_on_cuda!r}")
        if int(self.pava_chunk) < 1:
            raise ValueError(f"pava_chunk must be >= 1, got {self.pava_chunk}")
