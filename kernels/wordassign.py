"""Nearest visual word of each descriptor on a Warp device (CM-BOF's quantisation).

Data: descriptors ``X (M, D)`` (SIFT: ``D = 128``, integers in ``[0, 255]``
stored as uint8) and a codebook ``W (K, D) float32``.  The result is
``argmin_k |X[i] - W[k]|^2`` for every ``i``, ties to the lower word index:
the same rule as the host search
(:meth:`canonforms.retrieval.features.Codebook.assign`).

Algorithm
---------
The descriptors are uploaded once (:class:`WordSearch`) and turned on the
device into a k-major float32 copy ``XT (D, M/4)``, four descriptors a
``vec4``; each codebook is copied k-major the same way, four words a
``vec4``.  One thread takes four descriptors and a chunk of word groups:
for each group it accumulates the ``4 x 4`` squared distances over the ``D``
dimensions (a ``vec4`` load of each operand a dimension) and keeps, per
descriptor, the smallest distance and its word, updated only on a strict
decrease so that the lower index wins a tie.  A second kernel takes the
best of the chunks in chunk order, again on a strict decrease.  Chunks
split the words only when the descriptors alone would leave the device
short of threads (one mesh's views); the answer does not depend on them.

Precision: squared differences are accumulated in float32.  For integer
descriptors and integer-valued words (the default random codebook draws
its words from the descriptors) every partial sum is an integer below
``128 * 255^2 < 2^24``, so the distances are exact and the words equal the
host search's bit for bit.  For non-integer words (k-means centres) the
device and the host (``|w|^2 - 2 x . w`` in float32) round differently and
may pick different words where two are within float32 resolution.

Warp only: an OpenCL device quantises on the host
(:meth:`~canonforms.retrieval.features.Codebook.assign`).
"""

from __future__ import annotations

import numpy as np

from .device import Device, resolve_device, warp

__all__ = ["WordSearch", "nearest_words"]

wp = warp()
wp.set_module_options({"enable_backward": False})

#: threads the search aims for before it splits the words into chunks
_TARGET_THREADS = 1 << 16


# ----------------------------------------------------------------------------- Warp kernels

@wp.kernel
def _transpose_kernel(X: wp.array2d(dtype=wp.uint8), XT: wp.array2d(dtype=wp.vec4)):
    # XT[k, g] = X[4g .. 4g + 3, k] (zeros past the last descriptor); one thread an entry
    g, k = wp.tid()
    M = X.shape[0]
    r = 4 * g
    x0 = float(0.0)
    x1 = float(0.0)
    x2 = float(0.0)
    x3 = float(0.0)
    if r < M:
        x0 = float(X[r, k])
    if r + 1 < M:
        x1 = float(X[r + 1, k])
    if r + 2 < M:
        x2 = float(X[r + 2, k])
    if r + 3 < M:
        x3 = float(X[r + 3, k])
    XT[k, g] = wp.vec4(x0, x1, x2, x3)


@wp.func
def _take(best: wp.vec4, arg: wp.vec4i, acc: wp.vec4, word: int):
    # per descriptor lane: keep acc and word where acc is strictly smaller
    b = best
    a = arg
    for i in range(4):
        if acc[i] < b[i]:
            b[i] = acc[i]
            a[i] = word
    return b, a


@wp.kernel
def _nearest_kernel(
    XT: wp.array2d(dtype=wp.vec4),  # (D, G): four descriptors a vec4, k-major
    WT: wp.array2d(dtype=wp.vec4),  # (D, H): four words a vec4, k-major
    n_words: int,  # words before the padding of the last group
    per_chunk: int,  # word groups a chunk
    best_d: wp.array2d(dtype=float),  # (C, 4 G) smallest distance in each chunk
    best_w: wp.array2d(dtype=wp.int32),  # (C, 4 G) its word
):
    tid = wp.tid()
    G = XT.shape[1]
    c = tid // G
    g = tid - c * G
    h0 = c * per_chunk
    h1 = wp.min(h0 + per_chunk, WT.shape[1])
    best = wp.vec4(3.0e38)
    arg = wp.vec4i(-1)
    D = XT.shape[0]
    for h in range(h0, h1):
        acc0 = wp.vec4(0.0)
        acc1 = wp.vec4(0.0)
        acc2 = wp.vec4(0.0)
        acc3 = wp.vec4(0.0)
        for k in range(D):
            x = XT[k, g]
            w = WT[k, h]
            d0 = x - wp.vec4(w[0])
            d1 = x - wp.vec4(w[1])
            d2 = x - wp.vec4(w[2])
            d3 = x - wp.vec4(w[3])
            acc0 += wp.cw_mul(d0, d0)
            acc1 += wp.cw_mul(d1, d1)
            acc2 += wp.cw_mul(d2, d2)
            acc3 += wp.cw_mul(d3, d3)
        word = 4 * h
        # words in increasing order, strict decrease: ties go to the lower index
        best, arg = _take(best, arg, acc0, word)
        if word + 1 < n_words:
            best, arg = _take(best, arg, acc1, word + 1)
        if word + 2 < n_words:
            best, arg = _take(best, arg, acc2, word + 2)
        if word + 3 < n_words:
            best, arg = _take(best, arg, acc3, word + 3)
    for i in range(4):
        best_d[c, 4 * g + i] = best[i]
        best_w[c, 4 * g + i] = arg[i]


