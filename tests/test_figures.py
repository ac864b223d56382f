"""Benchmark figures (bench/benchmark/figures.py): gallery cells, shading, plots, bad input.

Images are read back from the PNGs and measured: the size follows the
documented layout, each cell lies where the layout says, a form fills its
cell whatever its coordinate scale, shading varies over a sphere.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from benchmark import figures  # noqa: E402
from benchmark.figures import RECALL_LEVELS, gallery, pr_plot, timing_plot  # noqa: E402
from canonforms.canon import Mesh  # noqa: E402
from canonforms.canon.meshops import icosphere  # noqa: E402
from conftest import BACKENDS  # noqa: E402

#: gallery tests that do not take the device fixture render on the first test backend
#: (the GPU box's Warp has no CPU compiler)
HOST = BACKENDS[0]


def read_png(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(str(path))
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    return img[..., :3].astype(np.float64)


def cell(img, lay, i, j, cell_px, inset=3):
    r0, c0 = lay["top"] + i * cell_px, lay["left"] + j * cell_px
    return img[r0 + inset:r0 + cell_px - inset, c0 + inset:c0 + cell_px - inset]


def coverage(c):
    """Fraction of a cell's pixels that are not white background."""
    return float((c.min(axis=2) < 0.97).mean())


def humanoid(scale=1.0):
    """A long, thin closed shape (three ellipsoids along one axis), GPS-like when scaled down."""
    V, F = icosphere(3)
    parts = []
    for k, (cz, r) in enumerate([(-1.2, (0.25, 0.2, 0.6)), (0.0, (0.35, 0.25, 0.6)), (1.0, (0.2, 0.2, 0.35))]):
        parts.append((V * r + [0.0, 0.0, cz], F + k * len(V)))
    return Mesh(np.vstack([p[0] for p in parts]) * scale, np.vstack([p[1] for p in parts]))


def test_size_follows_layout_and_failed_cell_is_drawn(tmp_path, device):
    V, F = icosphere(2)
    sph = Mesh(V, F, name="ball")
    rows = [("Original", [sph, None, sph]), ("GPS", [sph, sph, None])]
    for cell_px in (40, 64):
        p = gallery(rows, tmp_path / f"g{cell_px}.png", col_labels=["a", "b", "c"], cell_px=cell_px,
                    device=device)
        assert p == tmp_path / f"g{cell_px}.png" and p.exists()
        img = read_png(p)
        lay = figures._layout(["Original", "GPS"], ["a", "b", "c"], cell_px)
        assert img.shape[:2] == (lay["height"], lay["width"])
        assert lay["width"] >= 3 * cell_px and lay["height"] >= 2 * cell_px
        # the failed cells: the hatched pink fill (no white, red dominant), not a form
        for i, j in [(0, 1), (1, 2)]:
            c = cell(img, lay, i, j, cell_px)
            assert coverage(c) > 0.99
            assert (c[..., 0] - c[..., 2]).mean() > 0.03
        # the forms: grey-blue shaded pixels on white
        for i, j in [(0, 0), (0, 2), (1, 0), (1, 1)]:
            c = cell(img, lay, i, j, cell_px)
            assert 0.4 < coverage(c) < 0.95
            fg = c[c.min(axis=2) < 0.97]
            assert (fg[:, 2] - fg[:, 0]).mean() > 0.0
    # a bigger cell size adds exactly n_cols (n_rows) times the difference
    a, b = read_png(tmp_path / "g40.png"), read_png(tmp_path / "g64.png")
    assert b.shape[1] - a.shape[1] == 3 * 24 and b.shape[0] - a.shape[0] == 2 * 24


