"""A stable index order of bounded integer keys, as one value sort (private to ``canonforms``).

``numpy.argsort(kind="stable")`` of ``int64`` keys is a merge sort of the
indices; a plain ``numpy.sort`` of ``int64`` values is several times faster
(vectorised).  When the keys are known to be below ``bound`` and
``bound * len(keys)`` fits in 62 bits, each key is packed with its position,
``(key << s) | i``, and the packed values are sorted: equal keys then come in
the order of their positions, so the result is exactly the stable argsort.
Otherwise the merge sort is used.  This is the host side of building the CSR
orders the kernels walk (mesh edges by vertex, pairs by vertex).
"""

from __future__ import annotations

import numpy as np

__all__ = ["stable_order"]


def stable_order(keys, bound: int) -> tuple[np.ndarray, np.ndarray]:
    """``(order, keys[order])``: ``order`` equal to ``numpy.argsort(keys, kind="stable")``.

    ``keys``: 1-D non-negative integers, all below ``bound`` (the caller's
    guarantee: a key past it would come back wrong, so callers pass a bound
    that their construction implies, such as ``n`` for vertex indices).
    """
    keys = np.asarray(keys, dtype=np.int64)
    s = max(int(len(keys) - 1).bit_length(), 1)
    if int(bound) > (1 << (62 - s)):
        order = np.argsort(keys, kind="stable")
        return order, keys[order]
    packed = np.sort((keys << s) | np.arange(len(keys), dtype=np.int64))
    return packed & ((1 << s) - 1), packed >> s
