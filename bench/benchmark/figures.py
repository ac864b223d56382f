"""Figures of the benchmark: the canonical-form gallery (the paper's Fig. 6), precision-recall and timing plots.

gallery
    One row a method, one column a model.  Each form is centred on its
    area-weighted surface centroid, turned onto its principal axes
    (:func:`canonforms.retrieval.pose.pca_rotation`: largest variance drawn
    vertically with its positive third moment pointing down, seen along the
    least-variance axis; the same rule for every form, so rows compare), then
    scaled by its own bounding box to fill the cell with the aspect ratio
    kept.  Forms are therefore drawn at the same size whatever their
    coordinate scale (GPS forms are tiny and long, MDS forms have geodesic
    units).  The box is that of the surface area: in the image plane it spans
    the triangles between the 0.5% and 99.5% area-weighted quantiles of their
    centroids, so that sub-pixel-thin spikes (GPS forms have them) do not
    shrink the rest of the form to a few pixels; what lies beyond is clipped
    at the cell's edge.  The project's rasteriser
    (:func:`canonforms.kernels.raster.render_depth` with ``return_faces``)
    gives, per pixel, the triangle seen; the pixel is shaded by the normal
    interpolated from the area-weighted vertex normals at that point
    (barycentric, Phong-style), with a headlight (light at the camera,
    two-sided Lambert ``|n . v|``) plus a small ambient term.  Rendering runs
    at twice the cell resolution and is box-filtered down (anti-aliased
    silhouettes).  A missing form (``None``), one with NaN or infinite
    vertices, or one of zero extent or zero surface area (collapsed onto a
    point or a curve) gets a hatched "failed" cell.
pr_plot
    Precision at the 20 recall levels 0.05, 0.10, ..., 1.00, one curve a
    method, a band of +- one standard deviation when given (several codebook
    seeds); 16 curves stay apart by colour, line style and marker, the legend
    sits outside the axes.
timing_plot
    Seconds per model per method on a log axis: our measurement beside the
    range the paper reports.

All three write a PNG with matplotlib's Agg backend and return its path.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["gallery", "pr_plot", "timing_plot", "RECALL_LEVELS"]

#: recall levels of the precision-recall curves (the PSB convention of the paper's plots)
RECALL_LEVELS = np.round(np.arange(1, 21) * 0.05, 2)

# ----------------------------------------------------------------------------- gallery look
_SUPERSAMPLE = 2          # render at this multiple of the cell size, box-filter down
_FILL = 0.90              # fraction of the cell spanned by the form's larger bounding-box side
_AREA_TRIM = 0.005        # surface-area share trimmed off each side of the box (thin spikes)
_AMBIENT = 0.18           # ambient share of the shading; the headlight gives the rest
_BASE = np.array([0.78, 0.80, 0.86])   # surface albedo (RGB)
_FAILED_BG = np.array([0.97, 0.91, 0.91])
_FAILED_HATCH = np.array([0.88, 0.72, 0.72])
_GRID = 0.85              # grey of the 1-pixel cell borders
_DPI = 100
_PAD = 6                  # pixels of white around the grid
_MIN_CELL, _MAX_CELL = 16, 1024


# ----------------------------------------------------------------------------- form -> image

def _form_arrays(form):
    """(V, F) of a form, or the reason it cannot be drawn."""
    V = np.asarray(getattr(form, "vertices"), dtype=np.float64)
    F = np.asarray(getattr(form, "faces"))
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        return None, "failed"
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0 or not np.issubdtype(F.dtype, np.integer):
        return None, "failed"
    if F.min() < 0 or F.max() >= V.shape[0]:
        return None, "failed"
    if not np.all(np.isfinite(V)):
        return None, "failed (NaN)"
    return (V, F.astype(np.int64)), None


def _posed(V, F):
    """The form in the render frame: columns (image right, image up, toward the camera).

    Returns the isotropically scaled vertices (for normals), the vertices fitted
    into the rasteriser's view volume (depth squeezed if needed, which keeps
    visibility), or ``None`` for a zero-extent form.
    """
    from canonforms.retrieval.pose import pca_rotation, surface_centroid

    used = np.unique(F)
    Vu = V[used]
    c = surface_centroid(V, F)
    r = np.sqrt(((Vu - c) ** 2).sum(1).max())
    if not np.isfinite(r) or r <= 0.0 or r < 1e-12 * max(1.0, np.abs(c).max()):
        return None
    X = (V - c) / r                                   # unit radius before the moments
    A = 0.5 * np.linalg.norm(np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]), axis=1)
    if not A.sum() > 1e-9:                            # collapsed onto a point or a curve
        return None
    E = pca_rotation(X, F)                            # rows: axes of decreasing variance
    Y = X @ E.T
    # image right = 2nd axis, image down = 1st axis (pca_rotation points it along the positive
    # third moment, the long tail: limbs up and a human's head down; flipped, humans stand),
    # toward the camera = 3rd axis: a proper rotation
    P = np.stack([Y[:, 1], -Y[:, 0], Y[:, 2]], axis=1)
    lo, hi = P[used].min(0), P[used].max(0)
    # in the image plane, the box of the surface area: area-weighted quantiles of the triangle
    # centroids, so that a few sub-pixel-thin spikes (GPS) do not shrink the visible form
    g = P[F].mean(axis=1)
    for k in range(2):
        o = np.argsort(g[:, k])
        cw = np.cumsum(A[o])
        q = np.interp([_AREA_TRIM * cw[-1], (1.0 - _AREA_TRIM) * cw[-1]], cw, g[o, k])
        if q[1] - q[0] > 1e-9:
            # the box of the vertices of the triangles inside the quantiles
            inside = (g[:, k] >= q[0]) & (g[:, k] <= q[1])
            pk = P[F[inside], k]
            lo[k], hi[k] = pk.min(), pk.max()
    ext = hi - lo
    if not ext[:2].max() > 1e-9:
        return None
    P = P - 0.5 * (lo + hi)
    s = 2.0 * _FILL / ext[:2].max()
    P *= s
    Q = P.copy()
    zext = ext[2] * s
    if zext > 1.8:                                    # keep depth inside the view volume
        Q[:, 2] *= 1.8 / zext
    return P, Q


def _vertex_normals(V, F):
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])   # |N| = 2 area
    VN = np.stack([np.bincount(F.ravel(), weights=np.repeat(N[:, k], 3), minlength=len(V))
                   for k in range(3)], axis=1)
    return N, VN


def _shade(P, Q, F, res, device):
    """Shading (res, res) float32 of a posed form (0 on the background) and its coverage mask."""
    from canonforms.kernels.raster import render_depth

    _, faces = render_depth(Q, F, np.array([[0.0, 0.0, 1.0]]), up=np.array([0.0, 1.0, 0.0]),
                            resolution=res, device=device, return_faces=True)
    faces = faces[0]
    cov = faces >= 0
    shade = np.zeros((res, res), np.float32)
    if not cov.any():
        return shade, cov
    rows, cols = np.nonzero(cov)
    t = faces[rows, cols]
    # pixel centres in image coordinates (render_depth's convention)
    x = (-1.0 + (cols + 0.5) * (2.0 / res)).astype(np.float32)
    y = (1.0 - (rows + 0.5) * (2.0 / res)).astype(np.float32)
    FN, VN = _vertex_normals(P, F)
    vnn = np.linalg.norm(VN, axis=1)
    tri = F[t]
    P2 = P[:, :2].astype(np.float32)
    a, b, c = P2[tri[:, 0]], P2[tri[:, 1]], P2[tri[:, 2]]
    # barycentric coordinates of the pixel centre in the projected triangle
    bx, by = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    cx, cy = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    px, py = x - a[:, 0], y - a[:, 1]
    d = bx * cy - cx * by
    ok = np.abs(d) > 1e-20
    dd = np.where(ok, d, np.float32(1.0))
    l1 = np.clip((px * cy - cx * py) / dd, 0.0, 1.0)
    l2 = np.clip((bx * py - px * by) / dd, 0.0, 1.0)
    l0 = np.clip(1.0 - l1 - l2, 0.0, 1.0)
    VN32 = VN.astype(np.float32)
    n = l0[:, None] * VN32[tri[:, 0]] + l1[:, None] * VN32[tri[:, 1]] + l2[:, None] * VN32[tri[:, 2]]
    nn = np.sqrt((n * n).sum(1))
    # where vertex normals cancel (inconsistent winding, a fold), use the face normal
    weak = ~ok | (nn < 1e-3 * vnn[tri].max(1))
    if weak.any():
        fn = FN[t[weak]].astype(np.float32)
        n[weak] = fn
        nn[weak] = np.sqrt((fn * fn).sum(1))
    lam = np.where(nn > 0, np.abs(n[:, 2]) / np.maximum(nn, 1e-30), 1.0)  # headlight along the view
    shade[rows, cols] = _AMBIENT + (1.0 - _AMBIENT) * lam
    return shade, cov


def _cell_image(form, cell_px, device):
    """(cell_px, cell_px, 3) RGB of one cell, and the text to print over it (failed cells)."""
    if form is None:
        return _failed_cell(cell_px), "failed"
    arrays, why = _form_arrays(form)
    if arrays is None:
        return _failed_cell(cell_px), why
    posed = _posed(*arrays)
    if posed is None:
        return _failed_cell(cell_px), "failed (degenerate)"
    P, Q = posed
    ss = _SUPERSAMPLE
    shade, cov = _shade(P, Q, arrays[1], cell_px * ss, device)
    if not cov.any():
        return _failed_cell(cell_px), "failed (degenerate)"
    # box filter: the mean colour of the ss x ss samples (albedo x shade on the surface, white off it)
    s = _box(shade, ss)
    bg = 1.0 - _box(cov.astype(np.float32), ss)
    return s[..., None] * _BASE[None, None] + bg[..., None], None


def _box(a, ss):
    """Mean of each ss x ss block (strided sums: much faster than a reshaped multi-axis sum)."""
    out = np.zeros((a.shape[0] // ss, a.shape[1] // ss), np.float32)
    for i in range(ss):
        for j in range(ss):
            out += a[i::ss, j::ss]
    return out * np.float32(1.0 / (ss * ss))


def _failed_cell(cell_px):
    img = np.empty((cell_px, cell_px, 3))
    img[:] = _FAILED_BG
    r, c = np.mgrid[:cell_px, :cell_px]
    step = max(6, cell_px // 12)
    img[((r + c) % step) < max(1, step // 5)] = _FAILED_HATCH
    return img


# ----------------------------------------------------------------------------- gallery layout

def _text_size(text, fontsize):
    """Width and height in pixels of a one-line label rendered by Agg at _DPI."""
    from matplotlib.backends.backend_agg import RendererAgg
    from matplotlib.font_manager import FontProperties

    w, h, d = RendererAgg(1, 1, _DPI).get_text_width_height_descent(
        text, FontProperties(size=fontsize), ismath=False)
    return w, h


def _layout(row_labels, col_labels, cell_px):
    """Pixel layout of the gallery PNG.

    Returns a dict: ``left``/``top`` (pixels before the first cell column/row),
    ``width``/``height`` of the PNG (``left + n_cols cell_px + pad`` by
    ``top + n_rows cell_px + pad``), ``fontsize`` (points) and ``rotate``
    (column labels drawn vertically when they would not fit a cell's width).
    """
    fs = float(np.clip(cell_px / 14.0, 6.0, 14.0))
    rw = max(_text_size(s, fs)[0] for s in row_labels) if row_labels else 0
    cw = [_text_size(s, fs) for s in col_labels]
    rotate = max(w for w, _ in cw) > 0.95 * cell_px
    left = int(math.ceil(rw)) + 2 * _PAD
    top = int(math.ceil(max(w for w, _ in cw) if rotate else max(h for _, h in cw))) + 2 * _PAD
    width = left + len(col_labels) * cell_px + _PAD
    height = top + len(row_labels) * cell_px + _PAD
    return {"left": left, "top": top, "width": width, "height": height, "fontsize": fs, "rotate": rotate}


def _check_gallery_args(rows, col_labels, cell_px):
    if isinstance(cell_px, (bool, np.bool_)) or not isinstance(cell_px, (int, np.integer)):
        raise ValueError(f"cell_px must be an int, got {cell_px!r}")
    if not _MIN_CELL <= cell_px <= _MAX_CELL:
        raise ValueError(f"cell_px must be in {_MIN_CELL}..{_MAX_CELL}, got {cell_px}")
    rows = list(rows) if rows is not None else []
    if not rows:
        raise ValueError("gallery needs at least one row (row_label, forms)")
    labels, grid = [], []
    for i, row in enumerate(rows):
        if not (isinstance(row, (tuple, list)) and len(row) == 2):
            raise ValueError(f"row {i} must be a (row_label, list of forms) pair, got {type(row).__name__}")
        label, forms = row
        try:
            forms = list(forms)
        except TypeError:
            raise ValueError(f"row {label!r}: forms must be a list of Mesh or None, got {type(forms).__name__}") from None
        for j, f in enumerate(forms):
            if f is not None and not (hasattr(f, "vertices") and hasattr(f, "faces")):
                raise ValueError(f"row {label!r} column {j}: expected a Mesh or None, got {type(f).__name__}")
        labels.append(str(label))
        grid.append(forms)
    n = len(grid[0])
    if n == 0:
        raise ValueError(f"row {labels[0]!r} has no forms; every row needs one form (or None) a column")
    for label, forms in zip(labels, grid):
        if len(forms) != n:
            raise ValueError(f"row {label!r} has {len(forms)} forms, the first row {n}: rows must have equal length")
    if col_labels is None:
        col_labels = []
        for j in range(n):
            names = [getattr(g[j], "name", "") for g in grid if g[j] is not None]
            col_labels.append(next((s for s in names if s), str(j + 1)))
    else:
        col_labels = [str(s) for s in col_labels]
        if len(col_labels) != n:
            raise ValueError(f"col_labels has {len(col_labels)} labels for {n} columns")
    return labels, grid, col_labels


def gallery(rows, path, *, col_labels=None, cell_px=160, device="cpu") -> Path:
    """Shaded canonical forms, one row a method and one column a model (the paper's Fig. 6).

    Parameters
    ----------
    rows : list of (str, list of Mesh or None)
        Row label (the method) and one form a column; ``None`` marks a form
        that failed.  Every row has the same number of columns.
    path : str or Path
        PNG to write (parent folders are created).
    col_labels : list of str, optional
        Column titles (the model or its class); default: the first non-empty
        ``Mesh.name`` of each column, else the column number.
    cell_px : int
        Side of one cell in pixels (16..1024).
    device : str
        Where the rasteriser runs (``"cpu"``, ``"cuda[:i]"``, ``"opencl[:i]"``).

    Returns
    -------
    Path
        ``path``.  The PNG is ``left + n_cols cell_px + 6`` by
        ``top + n_rows cell_px + 6`` pixels, ``left`` and ``top`` fitted to the
        labels; white background, 1-pixel grey cell borders.

    Raises
    ------
    ValueError
        No rows, a row without forms, rows of unequal length, ``col_labels`` of
        the wrong length, an entry that is neither a mesh nor None, a bad
        ``cell_px``.

    Notes
    -----
    Normalisation, pose and shading are described in the module docstring.  A
    form's cell never depends on the other forms (each is scaled by its own
    bounding box), so cells can be compared for shape, not for size.
    """
    plt = _pyplot()
    from tqdm.auto import tqdm

    labels, grid, col_labels = _check_gallery_args(rows, col_labels, cell_px)
    lay = _layout(labels, col_labels, cell_px)
    left, top = lay["left"], lay["top"]
    canvas = np.ones((lay["height"], lay["width"], 3), np.float32)
    notes = []
    cells = [(i, j) for i in range(len(grid)) for j in range(len(col_labels))]
    for i, j in tqdm(cells, desc="gallery", unit="cell", leave=False, disable=len(cells) < 20, mininterval=1.0):
        img, note = _cell_image(grid[i][j], cell_px, device)
        r0, c0 = top + i * cell_px, left + j * cell_px
        canvas[r0:r0 + cell_px, c0:c0 + cell_px] = img
        if note:
            notes.append((r0 + cell_px / 2, c0 + cell_px / 2, note))
    # cell borders
    gh, gw = len(grid) * cell_px, len(col_labels) * cell_px
    for i in range(len(grid) + 1):
        r = min(top + i * cell_px, top + gh - 1) if i else top
        canvas[r, left:left + gw] = _GRID
    for j in range(len(col_labels) + 1):
        c = min(left + j * cell_px, left + gw - 1) if j else left
        canvas[top:top + gh, c] = _GRID

    # the labels are drawn by Agg on a transparent figure of the PNG's size and composited over
    # the bitmap (which is never resampled)
    fig = plt.figure(figsize=(lay["width"] / _DPI, lay["height"] / _DPI), dpi=_DPI)
    try:
        fig.patch.set_alpha(0.0)
        ax = fig.add_axes([0, 0, 1, 1])
        ax.patch.set_alpha(0.0)
        ax.set_xlim(0, lay["width"])
        ax.set_ylim(lay["height"], 0)
        ax.axis("off")
        fs = lay["fontsize"]
        for i, s in enumerate(labels):
            ax.text(left - _PAD, top + (i + 0.5) * cell_px, s, ha="right", va="center", fontsize=fs)
        for j, s in enumerate(col_labels):
            x = left + (j + 0.5) * cell_px
            if lay["rotate"]:
                ax.text(x, top - _PAD, s, ha="center", va="bottom", rotation=90, fontsize=fs)
            else:
                ax.text(x, top - _PAD, s, ha="center", va="bottom", fontsize=fs)
        for y, x, note in notes:
            ax.text(x, y, note.replace(" (", "\n("), ha="center", va="center", color="#8b1a1a",
                    fontsize=fs, fontweight="bold")
        fig.canvas.draw()
        text = np.asarray(fig.canvas.buffer_rgba())
    finally:
        plt.close(fig)
    if text.shape[:2] != canvas.shape[:2]:  # figure sizes round to whole pixels
        raise RuntimeError(f"label layer is {text.shape[:2]}, the gallery {canvas.shape[:2]}")
    alpha = text[..., 3:4].astype(np.float32) / 255.0
    out = canvas * (1.0 - alpha) + (text[..., :3].astype(np.float32) / 255.0) * alpha
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.rint(np.clip(out, 0.0, 1.0) * 255).astype(np.uint8), "RGB").save(path, format="PNG")
    return path


# ----------------------------------------------------------------------------- matplotlib

def _pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_figure(fig, path) -> Path:
    """Lay out ``fig`` and write it to ``path`` as a PNG (parent folders created)."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, format="png", bbox_inches="tight")
    return path


# ----------------------------------------------------------------------------- precision-recall

_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
            "#7f7f7f", "#bcbd22", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd"]
_STYLES = ["-", "--", "-.", ":"]
_MARKERS = ["o", "s", "^", "v", "D", "P", "X", "*", "<", ">", "h", "p", "d", "8", "H", "+"]


def _curve(label, value):
    n = len(RECALL_LEVELS)
    if isinstance(value, tuple) and any(np.ndim(v) >= 1 for v in value):  # (mean, sd), not 20 floats
        if len(value) != 2:
            raise ValueError(f"curve {label!r}: a tuple must be (mean, sd), got {len(value)} items")
        mean, sd = (np.asarray(v, dtype=np.float64) for v in value)
    else:
        mean, sd = np.asarray(value, dtype=np.float64), None
    for what, a in (("precision", mean), ("sd", sd)):
        if a is None:
            continue
        if a.shape != (n,):
            raise ValueError(f"curve {label!r}: {what} must have {n} values (recall 0.05..1), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"curve {label!r}: {what} contains NaN or inf")
    if mean.min() < -1e-9 or mean.max() > 1 + 1e-9:
        raise ValueError(f"curve {label!r}: precision must lie in [0, 1], got {mean.min():.3g}..{mean.max():.3g}")
    if sd is not None and sd.min() < 0:
        raise ValueError(f"curve {label!r}: sd must be non-negative")
    return mean, sd


def pr_plot(curves, path, *, title="") -> Path:
    """Precision-recall curves of the methods under one framework on one data set.

    Parameters
    ----------
    curves : dict
        ``{label: precision}`` with precision a length-20 array at
        :data:`RECALL_LEVELS`, or ``{label: (mean, sd)}`` (several codebook
        seeds): the mean is drawn with a band of +- sd, clipped to [0, 1].
        Up to 16 curves have unique colour/line-style/marker combinations
        (the cycle repeats after that).
    path : str or Path
        PNG to write.
    title : str

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        No curves, an array of the wrong length, NaN, precision outside
        [0, 1], a negative sd.
    """
    plt = _pyplot()

    if not isinstance(curves, dict) or not curves:
        raise ValueError("pr_plot needs a non-empty dict {label: precision or (mean, sd)}")
    data = [(str(k), *_curve(k, v)) for k, v in curves.items()]
    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=_DPI)
    try:
        for i, (label, mean, sd) in enumerate(data):
            colour = _COLOURS[i % len(_COLOURS)]
            ax.plot(RECALL_LEVELS, mean, color=colour, ls=_STYLES[i % len(_STYLES)],
                    marker=_MARKERS[i % len(_MARKERS)], markevery=(i % 3, 3), ms=4.5, lw=1.6, label=label)
            if sd is not None and np.any(sd > 0):
                ax.fill_between(RECALL_LEVELS, np.clip(mean - sd, 0, 1), np.clip(mean + sd, 0, 1),
                                color=colour, alpha=0.12, lw=0)
        ax.set_xlim(0.0, 1.02)
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel("recall")
        ax.set_ylabel("precision")
        ax.grid(True, alpha=0.3)
        if title:
            ax.set_title(title)
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False,
                  ncol=1 if len(data) <= 20 else 2)
        return _save_figure(fig, path)
    finally:
        plt.close(fig)


