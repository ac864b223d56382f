"""A dense square float32 matrix kept on a Warp device as row tiles: :class:`DeviceDistances`.

Data: an ``(n, n)`` float32 matrix (an all-pairs geodesic matrix) stored as
``T`` row blocks ``tiles[t] = A[row_starts[t]:row_starts[t + 1], :]``, each a
contiguous ``warp.array2d`` of fewer than ``2^31`` elements, so that every
index inside a tile (and every launch over one) stays within 32 bits
whatever ``n``: at n = 60,000 the matrix has 3.6e9 entries (14.4 GB), two
tiles of 30,000 rows.  Consumers read the tiles in place:

* :meth:`DeviceDistances.matmul` -- ``A @ X`` or ``(A * A) @ X`` (the squaring
  done on the fly, no ``D^2`` copy) for a thin ``X (n, m)``, one
  :func:`canonforms.kernels.dense.block_matvec` pass per tile;
* :meth:`DeviceDistances.check` -- the entries that are NaN, infinite or
  negative and the largest ``|A_ii|`` (the validation of a dissimilarity
  matrix that stays on the device);
* the SMACOF Guttman pass (:mod:`canonforms.kernels.smacof.passes`), which takes
  a tile and its first row;
* :meth:`DeviceDistances.take` -- the entries of a list of pairs;
* :meth:`DeviceDistances.to_numpy` -- a host copy, only when asked.

:func:`symmetrize_min_tiles` replaces ``A`` by ``min(A, A^T)`` in place, one
tile pair at a time.  :func:`tile_layout` chooses the tile rows.
Kernels do not allocate or validate; the functions and the class do.
"""

from __future__ import annotations

import numpy as np

from .device import Device, resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["MAX_TILE_ELEMENTS", "DeviceDistances", "tile_layout", "symmetrize_min_tiles"]

#: the most entries one tile may hold (32-bit indexing inside a tile)
MAX_TILE_ELEMENTS = 2 ** 31 - 1


@wp.kernel
def _symmin_tiles(A: wp.array2d(dtype=wp.float32), B: wp.array2d(dtype=wp.float32), a0: int, b0: int,
                  same: int):
    # A holds rows [a0, a0 + A.rows), B rows [b0, b0 + B.rows) of one square matrix M:
    # M[a0 + i, b0 + j] and M[b0 + j, a0 + i] <- their minimum (same tile: upper triangle owns a pair)
    i, j = wp.tid()
    if same != 0 and i >= j:
        return
    m = wp.min(A[i, b0 + j], B[j, a0 + i])
    A[i, b0 + j] = m
    B[j, a0 + i] = m


@wp.kernel
def _check_tile(A: wp.array2d(dtype=wp.float32), row0: int, flags: wp.array(dtype=wp.int32),
                stats: wp.array(dtype=wp.float32)):
    # flags[0] counts NaN, inf or negative entries; stats[0] is the largest |A_ii| of the whole matrix
    i, j = wp.tid()
    v = A[i, j]
    if not (v >= 0.0 and v <= 3.0e38):
        wp.atomic_add(flags, 0, 1)
    if row0 + i == j:
        wp.atomic_max(stats, 0, wp.abs(v))


@wp.kernel
def _take_tile(A: wp.array2d(dtype=wp.float32), row0: int, I: wp.array(dtype=wp.int32),
               J: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.float32)):
    # out[p] = M[I[p], J[p]] for the pairs whose row lies in this tile
    p = wp.tid()
    r = I[p] - row0
    if r >= 0 and r < A.shape[0]:
        out[p] = A[r, J[p]]


