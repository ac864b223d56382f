"""All-pairs histogram intersection of sparse histograms (NVIDIA Warp; numpy/scipy on the host).

Data: ``N`` sparse non-negative histograms in CSR form -- ``indptr (N+1,) int64``,
``bins (nnz,) int64`` (strictly increasing within a row) and ``values (nnz,)
float32`` -- and the matrix ``K[a, b] = sum_j min(x_a[j], x_b[j])``.  A weighted
intersection ``sum_j w_j min(x_a[j], x_b[j])`` with ``w_j > 0`` is the plain one
of the rows ``w_j x[j]``, so callers fold weights into ``values``.

Warp kernel: one thread a pair ``(a, b)``, merging the two sorted rows
(``nnz_a + nnz_b`` steps), float64 accumulation.  Host path
(:func:`intersection_matrix_host`): for integer counts ``c`` with weight ``w``,
``w min(c_a, c_b) = sum_{t >= 1} w [c_a >= t] [c_b >= t]``, so ``K`` is the
sparse product ``(B o w) B^T`` of the binary "unary expansion" ``B`` (one
column per (bin, t)); exact (float64 sums of the weights).
"""

from __future__ import annotations

import numpy as np

from .device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["intersection_matrix", "intersection_matrix_host"]


@wp.kernel
def _intersection_kernel(
    indptr_a: wp.array(dtype=wp.int64),
    bins_a: wp.array(dtype=wp.int64),
    vals_a: wp.array(dtype=wp.float32),
    indptr_b: wp.array(dtype=wp.int64),
    bins_b: wp.array(dtype=wp.int64),
    vals_b: wp.array(dtype=wp.float32),
    out: wp.array2d(dtype=wp.float64),
):
    a, b = wp.tid()
    i = indptr_a[a]
    ie = indptr_a[a + 1]
    j = indptr_b[b]
    je = indptr_b[b + 1]
    s = wp.float64(0.0)
    while i < ie and j < je:
        bi = bins_a[i]
        bj = bins_b[j]
        if bi == bj:
            s += wp.float64(wp.min(vals_a[i], vals_b[j]))
            i += wp.int64(1)
            j += wp.int64(1)
        elif bi < bj:
            i += wp.int64(1)
        else:
            j += wp.int64(1)
    out[a, b] = s


def _check_csr(indptr, bins, values, name):
    indptr = np.ascontiguousarray(indptr, np.int64)
    bins = np.ascontiguousarray(bins, np.int64)
    values = np.ascontiguousarray(values, np.float32)
    if indptr.ndim != 1 or indptr.size < 2 or indptr[0] != 0 or np.any(np.diff(indptr) < 0):
        raise ValueError(f"{name}: indptr must be non-decreasing from 0, got shape {indptr.shape}")
    if bins.shape != values.shape or bins.ndim != 1 or bins.size != indptr[-1]:
        raise ValueError(f"{name}: bins and values must both be (indptr[-1],) = ({indptr[-1]},),"
                         f" got {bins.shape} and {values.shape}")
    if values.size and (not np.all(np.isfinite(values)) or values.min() < 0):
        raise ValueError(f"{name}: values must be finite and non-negative")
    rows = np.repeat(np.arange(indptr.size - 1), np.diff(indptr))
    if bins.size > 1 and np.any((np.diff(bins) <= 0) & (rows[1:] == rows[:-1])):
        raise ValueError(f"{name}: bins must be strictly increasing within each row")
    return indptr, bins, values


def intersection_matrix(a, b=None, *, device=None) -> np.ndarray:
    """``K[i, j] = sum_bins min(a_i, b_j)`` for CSR histograms on a Warp device.

    Parameters
    ----------
    a : tuple (indptr, bins, values)
        ``N_a`` rows (see the module docstring).
    b : tuple, optional
        ``N_b`` rows; default ``a``.
    device : None or str
        ``"cpu"`` or ``"cuda[:i]"``.

    Returns
    -------
    K : (N_a, N_b) float64
    """
    A = _check_csr(*a, "a")
    B = A if b is None else _check_csr(*b, "b")
    dev = resolve_device(device)
    if not dev.is_warp:
        raise ValueError(f"intersection_matrix runs on a Warp device, got {dev.name}")
    name = dev.warp_name
    na, nb = A[0].size - 1, B[0].size - 1
    out = wp.zeros((na, nb), dtype=wp.float64, device=name)
    if na == 0 or nb == 0:
        return out.numpy()

    def up(X):
        return [wp.array(X[0], dtype=wp.int64, device=name), wp.array(X[1], dtype=wp.int64, device=name),
                wp.array(X[2], dtype=wp.float32, device=name)]

    Aw = up(A)
    Bw = Aw if b is None else up(B)
    wp.launch(_intersection_kernel, dim=(na, nb), inputs=[*Aw, *Bw, out], device=name)
    return out.numpy()


def intersection_matrix_host(counts_a, weights_a, counts_b=None, weights_b=None) -> np.ndarray:
    """Host twin for integer counts: ``K[i, j] = sum_bins w min(c_i, c_j)``.

    Parameters
    ----------
    counts_a : tuple (indptr, bins, counts)
        CSR rows with integer counts (stored as any numeric dtype).
    weights_a : (nnz,) float
        Positive weight of each stored entry; an entry's weight must depend on
        its bin only (the same bin carries the same weight in every row).
    counts_b, weights_b : optional
        Second set (default: the first).

    Returns
    -------
    K : (N_a, N_b) float64
    """
    import scipy.sparse as sp

    def expand(indptr, bins, counts, weights, T):
        indptr = np.asarray(indptr, np.int64)
        c = np.rint(np.asarray(counts, np.float64)).astype(np.int64)
        rows = np.repeat(np.arange(indptr.size - 1), np.diff(indptr))
        rep = np.repeat(np.arange(c.size), c)  # entry of each unary column
        t = np.arange(rep.size) - np.repeat(np.cumsum(c) - c, c)  # 0 .. c-1 within an entry
        cols = np.asarray(bins, np.int64)[rep] * T + t
        w = np.asarray(weights, np.float64)[rep]
        n = indptr.size - 1
        return rows[rep], cols, w, n

    ca = np.rint(np.asarray(counts_a[2], np.float64))
    T = int(max(1, ca.max() if ca.size else 1))
    same = counts_b is None
    if not same:
        cb = np.rint(np.asarray(counts_b[2], np.float64))
        T = max(T, int(cb.max() if cb.size else 1))
    ncol = int(max(np.max(counts_a[1], initial=0), 0 if same else np.max(counts_b[1], initial=0)) + 1) * T
    ra, cola, wa, na = expand(*counts_a, weights_a, T)
    Aw = sp.csr_matrix((wa, (ra, cola)), shape=(na, ncol))
    if same:
        Ab = sp.csr_matrix((np.ones_like(wa), (ra, cola)), shape=(na, ncol))
    else:
        rb, colb, wb, nb = expand(*counts_b, weights_b, T)
        Ab = sp.csr_matrix((np.ones_like(wb), (rb, colb)), shape=(nb, ncol))
    return np.asarray((Aw @ Ab.T).toarray(), np.float64)