def test_tiny_form_fills_its_cell(tmp_path, device):
    """A GPS-like form at 1e-3 scale fills its cell like the unit-scale copy (not a few pixels)."""
    big, tiny = humanoid(1.0), humanoid(1e-3)
    far = Mesh(np.asarray(tiny.vertices) + [3e-3, -5e-4, 1e-3], tiny.faces)  # off-centre too
    p = gallery([("x", [big, tiny, far])], tmp_path / "t.png", col_labels=["1", "1e-3", "moved"], cell_px=96,
                device=device)
    img = read_png(p)
    lay = figures._layout(["x"], ["1", "1e-3", "moved"], 96)
    cov = [coverage(cell(img, lay, 0, j, 96)) for j in range(3)]
    assert cov[0] > 0.1  # a long thin shape: about a third of the cell wide, all of its height
    assert abs(cov[1] - cov[0]) < 0.02 * cov[0] + 0.005 and abs(cov[2] - cov[0]) < 0.02 * cov[0] + 0.005
    # its bounding box spans about _FILL of the cell along the long side
    mask = cell(img, lay, 0, 1, 96, inset=1).min(axis=2) < 0.97
    rows = np.flatnonzero(mask.any(axis=1))
    assert rows.size and (rows[-1] - rows[0] + 1) > 0.8 * 94


def test_shading_varies_over_a_sphere(tmp_path, device):
    """Headlight Lambert: bright where the sphere faces the camera, dark at the rim, smooth between."""
    V, F = icosphere(4)
    p = gallery([("s", [Mesh(V, F)])], tmp_path / "s.png", col_labels=["s"], cell_px=128, device=device)
    img = read_png(p)
    lay = figures._layout(["s"], ["s"], 128)
    c = cell(img, lay, 0, 0, 128, inset=0)
    fg = c.min(axis=2) < 0.97
    lum = c.mean(axis=2)
    rr, cc = np.nonzero(fg)
    centre = np.array([rr.mean(), cc.mean()])
    radius = np.sqrt(fg.sum() / np.pi)
    dist = np.hypot(rr - centre[0], cc - centre[1]) / radius
    inner, outer = lum[rr[dist < 0.3], cc[dist < 0.3]], lum[rr[(dist > 0.85) & (dist < 0.95)],
                                                           cc[(dist > 0.85) & (dist < 0.95)]]
    assert inner.mean() > outer.mean() + 0.2  # not a flat silhouette
    assert np.unique(np.round(lum[fg], 2)).size > 20  # many grey levels, not a few facets
    # brightness falls monotonically with the distance from the centre (Lambert on a sphere)
    bins = [lum[rr[(dist >= a) & (dist < a + 0.15)], cc[(dist >= a) & (dist < a + 0.15)]].mean()
            for a in (0.0, 0.3, 0.6, 0.8)]
    assert all(x > y for x, y in zip(bins, bins[1:]))


def test_degenerate_forms_are_failed_cells(tmp_path):
    V, F = icosphere(2)
    nan = SimpleNamespace(vertices=np.where(np.arange(len(V))[:, None] == 3, np.nan, V), faces=F)
    point = SimpleNamespace(vertices=np.zeros_like(V), faces=F)
    line = SimpleNamespace(vertices=np.outer(np.linspace(0, 1, len(V)), [0.0, 0.0, 1.0]), faces=F)
    rows = [("r", [nan, point, line, Mesh(V, F)])]
    p = gallery(rows, tmp_path / "d.png", col_labels=list("abcd"), cell_px=48, device=HOST)
    img = read_png(p)
    lay = figures._layout(["r"], list("abcd"), 48)
    for j in range(3):
        c = cell(img, lay, 0, j, 48)
        assert coverage(c) > 0.99 and (c[..., 0] - c[..., 2]).mean() > 0.03, f"column {j} not a failed cell"
    assert coverage(cell(img, lay, 0, 3, 48)) < 0.9


def test_default_column_labels_and_long_labels(tmp_path):
    V, F = icosphere(1)
    rows = [("a method with a long name", [Mesh(V, F, name="centaur_0"), None])]
    p = gallery(rows, tmp_path / "l.png", cell_px=32, device=HOST)
    lay = figures._layout(["a method with a long name"], ["centaur_0", "2"], 32)
    assert lay["rotate"] and lay["top"] > 32  # long titles turn vertical instead of overlapping
    assert read_png(p).shape[:2] == (lay["height"], lay["width"])