def tile_layout(n: int, tile_rows: int | None = None) -> np.ndarray:
    """The first row of every tile of an ``(n, n)`` matrix, and ``n`` last: ``(T + 1,) int64``.

    Parameters
    ----------
    n : int
    tile_rows : int, optional
        Rows a tile (the last tile holds the rest, so it may be shorter).
        Default: the fewest tiles of fewer than ``2^31`` elements, split
        evenly (n <= 46,340: one tile, the whole matrix).

    Raises
    ------
    ValueError
        ``tile_rows`` below 1, or a tile of ``tile_rows x n`` that would reach ``2^31`` elements.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    cap = MAX_TILE_ELEMENTS // n
    if tile_rows is None:
        t = -(-n // cap)
        tile_rows = -(-n // t)
    else:
        if not isinstance(tile_rows, (int, np.integer)) or tile_rows < 1:
            raise ValueError(f"tile_rows must be a positive int, got {tile_rows!r}")
        if min(int(tile_rows), n) > cap:
            raise ValueError(f"tile_rows = {tile_rows} at n = {n} puts {min(int(tile_rows), n) * n:,} entries "
                             f"in a tile; at most {MAX_TILE_ELEMENTS:,} (32-bit indexing): use tile_rows <= {cap}")
        tile_rows = min(int(tile_rows), n)
    return np.append(np.arange(0, n, tile_rows, dtype=np.int64), n)


class DeviceDistances:
    """An ``(n, n)`` float32 matrix resident on a Warp device as row tiles.

    Parameters
    ----------
    tiles : list of warp.array2d of float32
        Row blocks of one matrix, in order: every tile has ``n`` columns and
        fewer than ``2^31`` elements, their rows add up to ``n``.
    device : str or Device, optional
        Default: the tiles' device.

    Attributes
    ----------
    n : int
    tiles : list of warp.array2d
    row_starts : (T + 1,) int64
        ``tiles[t]`` holds rows ``row_starts[t]`` to ``row_starts[t + 1] - 1``.
    device : Device
    nbytes : int
        Bytes of the tiles (``4 n^2``).

    Raises
    ------
    ValueError
        Tiles of another dtype, shape or device, or rows that do not add up to ``n``.
    """

    def __init__(self, tiles, device=None):
        tiles = list(tiles)
        if not tiles:
            raise ValueError("DeviceDistances needs at least one tile")
        for t in tiles:
            if not isinstance(t, wp.array) or t.ndim != 2 or t.dtype != wp.float32 or not t.is_contiguous:
                raise ValueError("every tile must be a contiguous 2-D float32 warp.array")
        n = int(tiles[0].shape[1])
        rows = [int(t.shape[0]) for t in tiles]
        if any(int(t.shape[1]) != n for t in tiles) or sum(rows) != n:
            raise ValueError(f"tiles must be row blocks of one square matrix: rows {rows}, columns "
                             f"{sorted({int(t.shape[1]) for t in tiles})}")
        if any(r * n > MAX_TILE_ELEMENTS for r in rows):
            raise ValueError(f"a tile holds at most {MAX_TILE_ELEMENTS:,} entries, got {max(rows) * n:,}")
        self.device: Device = resolve_device(device if device is not None else str(tiles[0].device))
        if any(str(t.device) != self.device.warp_name for t in tiles):
            raise ValueError(f"every tile must live on {self.device.name}")
        self.n = n
        self.tiles = tiles
        self.row_starts = np.concatenate([[0], np.cumsum(rows)]).astype(np.int64)

    @classmethod
    def empty(cls, n: int, device, tile_rows: int | None = None) -> "DeviceDistances":
        """Uninitialised tiles of an ``(n, n)`` matrix on ``device`` (layout of :func:`tile_layout`)."""
        dev = resolve_device(device)
        if not dev.is_warp:
            raise ValueError(f"device tiles need a Warp device ('cpu' or 'cuda'), got {dev.name!r}")
        starts = tile_layout(n, tile_rows)
        tiles = [wp.empty((int(b - a), int(n)), dtype=wp.float32, device=dev.warp_name)
                 for a, b in zip(starts[:-1], starts[1:])]
        return cls(tiles, dev)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n, self.n)

    @property
    def nbytes(self) -> int:
        return 4 * self.n * self.n

    @property
    def tile_rows(self) -> int:
        """Rows of the first (largest) tile."""
        return int(self.tiles[0].shape[0])

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return (f"DeviceDistances(n={self.n}, tiles={len(self.tiles)} x {self.tile_rows} rows, "
                f"device={self.device.name!r}, {self.nbytes / 2 ** 30:.2f} GiB)")

    def to_numpy(self, dtype=np.float32, out: np.ndarray | None = None) -> np.ndarray:
        """The matrix on the host, ``(n, n)`` of ``dtype`` (float32 or float64), tile by tile."""
        dt = np.dtype(dtype)
        if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {dt}")
        if out is None:
            out = np.empty((self.n, self.n), dtype=dt)
        elif out.shape != self.shape or out.dtype != dt:
            raise ValueError(f"out must be ({self.n}, {self.n}) {dt}, got {out.shape} {out.dtype}")
        for (a, b), t in zip(zip(self.row_starts[:-1], self.row_starts[1:]), self.tiles):
            out[a:b] = t.numpy()
        return out

    def numpy(self) -> np.ndarray:
        """``to_numpy(float32)``."""
        return self.to_numpy(np.float32)

    def matmul(self, X, *, squared: bool = False) -> np.ndarray:
        """``A @ X`` (``squared``: ``(A * A) @ X``, squared entry by entry on the fly), one pass a tile.

        Parameters
        ----------
        X : (n, m) or (n,) array_like, m <= 16
        squared : bool

        Returns
        -------
        Y : (n, m) or (n,) float64
            Each row as :meth:`canonforms.kernels.dense.DeviceMatrix.matmul`
            computes it (compensated float32 sums): a row's value does not
            depend on the tiling.
        """
        from .dense import DeviceMatrix

        X = np.asarray(X)
        parts = [DeviceMatrix(t, device=self.device).matmul(X, squared=squared) for t in self.tiles]
        return np.concatenate(parts, axis=0)

    def take(self, i, j) -> np.ndarray:
        """The entries ``A[i[p], j[p]]`` of a list of pairs, gathered on the device: ``(m,) float64``."""
        i = np.asarray(i, dtype=np.int64).reshape(-1)
        j = np.asarray(j, dtype=np.int64).reshape(-1)
        if i.shape != j.shape:
            raise ValueError(f"i and j must have one shape, got {i.shape} and {j.shape}")
        if i.size == 0:
            return np.zeros(0)
        if min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= self.n:
            raise ValueError(f"pair indices must lie in [0, {self.n})")
        d = self.device.warp_name
        I = wp.array(i.astype(np.int32), dtype=wp.int32, device=d)
        J = wp.array(j.astype(np.int32), dtype=wp.int32, device=d)
        out = wp.zeros(i.size, dtype=wp.float32, device=d)
        for a, t in zip(self.row_starts[:-1], self.tiles):
            wp.launch(_take_tile, dim=i.size, inputs=[t, int(a), I, J, out], device=d)
        return out.numpy().astype(np.float64)

    def check(self) -> tuple[int, float]:
        """``(entries that are NaN, inf or negative, max_i |A_ii|)``, computed on the device."""
        d = self.device.warp_name
        flags = wp.zeros(1, dtype=wp.int32, device=d)
        stats = wp.zeros(1, dtype=wp.float32, device=d)
        for a, t in zip(self.row_starts[:-1], self.tiles):
            wp.launch(_check_tile, dim=tuple(t.shape), inputs=[t, int(a), flags, stats], device=d)
        return int(flags.numpy()[0]), float(stats.numpy()[0])


def symmetrize_min_tiles(D: DeviceDistances) -> DeviceDistances:
    """``D <- min(D, D^T)`` in place, one launch per pair of tiles (no temporary)."""
    d = D.device.warp_name
    s = D.row_starts
    for t, A in enumerate(D.tiles):
        for u in range(t, len(D.tiles)):
            B = D.tiles[u]
            wp.launch(_symmin_tiles, dim=(int(A.shape[0]), int(B.shape[0])),
                      inputs=[A, B, int(s[t]), int(s[u]), int(t == u)], device=d)
    return D