@wp.kernel
def _chunks_kernel(best_d: wp.array2d(dtype=float), best_w: wp.array2d(dtype=wp.int32),
                   out: wp.array(dtype=wp.int32)):
    # the best of the chunks in chunk (= word) order, strict decrease: ties to the lower index
    i = wp.tid()
    b = best_d[0, i]
    a = best_w[0, i]
    for c in range(1, best_d.shape[0]):
        if best_d[c, i] < b:
            b = best_d[c, i]
            a = best_w[c, i]
    out[i] = a


# ----------------------------------------------------------------------------- host side

def _check_descriptors(X) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2 or X.shape[1] < 1:
        raise ValueError(f"descriptors must be (M, D) with D >= 1, got shape {X.shape}")
    if X.dtype == np.uint8:
        return np.ascontiguousarray(X)
    if not (np.issubdtype(X.dtype, np.floating) or np.issubdtype(X.dtype, np.integer)) or X.dtype == bool:
        raise ValueError(f"descriptors must hold numbers, got dtype {X.dtype}")
    if X.size and (not np.all(np.isfinite(X)) or X.min() < 0 or X.max() > 255 or np.any(X != np.rint(X))):
        raise ValueError("descriptors must be integers in [0, 255] (SIFT's uint8 range)")
    return np.ascontiguousarray(X, dtype=np.uint8)


class WordSearch:
    """Descriptors held on a Warp device, searched against one codebook after another.

    Parameters
    ----------
    descriptors : (M, D) uint8, or integer values in ``[0, 255]`` of any real dtype
    device : str or Device
        A Warp device (``"cpu"``, ``"cuda[:i]"``).

    ``WordSearch(X, device).nearest(W)`` equals :func:`nearest_words`; the
    upload and the k-major copy are made once for all the codebooks.
    """

    def __init__(self, descriptors, device):
        X = _check_descriptors(descriptors)
        dev = resolve_device(device)
        if not dev.is_warp:
            raise ValueError(f"WordSearch runs on a Warp device, not {dev.name} (quantise on the host there)")
        self.device: Device = dev
        self.n, self.dim = int(X.shape[0]), int(X.shape[1])
        self._G = (self.n + 3) // 4
        name = dev.warp_name
        self._XT = wp.empty((self.dim, max(1, self._G)), dtype=wp.vec4, device=name)
        if self.n:
            Xw = wp.array(X, dtype=wp.uint8, device=name)
            wp.launch(_transpose_kernel, dim=(self._G, self.dim), inputs=[Xw, self._XT], device=name)

    def nearest(self, words) -> np.ndarray:
        """Nearest word of every descriptor, ``(M,) int64`` (see the module docstring for ties and precision)."""
        W = np.asarray(words)
        if W.ndim != 2 or W.shape[1] != self.dim or W.shape[0] < 1:
            raise ValueError(f"words must be (K, {self.dim}) with K >= 1, got shape {W.shape}")
        W = np.asarray(W, dtype=np.float32)
        if not np.all(np.isfinite(W)):
            raise ValueError("words contain NaN or inf")
        if self.n == 0:
            return np.zeros(0, np.int64)
        K = W.shape[0]
        H = (K + 3) // 4
        Wp = np.zeros((4 * H, self.dim), np.float32)
        Wp[:K] = W
        # (D, H) vec4: WT[k, h] = W[4h .. 4h + 3, k]
        WT = np.ascontiguousarray(Wp.reshape(H, 4, self.dim).transpose(2, 0, 1))
        chunks = int(min(H, max(1, -(-_TARGET_THREADS // self._G))))
        per_chunk = -(-H // chunks)
        chunks = -(-H // per_chunk)
        name = self.device.warp_name
        WTw = wp.array(WT, dtype=wp.vec4, device=name)
        best_d = wp.empty((chunks, 4 * self._G), dtype=wp.float32, device=name)
        best_w = wp.empty((chunks, 4 * self._G), dtype=wp.int32, device=name)
        wp.launch(_nearest_kernel, dim=chunks * self._G, inputs=[self._XT, WTw, K, per_chunk, best_d, best_w],
                  device=name)
        out = wp.empty(4 * self._G, dtype=wp.int32, device=name)
        wp.launch(_chunks_kernel, dim=4 * self._G, inputs=[best_d, best_w, out], device=name)
        return out.numpy()[: self.n].astype(np.int64)


def nearest_words(descriptors, words, *, device=None) -> np.ndarray:
    """Index of the nearest word (squared Euclidean) of each descriptor, ``(M,) int64``.

    Parameters
    ----------
    descriptors : (M, D) uint8, or integer values in ``[0, 255]``
    words : (K, D) float
    device : str, optional
        A Warp device (``"cpu"``, ``"cuda[:i]"``).

    Ties go to the lower word index; integer-valued words give exact
    distances (module docstring).
    """
    return WordSearch(descriptors, device).nearest(words)
