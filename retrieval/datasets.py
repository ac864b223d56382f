"""Data sets: the built-in ``synthetic`` set and loaders for the real benchmarks' folder layouts.

A :class:`Dataset` is a list of :class:`~canonforms.canon.Mesh` with one class
label per mesh (optionally subject and pose tags) and the list of files that
did not load, each with the reason: a loader never drops a file silently.

``load_dataset("synthetic")`` (the default, no download), ``load_dataset("synthetic_humans")`` or
``load_dataset("/path/to/folder", layout=...)`` for

===========  ==========================================================
layout       folder contents
===========  ==========================================================
``psb``      meshes (any depth) + a PSB ``.cla`` class file
``tosca``    ``<class><number>.mat|.off|.vert+.tri`` (class from the name)
``faust``    ``tr_reg_NNN.ply`` / ``tr_scan_NNN.ply`` (subject = id // 10)
``shrec07``  SHREC'07 watertight: ``1.off`` .. ``400.off``
``shrec11``  SHREC'11 non-rigid: ``T<id>.off`` + ``.cla``
``shrec14``  SHREC'14 humans: ``Data/<id>.obj`` + ``.cla``
``shrec15``  SHREC'15 non-rigid: ``T<id>.off`` + ``.cla``
===========  ==========================================================

Each loader's docstring gives the exact layout it expects.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..canon.io import MESH_SUFFIXES, load_mesh, save_mesh
from ..canon.mesh import Mesh
from . import synthetic as _synthetic
from .psb import read_cla, write_cla

__all__ = [
    "Dataset",
    "load_dataset",
    "load_synthetic",
    "load_synthetic_humans",
    "BUILTIN",
    "load_psb_folder",
    "load_tosca",
    "load_faust",
    "load_shrec",
    "LAYOUTS",
    "SHREC07_CLASSES",
]

LAYOUTS = ("psb", "tosca", "faust", "shrec07", "shrec11", "shrec14", "shrec15")

#: SHREC'07 watertight track: 20 classes of 20 consecutive models (1-20, 21-40, ...), in this order.
SHREC07_CLASSES = (
    "human", "cup", "glasses", "airplane", "ant", "chair", "octopus", "table", "teddy", "hand",
    "plier", "fish", "bird", "spring", "armadillo", "bust", "mechanic", "bearing", "vase", "fourleg",
)


# ---------------------------------------------------------------------------
# the container
# ---------------------------------------------------------------------------
def _ro_array(values, dtype=None) -> np.ndarray:
    a = np.array(values, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Dataset:
    """Meshes with class labels, optional subject/pose tags, and the files that failed to load.

    Parameters
    ----------
    name : str
    meshes : sequence of Mesh
    labels : (N,) array_like of str
        Class name of each mesh.
    subjects : (N,) array_like of str, optional
        Body/subject identifier, unique across classes (``"humanoid_s0"``, FAUST ``"3"``).
    poses : (N,) array_like of int, optional
    failures : list of (path, reason)
        Files that did not load and why.
    info : dict
        Where the data came from (folder, layout, generator parameters).

    Raises
    ------
    ValueError
        If the lengths of ``meshes``, ``labels``, ``subjects``, ``poses`` differ
        or an entry of ``meshes`` is not a :class:`Mesh`.
    """

    name: str
    meshes: Sequence[Mesh]
    labels: np.ndarray
    subjects: np.ndarray | None = None
    poses: np.ndarray | None = None
    failures: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        meshes = tuple(self.meshes)
        for i, m in enumerate(meshes):
            if not isinstance(m, Mesh):
                raise ValueError(f"Dataset.meshes[{i}] must be a Mesh, got {type(m).__name__}")
        n = len(meshes)
        labels = _ro_array([str(x) for x in np.asarray(self.labels, dtype=object).ravel()], dtype=str)
        if labels.shape != (n,):
            raise ValueError(f"Dataset needs one label per mesh: {n} meshes, {labels.size} labels")
        object.__setattr__(self, "meshes", meshes)
        object.__setattr__(self, "labels", labels)
        if self.subjects is not None:
            s = _ro_array([str(x) for x in np.asarray(self.subjects, dtype=object).ravel()], dtype=str)
            if s.shape != (n,):
                raise ValueError(f"Dataset needs one subject per mesh: {n} meshes, {s.size} subjects")
            object.__setattr__(self, "subjects", s)
        if self.poses is not None:
            p = np.asarray(self.poses).ravel()
            if p.shape != (n,):
                raise ValueError(f"Dataset needs one pose per mesh: {n} meshes, {p.size} poses")
            if p.size and p.dtype.kind not in "iu":
                raise ValueError(f"Dataset.poses must be integers, got dtype {p.dtype}")
            object.__setattr__(self, "poses", _ro_array(p, dtype=np.int64))
        object.__setattr__(self, "failures", [(str(a), str(b)) for a, b in self.failures])
        object.__setattr__(self, "info", dict(self.info))

    def __len__(self) -> int:
        return len(self.meshes)

    def __iter__(self):
        return iter(self.meshes)

    def __getitem__(self, i: int) -> Mesh:
        return self.meshes[i]

    @property
    def names(self) -> list[str]:
        """Mesh names (file stems for loaded sets)."""
        return [m.name for m in self.meshes]

    @property
    def classes(self) -> list[str]:
        """Class names in order of first appearance."""
        seen: dict[str, None] = {}
        for c in self.labels:
            seen.setdefault(str(c), None)
        return list(seen)

    @property
    def class_indices(self) -> np.ndarray:
        """``(N,) int64``: index of each mesh's class in :attr:`classes`."""
        lut = {c: i for i, c in enumerate(self.classes)}
        return np.array([lut[str(c)] for c in self.labels], dtype=np.int64)

    def subset(self, idx) -> "Dataset":
        """The meshes selected by ``idx`` (int array, bool mask, slice or list); failures kept."""
        n = len(self)
        if isinstance(idx, slice):
            sel = np.arange(n)[idx]
        else:
            a = np.asarray(idx)
            if a.dtype == np.bool_:
                if a.shape != (n,):
                    raise ValueError(f"subset mask must have shape ({n},), got {a.shape}")
                sel = np.nonzero(a)[0]
            elif a.size == 0:
                sel = np.zeros(0, dtype=np.int64)
            elif a.dtype.kind in "iu":
                sel = a.ravel().astype(np.int64)
                if sel.min() < -n or sel.max() >= n:
                    raise ValueError(f"subset index out of range for {n} meshes: {sel.min()}..{sel.max()}")
                sel = sel % n
            else:
                raise ValueError(f"subset needs integer indices, a bool mask or a slice, got dtype {a.dtype}")
        return Dataset(
            self.name,
            [self.meshes[i] for i in sel],
            self.labels[sel],
            None if self.subjects is None else self.subjects[sel],
            None if self.poses is None else self.poses[sel],
            list(self.failures),
            dict(self.info),
        )

    def summary(self) -> str:
        """A few lines: sizes, classes, vertex counts and failures."""
        lines = [f"{self.name}: {len(self)} meshes, {len(self.classes)} classes"]
        if len(self):
            counts = {c: int(np.sum(self.labels == c)) for c in self.classes}
            lines.append("  classes: " + ", ".join(f"{c} ({k})" for c, k in counts.items()))
            nv = np.array([m.n_vertices for m in self.meshes])
            lines.append(f"  vertices per mesh: min {nv.min()}, median {int(np.median(nv))}, max {nv.max()}")
        if self.subjects is not None:
            lines.append(f"  subjects: {len(set(self.subjects.tolist()))}")
        if self.failures:
            lines.append(f"  {len(self.failures)} file(s) failed to load:")
            for p, why in self.failures[:10]:
                lines.append(f"    {p}: {why}")
            if len(self.failures) > 10:
                lines.append(f"    ... and {len(self.failures) - 10} more")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"Dataset({self.name!r}, {len(self)} meshes, {len(self.classes)} classes, "
                f"{len(self.failures)} failures)")

    def to_folder(self, path, *, cla_name: str | None = None) -> Path:
        """Write every mesh as ``<name>.off`` and a flat PSB ``.cla`` (for the original PSB tools).

        Model ids in the ``.cla`` are the file stems.  Returns the ``.cla`` path
        (default ``<folder>/<dataset name>.cla``).
        """
        out = Path(os.fspath(path))
        out.mkdir(parents=True, exist_ok=True)
        names = []
        used: set[str] = set()
        for i, m in enumerate(self.meshes):
            base = re.sub(r"[^A-Za-z0-9_.-]+", "_", m.name) or f"model{i}"
            nm = base
            if nm in used:  # PSB model ids must be unique
                nm = f"{base}_{i}"
            used.add(nm)
            names.append(nm)
            save_mesh(m, out / f"{nm}.off")
        labels = [re.sub(r"\s+", "_", str(c)) for c in self.labels]
        stem = cla_name or re.sub(r"[^A-Za-z0-9_.-]+", "_", self.name) or "dataset"
        return write_cla(out / (stem if stem.endswith(".cla") else f"{stem}.cla"), names, labels)