@pytest.mark.parametrize(
    "rows, kwargs, match",
    [
        ([], {}, "at least one row"),
        ([("a", [])], {}, "no forms"),
        ([("a", [None, None]), ("b", [None])], {}, "equal length"),
        ([("a", [None])], {"col_labels": ["x", "y"]}, "col_labels"),
        ([("a", [np.zeros(3)])], {}, "Mesh or None"),
        ([("a", [None])], {"cell_px": 4}, "cell_px"),
        ([("a", [None])], {"cell_px": 64.0}, "cell_px"),
        (["a"], {}, "pair"),
        ([("a", 3)], {}, "forms must be a list"),
    ],
)
def test_gallery_bad_input(tmp_path, rows, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gallery(rows, tmp_path / "x.png", device=HOST, **kwargs)
    assert not (tmp_path / "x.png").exists()


def test_pr_plot_16_methods_with_bands(tmp_path):
    rng = np.random.default_rng(0)
    curves = {}
    for k in range(16):
        mean = np.clip(np.linspace(0.9, 0.1, 20) * (0.5 + k / 32) + 0.05, 0, 1)
        curves[f"method {k}"] = (mean, rng.uniform(0, 0.05, 20)) if k % 2 else mean
    curves["a tuple of floats"] = tuple(np.linspace(1.0, 0.0, 20))  # a plain curve, not (mean, sd)
    p = pr_plot(curves, tmp_path / "pr.png", title="CM-BOF on synthetic")
    img = read_png(p)
    assert img.shape[0] > 300 and img.shape[1] > 500
    assert np.unique((img * 255).astype(int).reshape(-1, 3), axis=0).shape[0] > 50  # colours drawn
    # all 16 (colour, style, marker) combinations distinct
    combos = {(figures._COLOURS[i % 16], figures._STYLES[i % 4], figures._MARKERS[i % 16]) for i in range(16)}
    assert len(combos) == 16 and len(set(figures._COLOURS)) == 16


@pytest.mark.parametrize(
    "curves, match",
    [
        ({}, "non-empty"),
        ({"a": np.ones(19)}, "20 values"),
        ({"a": np.full(20, np.nan)}, "NaN"),
        ({"a": np.full(20, 1.5)}, r"\[0, 1\]"),
        ({"a": (np.ones(20), -np.ones(20))}, "non-negative"),
        ({"a": (np.ones(20), np.ones(3))}, "sd must have"),
        ({"a": (np.ones(20),)}, "mean, sd"),
    ],
)
def test_pr_plot_bad_input(tmp_path, curves, match):
    with pytest.raises(ValueError, match=match):
        pr_plot(curves, tmp_path / "x.png")


def test_timing_plot(tmp_path):
    ours = {"Classic MDS": 0.8, "GPS": 0.05, "Lian et al.": 12.0, "Skeleton": None}
    paper = {"Classic MDS": (1.0, 5.0), "GPS": (0.3, 0.3), "Yusuf": (20.0, 60.0)}
    p = timing_plot(ours, paper, tmp_path / "t.png", title="Table 7")
    img = read_png(p)
    assert img.shape[0] > 150 and img.shape[1] > 500
    assert RECALL_LEVELS.shape == (20,) and RECALL_LEVELS[0] == 0.05 and RECALL_LEVELS[-1] == 1.0


@pytest.mark.parametrize(
    "ours, paper, match",
    [
        ({}, {}, "at least one"),
        ({"a": 0.0}, {}, "positive"),
        ({"a": -1.0}, {}, "positive"),
        ({}, {"a": (2.0, 1.0)}, "lo"),
        ({}, {"a": 3.0}, r"\(lo, hi\)"),
        ({"a": None}, {}, "no method has a time"),
        ([1.0], {}, "dicts"),
    ],
)
def test_timing_plot_bad_input(tmp_path, ours, paper, match):
    with pytest.raises(ValueError, match=match):
        timing_plot(ours, paper, tmp_path / "x.png")
