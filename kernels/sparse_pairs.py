"""Host side of the sparse-weight Guttman transform: the pair list by vertex, its tuning, point checks.

Pure numpy (no Warp, no OpenCL): :mod:`canonforms.kernels.sparse_smacof`
launches the kernels over a :class:`PairCSR`; ``canonforms.canon`` builds and
validates pair lists and configurations without loading a device runtime.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._order import stable_order

__all__ = ["SparseSmacofTuning", "SPARSE_SMACOF_DEFAULT", "PairCSR", "check_points"]


@dataclass(frozen=True)
class SparseSmacofTuning:
    """Launch shapes of the sparse Guttman kernels (no effect on the result beyond float32 sum order).

    Attributes
    ----------
    block_dim : int
        Threads a block of the stress reduction on CUDA (the Warp CPU runs
        blocks of one thread); work-group size of the OpenCL pass (``0``: the
        driver picks).
    max_reduce_blocks : int
        Most blocks the stress reduction uses; their partial sums are
        added in a fixed order.
    cuda_graph : bool
        On CUDA, record each chunk of ``cg_iters`` CG iterations of a step
        once as a CUDA graph (``wp.ScopedCapture``) and replay it: one
        graph launch instead of ``2 * cg_iters`` kernel launches.
        The same kernels on the same buffers: the result is unchanged.
        Ignored on the CPU.
    cg_block_dim : int
        Threads a block of the device CG's launches on CUDA; ``0`` (the
        default): the smallest power of two from 128 to 1024 that keeps the
        blocks within ``canonforms.kernels._reduce.CG_BLOCKS`` (128), as the
        conformal factor's CG does.  The blocks' partial sums are added in a
        fixed order either way.
    """

    block_dim: int = 256
    max_reduce_blocks: int = 256
    cuda_graph: bool = False
    cg_block_dim: int = 0

    def __post_init__(self):
        if self.block_dim < 0 or (self.block_dim & (self.block_dim - 1)):
            raise ValueError(f"block_dim must be 0 or a power of two, got {self.block_dim}")
        if self.cg_block_dim < 0 or (self.cg_block_dim & (self.cg_block_dim - 1)) or self.cg_block_dim > 1024:
            raise ValueError(f"cg_block_dim must be 0 or a power of two up to 1024, got {self.cg_block_dim}")
        if self.max_reduce_blocks < 1:
            raise ValueError(f"max_reduce_blocks must be >= 1, got {self.max_reduce_blocks}")


SPARSE_SMACOF_DEFAULT = SparseSmacofTuning()


class PairCSR:
    """A weighted pair list stored by vertex (both directions), validated.

    Parameters
    ----------
    pairs : (p, 2) array_like of int
        Vertex pairs ``(i, j)``, ``i != j``; a pair may repeat (its terms add).
    delta : (p,) array_like
        Target distances, finite and >= 0.
    weights : (p,) array_like
        Weights, finite and >= 0; pairs of weight 0 are dropped.
    n : int
        Number of vertices.

    Attributes
    ----------
    offsets : (n + 1,) int32
    nbr : (2 p',) int32
    delta, weight : (2 p',) float64
    wsum : (n,) float64
        Row sums of the weights (the diagonal of ``V``).
    pairs, pair_delta, pair_weight : the kept input pairs (``p'`` of them)
    """

    def __init__(self, pairs, delta, weights, n: int):
        P = np.asarray(pairs)
        if P.ndim != 2 or P.shape[1] != 2:
            raise ValueError(f"pairs must be (p, 2), got shape {P.shape}")
        if P.dtype.kind not in "iu":
            raise ValueError(f"pairs must be integer, got dtype {P.dtype}")
        n = int(n)
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        dl = np.asarray(delta, dtype=np.float64).ravel()
        wt = np.asarray(weights, dtype=np.float64).ravel()
        if dl.shape != (len(P),) or wt.shape != (len(P),):
            raise ValueError(f"delta and weights must have one value a pair ({len(P)}), got {dl.shape}, {wt.shape}")
        if not (np.all(np.isfinite(dl)) and np.all(np.isfinite(wt))):
            raise ValueError("delta or weights contain NaN/inf")
        if np.any(dl < 0) or np.any(wt < 0):
            raise ValueError("delta and weights must be >= 0")
        P = P.astype(np.int64, copy=False)
        if len(P) and (P.min() < 0 or P.max() >= n):
            raise ValueError(f"pair index out of range [0, {n})")
        if np.any(P[:, 0] == P[:, 1]):
            raise ValueError("a pair joins a vertex to itself")
        keep = wt > 0
        if not keep.all():
            P, dl, wt = P[keep], dl[keep], wt[keep]
        self.n = n
        self.pairs, self.pair_delta, self.pair_weight = P, dl, wt
        src = np.concatenate([P[:, 0], P[:, 1]])
        dst = np.concatenate([P[:, 1], P[:, 0]])
        order = stable_order(src, n)[0]
        self.nbr = dst[order].astype(np.int32)
        self.delta = np.concatenate([dl, dl])[order]
        w2 = np.concatenate([wt, wt])
        self.weight = w2[order]
        self.offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(np.bincount(src, minlength=n), out=self.offsets[1:])
        self.wsum = np.bincount(src, weights=w2, minlength=n)


def check_points(X, n: int, name: str = "X") -> np.ndarray:
    """``X`` as an array after checking it is an ``(n, 3)`` real, finite configuration.

    Raises a ``ValueError`` that names ``name`` otherwise.  The dtype is left
    as given: callers convert (float32 for the kernels, float64 on the host).
    """
    X = np.asarray(X)
    if X.shape != (n, 3):
        raise ValueError(f"{name} must be ({n}, 3), got shape {X.shape}")
    if X.dtype.kind not in "fiu" or X.dtype == np.bool_:
        raise ValueError(f"{name} must be real, got dtype {X.dtype}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} contains NaN/inf")
    return X