# ---------------------------------------------------------------------------
# file helpers
# ---------------------------------------------------------------------------
_EXTRA_SUFFIXES = (".vert",)  # TOSCA ASCII: name.vert + name.tri


def _mesh_files(folder: Path, recursive: bool = True) -> list[Path]:
    pat = "**/*" if recursive else "*"
    out = [p for p in folder.glob(pat)
           if p.is_file() and (p.suffix.lower() in MESH_SUFFIXES or p.suffix.lower() in _EXTRA_SUFFIXES)]
    return sorted(out, key=lambda p: (str(p.parent), _natural_key(p.name)))


def _natural_key(s: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


def _load_vert_tri(path: Path) -> Mesh:
    """TOSCA ASCII pair ``name.vert`` (n x 3 floats) + ``name.tri`` (m x 3, 1-based)."""
    tri = path.with_suffix(".tri")
    if not tri.exists():
        raise FileNotFoundError(f"{path.name}: no matching {tri.name}")
    try:
        V = np.loadtxt(path, dtype=np.float64, ndmin=2)
        F = np.loadtxt(tri, dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise ValueError(f"{path.name}/{tri.name}: unparsable ({e})") from None
    if F.size and (F.min() < 1):
        raise ValueError(f"{tri.name}: TOSCA .tri indices are 1-based, found {int(F.min())}")
    try:
        return Mesh(V, F - 1, path.stem, {"source": str(path), "format": "vert+tri"})
    except ValueError as e:
        raise ValueError(f"{path.name}: {e}") from None


def _read_one(path: Path, n_vertices: int | None) -> Mesh:
    if path.suffix.lower() == ".vert":
        m = _load_vert_tri(path)
    else:
        m = load_mesh(path)
    if n_vertices is not None and m.n_vertices > n_vertices:
        from ..canon.meshops import simplify

        m = simplify(m, n_vertices)
    return m


def _progress(items, desc: str, progress: bool):
    if not progress:
        return items
    from tqdm.auto import tqdm

    return tqdm(items, desc=desc, unit="mesh", leave=False)


def _load_entries(entries, desc, progress, n_vertices):
    """Load ``(path, label, subject, pose)`` entries; collect per-file failures with reasons."""
    meshes, labels, subjects, poses, failures = [], [], [], [], []
    for path, label, subject, pose in _progress(entries, desc, progress):
        try:
            m = _read_one(Path(path), n_vertices)
        except Exception as e:  # every reason a file does not load is reported, never raised mid-set
            failures.append((str(path), f"{type(e).__name__}: {e}"))
            continue
        meta = {"class": label}
        if subject is not None:
            meta["subject"] = subject
        if pose is not None:
            meta["pose"] = pose
        meshes.append(m.with_metadata(**meta))
        labels.append(label)
        subjects.append(subject)
        poses.append(pose)
    return meshes, labels, subjects, poses, failures


def _as_folder(folder) -> Path:
    p = Path(os.fspath(folder))
    if not p.exists():
        raise FileNotFoundError(f"data set folder not found: {p}")
    if not p.is_dir():
        raise ValueError(f"{p} is not a folder")
    return p


def _find_cla(folder: Path, cla_path=None) -> Path:
    if cla_path is not None:
        p = Path(os.fspath(cla_path))
        if not p.exists():
            raise FileNotFoundError(f"classification file not found: {p}")
        return p
    found = sorted(folder.glob("**/*.cla"), key=lambda p: (len(p.parts), str(p)))
    if not found:
        raise ValueError(f"{folder}: no .cla classification file found (pass cla_path=)")
    # the SHREC toolkits ship train/test splits: the full test set is the one to evaluate on
    tests = [p for p in found if "test" in p.stem.lower()]
    return (tests or found)[0]


# ---------------------------------------------------------------------------
# loaders
# ---------------------------------------------------------------------------
def _by_cla(folder: Path, cla: Path, name: str, candidates, progress, n_vertices, info):
    """Shared by the PSB and SHREC loaders: model ids from ``cla`` matched to file stems.

    ``candidates(model_id)`` lists the file stems a model id may have.
    """
    pairs = read_cla(cla)
    files = _mesh_files(folder)
    by_stem: dict[str, list[Path]] = {}
    for p in files:
        by_stem.setdefault(p.stem, []).append(p)
    entries, failures = [], []
    for model, cname in pairs:
        hit = None
        for stem in candidates(model):
            if stem in by_stem:
                # one stem in several formats: prefer OFF, the format of every benchmark here
                hit = sorted(by_stem[stem], key=lambda p: (p.suffix.lower() != ".off", str(p)))[0]
                break
        if hit is None:
            failures.append((str(folder / f"{model}"),
                             f"model {model!r} (class {cname!r}) listed in {cla.name} has no mesh file"
                             f" (looked for {', '.join(candidates(model))} with {', '.join(MESH_SUFFIXES)})"))
            continue
        entries.append((hit, cname, None, None))
    meshes, labels, _, _, fails = _load_entries(entries, name, progress, n_vertices)
    info = dict(info, folder=str(folder), cla=str(cla))
    return Dataset(name, meshes, labels, failures=failures + fails, info=info)


def load_psb_folder(folder, cla_path=None, *, progress: bool = True, n_vertices: int | None = None,
                    name: str | None = None) -> Dataset:
    """A folder of meshes (any depth) with a PSB ``.cla`` class file.

    Layout: every model id of the ``.cla`` is the stem of a mesh file somewhere
    under ``folder`` (``<id>.off``), or ``m<id>`` as in the Princeton Shape
    Benchmark's ``db/<k>/m<id>/m<id>.off``, or ``T<id>`` as in the SHREC
    non-rigid tracks.  Any format :func:`canonforms.canon.load_mesh` reads.
    ``cla_path`` defaults to the ``.cla`` under ``folder`` (one whose name
    contains ``test`` if several).  Models listed without a file, and files
    that fail to load, go to ``failures`` with the reason.

    ``n_vertices`` simplifies larger meshes to that many vertices.
    """
    folder = _as_folder(folder)
    cla = _find_cla(folder, cla_path)
    return _by_cla(folder, cla, name or folder.name, lambda m: [m, f"m{m}", f"T{m}"], progress,
                   n_vertices, {"layout": "psb"})


_TOSCA_RE = re.compile(r"^(?P<cls>[A-Za-z]+(?:_[A-Za-z]+)*?)_?(?P<pose>\d+)(?:[_-](?P<tag>[A-Za-z][\w-]*))?$")


def load_tosca(folder, *, variant: str | None = None, progress: bool = True,
               n_vertices: int | None = None, name: str | None = None) -> Dataset:
    """TOSCA: class from the file name, ``<class><number>[_<variant>]``.

    Layout: ``cat0.mat``, ``cat1.off``, ``centaur2.vert`` + ``centaur2.tri``
    (TOSCA hi-res ASCII), ... anywhere under ``folder``.  The class is the
    stem without its trailing number (``cat0`` -> ``cat``), the pose is the
    number, the subject is the class (TOSCA has one body per class).  A stem
    may carry a variant tag after the number (``cat0_noise``); ``variant=None``
    loads untagged files only, ``variant="noise"`` only files tagged
    ``noise``, ``variant="all"`` everything.  When one stem exists in several
    formats, ``.mat`` is read (TOSCA's native format).  Files whose name does
    not follow the pattern are reported in ``failures``.
    """
    folder = _as_folder(folder)
    files = _mesh_files(folder)
    chosen: dict[tuple[str, str], Path] = {}
    failures = []
    rank = {".mat": 0, ".off": 1, ".vert": 2}
    for p in files:
        m = _TOSCA_RE.match(p.stem)
        if m is None:
            failures.append((str(p), f"name {p.stem!r} does not follow TOSCA naming <class><number>"))
            continue
        tag = m.group("tag")
        if variant == "all" or tag == variant:
            key = (str(p.parent), p.stem)
            old = chosen.get(key)
            if old is None or rank.get(p.suffix.lower(), 9) < rank.get(old.suffix.lower(), 9):
                chosen[key] = p
    entries = []
    for p in sorted(chosen.values(), key=lambda p: _natural_key(p.stem)):
        m = _TOSCA_RE.match(p.stem)
        cls = m.group("cls").lower()
        entries.append((p, cls, cls, int(m.group("pose"))))
    meshes, labels, subjects, poses, fails = _load_entries(entries, name or "tosca", progress, n_vertices)
    return Dataset(name or folder.name, meshes, labels, subjects, poses, failures + fails,
                   {"layout": "tosca", "folder": str(folder), "variant": variant})


_FAUST_RE = re.compile(r"^(?:tr_reg|tr_scan)_(\d{3})$")


def load_faust(folder, *, progress: bool = True, n_vertices: int | None = None,
               name: str | None = None) -> Dataset:
    """FAUST training registrations (or scans): ``tr_reg_NNN.ply`` / ``tr_scan_NNN.ply``.

    Layout: ``training/registrations/tr_reg_000.ply`` ... ``tr_reg_099.ply``
    (any depth).  Model ``NNN`` is subject ``NNN // 10``, pose ``NNN % 10``;
    the class label is the subject (``"subject_3"``), the retrieval task of
    Pickup et al.'s FAUST experiments.  The test scans (``test_scan_NNN``) carry
    no subject labels and are not loaded.  If both registrations and scans
    are present, only the registrations are loaded.  Other ``.ply`` files are
    reported in ``failures``.
    """
    folder = _as_folder(folder)
    files = [p for p in _mesh_files(folder) if p.suffix.lower() == ".ply"]
    failures, regs, scans = [], [], []
    for p in files:
        m = _FAUST_RE.match(p.stem)
        if m is None:
            if not p.stem.startswith("test_scan_"):
                failures.append((str(p), f"name {p.stem!r} is not tr_reg_NNN / tr_scan_NNN"))
            continue
        (regs if p.stem.startswith("tr_reg") else scans).append((p, int(m.group(1))))
    use = regs or scans
    entries = [(p, f"subject_{k // 10}", str(k // 10), k % 10) for p, k in sorted(use, key=lambda t: t[1])]
    meshes, labels, subjects, poses, fails = _load_entries(entries, name or "faust", progress, n_vertices)
    return Dataset(name or folder.name, meshes, labels, subjects, poses, failures + fails,
                   {"layout": "faust", "folder": str(folder)})


def load_shrec(folder, year: int, *, cla_path=None, progress: bool = True,
               n_vertices: int | None = None, name: str | None = None) -> Dataset:
    """The SHREC non-rigid benchmarks' folder layouts.

    ``year=2007`` (watertight track)
        ``1.off`` .. ``400.off`` (any depth); 20 classes of 20 consecutive
        models in the order of :data:`SHREC07_CLASSES`, unless a ``.cla`` is
        given or found, which then decides.
    ``year=2011`` (Lian et al., non-rigid watertight meshes)
        ``T0.off`` .. ``T599.off`` (e.g. ``SHREC11_test_database_new/``) and a
        PSB ``.cla`` whose model ids are the numbers (``0`` -> ``T0.off``).
    ``year=2014`` (Pickup et al., human models)
        ``Real/Data/<id>.obj`` or ``Synthetic/Data/<id>.obj`` (``.off`` also
        read) with a PSB ``.cla`` of numeric ids; pass the ``Real`` or
        ``Synthetic`` folder, and ``cla_path`` when the ``.cla`` lies elsewhere.
        Classes are subjects.
    ``year=2015`` (Lian et al., non-rigid)
        ``SHREC15NonRigidTestDB/T<id>.off`` and
        ``SHREC15_Non-rigid_ToolKit/test.cla`` under ``folder``.

    The ``.cla`` is found under ``folder`` (preferring a name with ``test``)
    unless ``cla_path`` is given.  Listed models without a file and files
    that fail to load are reported in ``failures``.
    """
    folder = _as_folder(folder)
    if year not in (2007, 2011, 2014, 2015, 7, 11, 14, 15):
        raise ValueError(f"load_shrec: year must be 2007, 2011, 2014 or 2015, got {year!r}")
    year = year if year > 100 else 2000 + year
    label = name or f"shrec{year % 100:02d}"
    info = {"layout": f"shrec{year % 100:02d}"}
    if year == 2007:
        has_cla = cla_path is not None or any(folder.glob("**/*.cla"))
        if has_cla:
            cla = _find_cla(folder, cla_path)
            return _by_cla(folder, cla, label, lambda m: [m, f"T{m}"], progress, n_vertices, info)
        files = [p for p in _mesh_files(folder) if p.stem.isdigit()]
        entries, failures = [], []
        for p in sorted(files, key=lambda p: int(p.stem)):
            k = int(p.stem)
            if not 1 <= k <= 20 * len(SHREC07_CLASSES):
                failures.append((str(p), f"model number {k} outside SHREC'07's 1..400"))
                continue
            entries.append((p, SHREC07_CLASSES[(k - 1) // 20], None, None))
        meshes, labels, _, _, fails = _load_entries(entries, label, progress, n_vertices)
        return Dataset(label, meshes, labels, failures=failures + fails, info=dict(info, folder=str(folder)))
    cla = _find_cla(folder, cla_path)
    if year == 2014:
        cand = lambda m: [m, f"T{m}"]  # noqa: E731
    else:
        cand = lambda m: [f"T{m}", m]  # noqa: E731
    return _by_cla(folder, cla, label, cand, progress, n_vertices, info)


def _size_params(size, sizes: dict, allowed: set, what: str) -> dict:
    params = dict(sizes["small"])
    if size is None:
        pass
    elif isinstance(size, str):
        if size not in sizes:
            raise ValueError(f"size must be one of {sorted(sizes)} or a dict, got {size!r}")
        params.update(sizes[size])
    elif isinstance(size, dict):
        bad = set(size) - allowed
        if bad:
            raise ValueError(f"unknown {what} size parameter(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        params.update(size)
    else:
        raise ValueError(f"size must be None, a name or a dict, got {type(size).__name__}")
    return params


def load_synthetic(*, variant: str | None = None, size=None, seed: int = 0, n_vertices: int | None = None,
                   progress: bool = True, cache: bool = True, cache_dir=None, jobs: int = 1) -> Dataset:
    """The built-in ``synthetic`` set (see :mod:`canonforms.retrieval.synthetic`): non-rigid classes.

    ``size``: None or ``"small"`` (17 classes x 4 subjects x 1 pose = 68
    models of 2,000 vertices), ``"medium"``, ``"large"``
    (:data:`synthetic.SIZES`), or a dict of :func:`synthetic.generate`
    parameters (``n_classes``, ``n_subjects``, ``n_poses``, ``n_vertices``,
    ``classes``, ``remesh``, ``pose_strength``) over the small defaults.
    ``remesh`` is on unless the dict turns it off (shared connectivity within
    each body plan, for correspondence tests).  ``n_vertices`` overrides the
    size's vertex count.  ``jobs``: processes generating the models the
    on-disk cache lacks (:func:`synthetic.generate`; the same meshes for any
    value).  Subjects are ``"<class>_s<k>"``; poses are the
    pose index within the subject (drawn per model: equal indices do not
    mean equal poses here, unlike ``synthetic_humans``).
    """
    params = _size_params(size, _synthetic.SIZES,
                          {"n_classes", "n_subjects", "n_poses", "n_vertices", "classes", "remesh", "pose_strength"},
                          "synthetic")
    if n_vertices is not None:
        params["n_vertices"] = n_vertices
    meshes = _synthetic.generate(**params, seed=seed, variant=variant, cache=cache, cache_dir=cache_dir,
                                 progress=progress, jobs=jobs)
    labels = [m.metadata["class"] for m in meshes]
    subjects = [f"{m.metadata['class']}_s{m.metadata['subject']}" for m in meshes]
    poses = [m.metadata["pose"] for m in meshes]
    name = "synthetic" + (f"_{variant}" if variant else "")
    info = {"layout": "synthetic", "generator_version": _synthetic.GENERATOR_VERSION, "seed": seed,
            "variant": variant, "remesh": True, **params, "shared_poses": False}
    return Dataset(name, meshes, labels, subjects, poses, [], info)


def load_synthetic_humans(*, variant: str | None = None, size=None, seed: int = 0, n_vertices: int | None = None,
                          progress: bool = True, cache: bool = True, cache_dir=None, jobs: int = 1) -> Dataset:
    """The built-in ``synthetic_humans`` set: a class a subject, every subject in the same poses.

    SHREC'14-style (see :func:`synthetic.generate_humans`).  ``size``: None or
    ``"small"`` (10 subjects x 10 poses = 100 models of 2,000 vertices),
    ``"medium"``, ``"large"`` (:data:`synthetic.HUMAN_SIZES`), or a dict of
    ``n_subjects``, ``n_poses``, ``n_vertices``, ``remesh``, ``pose_strength``.
    Labels and subjects are ``"human_00"`` ...; ``poses`` are shared pose
    labels: pose ``p`` is the same articulation on every subject (what the
    paper's Table 6 needs, :func:`canonforms.retrieval.metrics.pose_confusion`).
    ``jobs`` as in :func:`load_synthetic`.
    """
    params = _size_params(size, _synthetic.HUMAN_SIZES,
                          {"n_subjects", "n_poses", "n_vertices", "remesh", "pose_strength"}, "synthetic_humans")
    if n_vertices is not None:
        params["n_vertices"] = n_vertices
    meshes = _synthetic.generate_humans(**params, seed=seed, variant=variant, cache=cache, cache_dir=cache_dir,
                                        progress=progress, jobs=jobs)
    labels = [m.metadata["human"] for m in meshes]
    poses = [m.metadata["pose"] for m in meshes]
    name = "synthetic_humans" + (f"_{variant}" if variant else "")
    info = {"layout": "synthetic_humans", "generator_version": _synthetic.GENERATOR_VERSION, "seed": seed,
            "variant": variant, "remesh": True, **params, "shared_poses": True,
            "bodies": [m.metadata["class"] for m in meshes[:: params["n_poses"]]]}
    return Dataset(name, meshes, labels, labels, poses, [], info)


#: the built-in (generated) data sets ``load_dataset`` knows by name
BUILTIN = {"synthetic": load_synthetic, "synthetic_humans": load_synthetic_humans}


def _detect_layout(folder: Path) -> str:
    files = _mesh_files(folder)
    if not files:
        raise ValueError(f"{folder}: no mesh files ({', '.join(MESH_SUFFIXES)}) found")
    stems = [p.stem for p in files]
    if any(_FAUST_RE.match(s) for s in stems):
        return "faust"
    if any(folder.glob("**/*.cla")):
        if sum(bool(re.fullmatch(r"T\d+", s)) for s in stems) > len(stems) // 2:
            return "shrec15"
        return "psb"
    if all(s.isdigit() for s in stems):
        return "shrec07"
    if sum(bool(_TOSCA_RE.match(s)) for s in stems) > len(stems) // 2:
        return "tosca"
    raise ValueError(
        f"{folder}: cannot tell the layout (no .cla, names not TOSCA/FAUST/SHREC'07); pass layout= one of {LAYOUTS}"
    )


def load_dataset(name_or_path="synthetic", *, variant: str | None = None, size=None, seed: int = 0,
                 layout: str | None = None, n_vertices: int | None = None, progress: bool = True,
                 cla_path=None, cache: bool = True, jobs: int = 1) -> Dataset:
    """Load the built-in ``"synthetic"`` set or a benchmark from a folder.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        ``"synthetic"`` (default; no download), ``"synthetic_humans"`` or a folder.
    variant : str, optional
        Synthetic sets: ``None``, ``"noise"`` or ``"topo_noise"``.  TOSCA: the
        file-name tag to load (see :func:`load_tosca`).
    size : None, "small", "medium", "large" or dict
        Synthetic sets only (see :func:`load_synthetic`, :func:`load_synthetic_humans`).
    seed : int
        Synthetic sets only.
    layout : str, optional
        One of :data:`LAYOUTS`; detected from the folder's contents if omitted
        (a ``.cla`` means PSB, or SHREC'15 for ``T<id>`` names; ``tr_reg_NNN``
        means FAUST; all-numeric names SHREC'07; ``<class><number>`` TOSCA).
    n_vertices : int, optional
        Synthetic: target vertex count.  Folders: simplify larger meshes to it.
    progress : bool
        Show a tqdm progress bar.
    cla_path : path, optional
        Class file for the PSB and SHREC layouts.
    cache : bool
        Synthetic only: use the on-disk model cache.
    jobs : int
        Synthetic only: processes generating the models the cache lacks (the
        same meshes for any value).  They are spawned, so a script passing
        ``jobs > 1`` runs under ``if __name__ == "__main__":``.

    Returns
    -------
    Dataset

    Raises
    ------
    FileNotFoundError
        The folder does not exist.
    ValueError
        Unknown layout/size/variant, or a folder whose layout cannot be detected.
    """
    if isinstance(name_or_path, str) and name_or_path in BUILTIN:
        if layout not in (None, name_or_path):
            raise ValueError(f"layout={layout!r} does not apply to the {name_or_path} data set")
        return BUILTIN[name_or_path](variant=variant, size=size, seed=seed, n_vertices=n_vertices,
                                     progress=progress, cache=cache, jobs=jobs)
    folder = Path(os.fspath(name_or_path))
    if not folder.exists():
        raise FileNotFoundError(
            f"data set {str(name_or_path)!r} not found: not one of {sorted(BUILTIN)} and no such folder"
        )
    folder = _as_folder(folder)
    if size is not None:
        raise ValueError("size= applies to the synthetic data sets only")
    if layout is None:
        layout = _detect_layout(folder)
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if variant is not None and layout != "tosca":
        raise ValueError(f"variant= applies to the synthetic and TOSCA layouts, not {layout!r}")
    kw = dict(progress=progress, n_vertices=n_vertices)
    if layout == "psb":
        return load_psb_folder(folder, cla_path, **kw)
    if layout == "tosca":
        return load_tosca(folder, variant=variant, **kw)
    if layout == "faust":
        return load_faust(folder, **kw)
    return load_shrec(folder, int("20" + layout[-2:]), cla_path=cla_path, **kw)
