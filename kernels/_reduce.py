"""Reductions shared by the Warp kernel families (private to ``canonforms.kernels``).

:func:`kahan_add` is compensated (Kahan) summation, generic over the
accumulator type (scalars and vectors): ``c`` carries the low-order bits that
``s + v`` drops, and the caller subtracts it at the end (``s - c``). On the
Warp CPU one thread walks a whole row of a matrix, so a plain float32 sum of
``n`` terms would lose ``log2(n)`` bits; the compensated sum keeps the row's
error at a few ulps whatever ``n``.
"""

from __future__ import annotations

from typing import Any

from .device import warp

wp = warp()

__all__ = ["kahan_add", "block_total", "cg_launch_shape", "CG_BLOCKS"]


@wp.func
def kahan_add(s: Any, c: Any, v: Any):
    # compensated summation: c carries the low-order bits that s + v drops
    y = v - c
    t = s + y
    c2 = (t - s) - y
    return t, c2


#: most blocks of a device-CG dot product (kernels.sparse_solve, kernels.sparse_smacof): their partial sums
#: sit in a row of a ``(buffers, CG_BLOCKS)``-wide array and are added by one tile load and tree sum
CG_BLOCKS = wp.constant(128)


@wp.func
def block_total(part: wp.array2d(dtype=Any), buf: int):
    # the partial sums of row buf (blocks past the launch's count read as 0: the row is that long only),
    # loaded by the whole block and added as a tree in a fixed order; every thread of the block gets the total
    return wp.tile_extract(wp.tile_sum(wp.tile_load(part, shape=(1, CG_BLOCKS), offset=(buf, 0))), 0)


def cg_launch_shape(n: int, gpu: bool, block: int = 0) -> tuple[int, int]:
    """``(threads a block, blocks)`` of a device-CG launch over ``n`` rows.

    On a GPU the block is ``block`` if given, else the smallest power of two in
    128..1024 that keeps the blocks within :data:`CG_BLOCKS`; the blocks are
    capped at that count (each then walks its rows with a grid stride).  The
    Warp CPU runs one block of one thread.
    """
    if not gpu:
        return 1, 1
    B = int(block)
    if not B:
        B = 128
        while B < 1024 and -(-n // B) > CG_BLOCKS:
            B *= 2
    return B, int(min(CG_BLOCKS, max(1, -(-n // B))))