# ----------------------------------------------------------------------------- timing

def _seconds(label, v):
    if v is None:
        return None
    x = float(v)
    if math.isnan(x):
        return None
    if not math.isfinite(x) or x <= 0:
        raise ValueError(f"ours[{label!r}] must be positive seconds (or None), got {v!r}")
    return x


def timing_plot(ours, paper, path, *, title="") -> Path:
    """Seconds per model per method, ours beside the paper's range, on a log axis.

    Parameters
    ----------
    ours : dict
        ``{method_label: seconds per model}``; ``None`` or NaN (a method that
        failed everywhere) is printed as "n/a".
    paper : dict
        ``{method_label: (lo, hi)}`` seconds the paper reports (``lo == hi``
        for a single figure); drawn as a bar from ``lo`` to ``hi``.
    path : str or Path
        PNG to write.
    title : str

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Both dicts empty, a non-positive time, ``lo > hi``.
    """
    plt = _pyplot()

    if not isinstance(ours, dict) or not isinstance(paper, dict):
        raise ValueError("timing_plot needs dicts: ours {label: seconds}, paper {label: (lo, hi)}")
    if not ours and not paper:
        raise ValueError("timing_plot needs at least one method in ours or paper")
    mine = {str(k): _seconds(k, v) for k, v in ours.items()}
    theirs = {}
    for k, v in paper.items():
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(f"paper[{k!r}] must be (lo, hi) seconds, got {v!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi <= 0:
            raise ValueError(f"paper[{k!r}] must be positive seconds, got {v!r}")
        if lo > hi:
            raise ValueError(f"paper[{k!r}]: lo {lo} > hi {hi}")
        theirs[str(k)] = (lo, hi)
    labels = list(mine) + [k for k in theirs if k not in mine]
    values = [x for x in mine.values() if x is not None] + [x for lh in theirs.values() for x in lh]
    if not values:
        raise ValueError("timing_plot: no method has a time to draw")
    vmin, vmax = min(values), max(values)
    lo_lim, hi_lim = 10 ** math.floor(math.log10(vmin) - 0.3), 10 ** math.ceil(math.log10(vmax) + 0.6)

    n = len(labels)
    fig, ax = plt.subplots(figsize=(7.5, 1.2 + 0.34 * n), dpi=_DPI)
    try:
        y = np.arange(n)
        named = set()  # legend entries already given

        def once(name):
            if name in named:
                return None
            named.add(name)
            return name

        for i, k in enumerate(labels):
            s = mine.get(k)
            if s is not None:
                ax.barh(i - 0.18, s - lo_lim, left=lo_lim, height=0.34, color="#3182bd", label=once("ours"))
                ax.text(s * 1.08, i - 0.18, f"{s:.3g} s", va="center", fontsize=7)
            elif k in mine:
                ax.text(lo_lim * 1.15, i - 0.18, "n/a", va="center", fontsize=7, color="#8b1a1a")
            if k in theirs:
                lo, hi = theirs[k]
                if hi > lo:
                    ax.barh(i + 0.18, hi - lo, left=lo, height=0.34, color="#fdae6b", edgecolor="#e6550d",
                            hatch="///", label=once("paper (range)"))
                else:
                    ax.plot([lo], [i + 0.18], marker="D", color="#e6550d", ms=6, ls="none",
                            label=once("paper (range)"))
        ax.set_xscale("log")
        ax.set_xlim(lo_lim, hi_lim)
        ax.set_yticks(y)
        ax.set_yticklabels(labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel("seconds per model (log scale)")
        ax.grid(True, axis="x", which="major", alpha=0.3)
        if title:
            ax.set_title(title)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
        return _save_figure(fig, path)
    finally:
        plt.close(fig)


# ----------------------------------------------------------------------------- command line

def _one_model_a_class(ds):
    labels = np.asarray(ds.labels)
    cols = [int(np.flatnonzero(labels == c)[0]) for c in dict.fromkeys(labels)]
    return cols, [str(labels[i]) for i in cols]


def _main(argv=None):
    """``--sample PNG``: the docs gallery (one model a class of the built-in set under a few rows);
    ``--time``: seconds (wall and CPU) of a 16-row gallery of the set's originals."""
    import argparse
    import tempfile
    import time

    from canonforms.canon import METHODS, canonical_form
    from canonforms.retrieval.datasets import load_dataset

    ap = argparse.ArgumentParser(description=_main.__doc__)
    ap.add_argument("--sample", type=Path, help="write the sample gallery here")
    ap.add_argument("--methods", default="original,classic_mds,gps,ls_mds,lian")
    ap.add_argument("--time", action="store_true", help="time a 16 x 17 gallery")
    ap.add_argument("--cell-px", type=int, default=120)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    ds = load_dataset("synthetic", progress=False)
    cols, col_labels = _one_model_a_class(ds)
    if args.sample:
        from tqdm.auto import tqdm

        rows = []
        for key in args.methods.split(","):
            forms = []
            for i in tqdm(cols, desc=key, leave=False):
                try:
                    forms.append(canonical_form(ds.meshes[i], key, device=args.device))
                except Exception as e:  # a failed form is a failed cell, as in the benchmark
                    print(f"{key} on {col_labels[len(forms)]}: {type(e).__name__}: {e}")
                    forms.append(None)
            rows.append((METHODS[key].label, forms))
        print(gallery(rows, args.sample, col_labels=col_labels, cell_px=args.cell_px, device=args.device))
    if args.time:
        forms = [ds.meshes[i] for i in cols]
        tmp = Path(tempfile.gettempdir())
        gallery([("warm-up", forms[:1])], tmp / "canonforms_gallery_warmup.png", device=args.device)
        rows = [(f"row {k}", forms) for k in range(16)]
        t, c = time.perf_counter(), time.process_time()
        out = gallery(rows, tmp / "canonforms_gallery_time.png", col_labels=col_labels, device=args.device)
        print(f"16 x {len(forms)} cells of {forms[0].vertices.shape[0]} vertices at 160 px on {args.device}: "
              f"wall {time.perf_counter() - t:.1f} s, CPU {time.process_time() - c:.1f} s ({out})")


if __name__ == "__main__":
    _main()
