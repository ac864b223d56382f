"""Which data sets a run covers: ``--dataset`` specs, loading, and ``--limit``'s stratified subset.

Spec syntax (comma-separated, several in one run):

``synthetic`` / ``synthetic_humans``
    the built-in sets; ``synthetic+noise`` / ``synthetic_humans+topo_noise``
    their variants (``--variant`` sets the variant of every built-in spec
    without one).
``PATH``
    a folder of meshes, layout from ``--layout`` or detected.
``LAYOUT:PATH``
    a folder with its layout named, e.g. ``tosca:/data/TOSCA``,
    ``shrec14:/data/SHREC14/Real`` (layouts: :data:`canonforms.retrieval.datasets.LAYOUTS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DatasetSpec", "parse_specs", "load", "stratified_limit"]

BUILTIN = ("synthetic", "synthetic_humans")
VARIANTS = ("noise", "topo_noise")


@dataclass(frozen=True)
class DatasetSpec:
    name: str  # built-in name or folder path
    variant: str | None = None
    layout: str | None = None

    @property
    def builtin(self) -> bool:
        return self.name in BUILTIN

    @property
    def label(self) -> str:
        """Folder-safe name of the data set in the outputs."""
        if self.builtin:
            return self.name + (f"_{self.variant}" if self.variant else "")
        from pathlib import Path

        stem = Path(self.name).resolve().name or "folder"
        return "".join(c if c.isalnum() or c in "-_" else "_" for c in stem) + (
            f"_{self.layout}" if self.layout else "") + (f"_{self.variant}" if self.variant else "")


def parse_specs(text: str, *, variant: str | None = None, layout: str | None = None) -> list:
    """``--dataset`` text -> list of :class:`DatasetSpec` (see the module notes)."""
    from canonforms.retrieval.datasets import LAYOUTS

    specs = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        lay, var, name = layout, None, item
        head, sep, tail = item.partition(":")
        if sep and head in LAYOUTS:
            lay, name = head, tail
        if name.split("+")[0] in BUILTIN:
            name, _, var = name.partition("+")
            var = var or variant
            if lay not in (None, layout):
                raise SystemExit(f"--dataset {item!r}: a layout applies to folders, not the built-in {name}")
            lay = None
            if var is not None and var not in VARIANTS:
                raise SystemExit(f"--dataset {item!r}: variant must be one of {VARIANTS}, got {var!r}")
        elif lay is not None and lay not in LAYOUTS:
            raise SystemExit(f"--layout {lay!r}: must be one of {LAYOUTS}")
        specs.append(DatasetSpec(name, var, lay))
    if not specs:
        raise SystemExit("--dataset names no data set")
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise SystemExit(f"--dataset names a data set twice: {labels}")
    return specs


def load(spec: DatasetSpec, *, size=None, n_vertices=None, progress=True, jobs: int = 1):
    """Load one data set; a built-in set generates the models its cache lacks in ``jobs`` processes."""
    from canonforms.retrieval import load_dataset

    kw = {"jobs": jobs} if spec.builtin else {}
    if spec.variant:
        kw["variant"] = spec.variant
    if spec.builtin and size is not None:
        kw["size"] = size
    if n_vertices:
        kw["n_vertices"] = n_vertices
    if spec.layout:
        kw["layout"] = spec.layout
    return load_dataset(spec.name, progress=progress, **kw)


def stratified_limit(labels, n: int) -> np.ndarray:
    """Indices of ``n`` models spread over the classes, each kept class with >= 2 models where possible.

    Classes are taken in order of first appearance, ``min(#classes, n // 2)``
    of them evenly spaced; the ``n`` models are dealt round-robin over them
    (the first models of each class first) so class sizes differ by at most
    one and no class gets fewer than two unless a class has only one model
    or ``n < 2``.  Returns sorted indices into the data set.
    """
    labels = np.asarray(labels)
    if n <= 0:
        raise SystemExit(f"--limit must be positive, got {n}")
    if n >= labels.size:
        return np.arange(labels.size)
    order = list(dict.fromkeys(labels.tolist()))
    k = max(1, min(len(order), n // 2))
    picked = [order[int(j)] for j in np.linspace(0, len(order) - 1, k).round().astype(int)]
    picked = list(dict.fromkeys(picked))
    members = {c: list(np.nonzero(labels == c)[0]) for c in picked}
    sel = []
    while len(sel) < n and any(members.values()):
        for c in picked:
            if members[c] and len(sel) < n:
                sel.append(members[c].pop(0))
    return np.sort(np.asarray(sel, dtype=np.int64))
