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

__all__ = ["kahan_add"]


@wp.func
def kahan_add(s: Any, c: Any, v: Any):
    # compensated summation: c carries the low-order bits that s + v drops
    y = v - c
    t = s + y
    c2 = (t - s) - y
    return t, c2
