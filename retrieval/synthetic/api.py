"""The generator's public functions: one model, a whole set, the humans set, and the on-disk cache."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ...canon.mesh import Mesh
from .fusion import _bridge
from .posing import (POSE_STRENGTH, _globals, _pose_local, _pose_prims, _pose_transforms, _reference, _rng,
                     _subject)
from .skinning import _morph, _skin, _skin_weights
from .surface import _mesh_prims
from .templates import ALL_CLASSES, CLASS_PROFILES, SYNTHETIC_CLASSES

#: bump when anything changes the generated geometry (invalidates the cache)
GENERATOR_VERSION = "3"

VARIANTS = (None, "noise", "topo_noise")

#: named sizes of the default ``synthetic`` set for :func:`generate` (and ``load_dataset(size=...)``)
SIZES = {
    "small": dict(n_classes=len(SYNTHETIC_CLASSES), n_subjects=4, n_poses=1, n_vertices=2000),
    "medium": dict(n_classes=len(SYNTHETIC_CLASSES), n_subjects=6, n_poses=2, n_vertices=3000),
    "large": dict(n_classes=len(SYNTHETIC_CLASSES), n_subjects=8, n_poses=4, n_vertices=5000),
}

#: named sizes of the ``synthetic_humans`` set for :func:`generate_humans`
HUMAN_SIZES = {
    "small": dict(n_subjects=10, n_poses=10, n_vertices=2000),
    "medium": dict(n_subjects=15, n_poses=12, n_vertices=3000),
    "large": dict(n_subjects=20, n_poses=20, n_vertices=5000),
}

#: the body classes a humans-set subject is drawn from, in turn: subject ``k`` is of
#: ``HUMAN_BODIES[k % 3]`` (its own proportion draw ``k // 3`` of that class)
HUMAN_BODIES = ("man", "woman", "child")

#: relative amplitude of the ``noise`` variant (fraction of the bounding-box diagonal)
NOISE_AMPLITUDE = 0.01


# ---------------------------------------------------------------------------
# bodies at rest
# ---------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _plan_rest(plan: str, n_vertices: int):
    """The plan's reference body meshed once: the connectivity every model of the plan shares."""
    V, F = _mesh_prims(_reference(plan).prims, n_vertices)
    for a in (V, F):
        a.setflags(write=False)
    return V, F


@lru_cache(maxsize=64)
def _subject_rest(cls: str, subject: int, seed: int, n_vertices: int):
    """The subject's rest mesh with the plan's shared faces (:func:`_morph`) and its skinning weights."""
    sk = _subject(cls, subject, seed)
    plan = CLASS_PROFILES[cls].plan
    V0, F = _plan_rest(plan, n_vertices)
    V = _morph(np.array(V0), F, _reference(plan).prims, sk.prims)
    W = _skin_weights(V, F, sk)
    for a in (V, W):
        a.setflags(write=False)
    return sk, V, F, W


def _pose(sk, cls, subject, pose, seed, strength, shared_poses):
    if not shared_poses:
        return _pose_transforms(sk, cls, subject, pose, seed, strength)
    # drawn once per (plan, pose) on the plan's reference body, with its collision check, and
    # applied to this subject: scaling keeps bone directions, so the rotations transfer exactly
    plan = CLASS_PROFILES[cls].plan
    Rl = _shared_pose(plan, pose, seed, strength)
    return _globals(sk, Rl)


@lru_cache(maxsize=256)
def _shared_pose(plan: str, pose: int, seed: int, strength: float) -> np.ndarray:
    Rl = _pose_local(_reference(plan), _rng(seed, plan, 5, pose), strength)
    Rl.setflags(write=False)
    return Rl


_MESH_TRIES = 4  # grid offsets a re-meshed model tries (each with _mesh_prims' own retries)


def _first_mesh(prims, n_vertices, offsets, genus0, cls, subject, pose):
    err = None
    for off in offsets:
        try:
            return _mesh_prims(prims, n_vertices, offset=off, expect_genus0=genus0)
        except RuntimeError as exc:
            err = exc
    raise RuntimeError(f"{cls} subject {subject} pose {pose}: {err}")


def _build(cls, subject, pose, n_vertices, seed, variant, remesh, pose_strength, shared_poses):
    sk = _subject(cls, subject, seed)
    Rg, tg = _pose(sk, cls, subject, pose, seed, pose_strength, shared_poses)
    # remeshed models: grids shifted by seeded sub-cell offsets, the next one if a grid's mesh fails;
    # a topo_noise model without remesh starts from the unshifted grid
    offsets = _rng(seed, cls, 3, subject, pose).uniform(0.0, 1.0, (_MESH_TRIES, 3))
    if not remesh:
        offsets[0] = 0.0
    if variant == "topo_noise":
        posed = _pose_prims(sk.prims, Rg, tg)
        br = _bridge(sk, posed, sk.prims)
        prims = posed + ([br] if br is not None else [])
        V, F = _first_mesh(prims, n_vertices, offsets, False, cls, subject, pose)
    elif remesh:
        # this model's own rest mesh and own weights: the rest pose never self-touches, so the
        # re-meshed model stays genus 0
        Vm, F = _first_mesh(sk.prims, n_vertices, offsets, True, cls, subject, pose)
        V = _skin(Vm, _skin_weights(Vm, F, sk), Rg, tg)
    else:
        _, Vr, Fr, W = _subject_rest(cls, subject, seed, n_vertices)
        V, F = _skin(Vr, W, Rg, tg), np.array(Fr)
    if variant == "noise":
        a = NOISE_AMPLITUDE * float(np.linalg.norm(V.max(0) - V.min(0)))
        V = V + _rng(seed, cls, 4, subject, pose).uniform(-a, a, V.shape)
    return V, F


# ---------------------------------------------------------------------------
# arguments and cache
# ---------------------------------------------------------------------------
def _check_args(cls, subject, pose, n_vertices, variant, pose_strength=POSE_STRENGTH):
    if cls not in CLASS_PROFILES:
        raise ValueError(f"unknown synthetic class {cls!r}; known: {', '.join(ALL_CLASSES)}")
    for nm, v in (("subject", subject), ("pose", pose)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{nm} must be a non-negative int, got {v!r}")
    if isinstance(n_vertices, bool) or not isinstance(n_vertices, (int, np.integer)) or n_vertices < 200:
        raise ValueError(f"n_vertices must be an int >= 200, got {n_vertices!r}")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    if (isinstance(pose_strength, bool) or not isinstance(pose_strength, (int, float, np.integer, np.floating))
            or not np.isfinite(pose_strength) or not 0.0 <= pose_strength <= 1.5):
        raise ValueError(f"pose_strength must be a number in [0, 1.5], got {pose_strength!r}")


def default_cache_dir() -> Path:
    """``$CANONFORMS_CACHE/synthetic`` if that variable is set, else ``~/.cache/canonforms/synthetic``."""
    root = os.environ.get("CANONFORMS_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "canonforms"
    return base / "synthetic"


@lru_cache(maxsize=1)
def _source_digest() -> str:
    # the package's own sources: any edit to the generator invalidates old cache entries,
    # even one that forgot to bump GENERATOR_VERSION
    h = hashlib.sha1()
    try:
        for p in sorted(Path(__file__).resolve().parent.glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    except OSError:
        return "nosource"
    return h.hexdigest()[:12]


def _cache_key(params: dict) -> str:
    blob = json.dumps({"version": GENERATOR_VERSION, "source": _source_digest(), **params}, sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()[:20]


def _cache_load(path: Path):
    try:
        with np.load(path, allow_pickle=False) as z:
            V, F = np.array(z["V"], np.float64), np.array(z["F"], np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or not np.isfinite(V).all():
            return None
        if F.size and (F.min() < 0 or F.max() >= len(V)):
            return None
        return V, F
    except Exception:  # any unreadable/truncated file: regenerate instead
        return None


def _cache_save(path: Path, V, F) -> None:
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, V=V, F=F)
        os.replace(tmp, path)  # atomic: concurrent readers never see half a file
        tmp = None
    except OSError:
        pass  # a read-only or full cache is not an error: the model is just not cached
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------
def generate_model(
    cls: str,
    subject: int = 0,
    pose: int = 0,
    *,
    n_vertices: int = 2000,
    seed: int = 0,
    variant: str | None = None,
    remesh: bool = False,
    pose_strength: float = POSE_STRENGTH,
    shared_poses: bool = False,
    cache: bool = True,
    cache_dir: str | os.PathLike | None = None,
) -> Mesh:
    """One synthetic model: class ``cls``, body variant ``subject``, pose ``pose``.

    Parameters
    ----------
    cls : str
        One of :data:`ALL_CLASSES` (the default set's :data:`SYNTHETIC_CLASSES`
        or a plan's neutral class such as ``"humanoid"``).
    subject, pose : int
        Non-negative indices; each (seed, class, subject, pose) gives one fixed shape.
    n_vertices : int
        Target vertex count (exact for genus-0 models; ``topo_noise`` models
        come within a few vertices).
    seed : int
        Master seed: every random choice derives from it.
    variant : {None, "noise", "topo_noise"}
        See :mod:`canonforms.retrieval.synthetic` for the exact definitions.
    remesh : bool
        ``False`` (default here, for correspondence tests): the model carries
        its plan's shared connectivity -- every class, subject and pose of one
        plan has the same faces and vertex ``i`` is the same body point.
        ``True`` (the data sets' default): the model is meshed on its own, so
        connectivity differs between models, as in real data sets.
    pose_strength : float
        Scales every joint angle of the pose, in ``[0, 1.5]``: 0 gives the
        rest pose, 1 draws each angle within its joint's full limit, above 1
        exceeds the limits (the self-intersection check still applies).
        Default :data:`POSE_STRENGTH` (1.0).
    shared_poses : bool
        ``False``: the pose is drawn for this (class, subject, pose).  ``True``:
        pose ``pose`` is the same joint rotations for every class and subject
        of the plan (drawn on the plan's reference body, whose collision check
        it passed; a much thicker subject can come closer to touching).
    cache, cache_dir
        Read/write the on-disk cache (default :func:`default_cache_dir`).

    Returns
    -------
    Mesh
        ``V (n, 3) float64``, ``F (m, 3) int64`` oriented outwards; metadata
        ``class, plan, subject, pose, variant, remesh, seed, pose_strength,
        shared_poses, generator_version`` and ``connectivity`` (equal for
        models that share faces).

    Raises
    ------
    ValueError
        Unknown class or variant, negative indices, ``n_vertices < 200``,
        ``pose_strength`` outside ``[0, 1.5]`` or not a number.
    """
    params = _params(cls, subject, pose, n_vertices, seed, variant, remesh, pose_strength, shared_poses)
    return _mesh(params, _arrays(params, cache, cache_dir))


def _params(cls, subject, pose, n_vertices, seed, variant, remesh, pose_strength, shared_poses) -> dict:
    """The checked, normalised arguments of one model: its identity and its cache key's content."""
    _check_args(cls, subject, pose, n_vertices, variant, pose_strength)
    return dict(cls=cls, subject=int(subject), pose=int(pose), n_vertices=int(n_vertices), seed=int(seed),
                variant=variant, remesh=bool(remesh), pose_strength=float(pose_strength),
                shared_poses=bool(shared_poses))


def _cache_path(params: dict, cache_dir) -> Path:
    base = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return base / f"{params['cls']}_s{params['subject']}_p{params['pose']}_{_cache_key(params)}.npz"


def _arrays(params: dict, cache: bool, cache_dir):
    """``(V, F)`` of one model: from the on-disk cache, else built (and cached)."""
    path = _cache_path(params, cache_dir) if cache else None
    got = _cache_load(path) if path is not None and path.exists() else None
    if got is None:
        p = params
        got = _build(p["cls"], p["subject"], p["pose"], p["n_vertices"], p["seed"], p["variant"], p["remesh"],
                     p["pose_strength"], p["shared_poses"])
        if path is not None:
            _cache_save(path, *got)
    return got


def _arrays_task(args):
    """:func:`_arrays` in a worker process of :func:`_generate_all`."""
    return _arrays(*args)


def _mesh(params: dict, arrays) -> Mesh:
    V, F = arrays
    cls, subject, pose, variant, remesh = (params[k] for k in ("cls", "subject", "pose", "variant", "remesh"))
    plan = CLASS_PROFILES[cls].plan
    shared = not remesh and variant != "topo_noise"
    conn = f"{plan}/n{params['n_vertices']}" if shared else f"{cls}/s{subject}/p{pose}/{_cache_key(params)}"
    name = f"{cls}_s{subject}_p{pose}" + (f"_{variant}" if variant else "") + ("_remesh" if remesh else "")
    meta = dict(params)
    meta.pop("cls")
    meta.update({"class": cls, "plan": plan, "generator_version": GENERATOR_VERSION, "connectivity": conn})
    return Mesh(V, F, name, meta)


def _check_jobs(jobs) -> int:
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ValueError(f"jobs must be a positive int, got {jobs!r}")
    return int(jobs)


def _generate_all(params: list, *, cache: bool, cache_dir, jobs: int, progress: bool, desc: str) -> list[Mesh]:
    """The models of ``params`` (from :func:`_params`), in order.

    With ``jobs > 1`` the models missing from the cache are built in that
    many spawned processes (contiguous runs of models a process, so its
    per-subject and per-plan memos are reused).  Every model is a pure
    function of its parameters, so the meshes are the same bit for bit
    whatever ``jobs`` is.
    """
    jobs = _check_jobs(jobs)
    arrays: list = [None] * len(params)
    todo = list(range(len(params)))
    if cache:
        todo = [i for i in todo if not _cache_path(params[i], cache_dir).exists()]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(params), desc=desc, unit="model")
    if jobs > 1 and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        workers = min(jobs, len(todo))
        try:
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
                results = ex.map(_arrays_task, [(params[i], cache, cache_dir) for i in todo],
                                 chunksize=max(1, len(todo) // (4 * workers)))
                for i, got in zip(todo, results):
                    arrays[i] = got
                    if bar is not None:
                        bar.update()
        except BrokenProcessPool as exc:
            raise RuntimeError(
                f"generating {desc} in {workers} processes failed: a worker died. jobs > 1 spawns"
                " processes, so a script must call this under `if __name__ == \"__main__\":`;"
                " or pass jobs=1") from exc
    out = []
    for i, p in enumerate(params):
        if arrays[i] is None:
            arrays[i] = _arrays(p, cache, cache_dir)  # cached ones (and all of them with jobs=1)
            if bar is not None:
                bar.update()
        out.append(_mesh(p, arrays[i]))
    if bar is not None:
        bar.close()
    return out


def _positive(**kw):
    for nm, v in kw.items():
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{nm} must be a positive int, got {v!r}")


def generate(
    *,
    n_classes: int | None = None,
    n_subjects: int = 4,
    n_poses: int = 1,
    n_vertices: int = 2000,
    seed: int = 0,
    variant: str | None = None,
    remesh: bool = True,
    pose_strength: float = POSE_STRENGTH,
    classes: list[str] | None = None,
    cache: bool = True,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = False,
    jobs: int = 1,
) -> list[Mesh]:
    """The default ``synthetic`` data set: every (class, subject, pose), in that nesting order.

    ``classes`` picks classes by name (any of :data:`ALL_CLASSES`);
    otherwise the first ``n_classes`` of :data:`SYNTHETIC_CLASSES` (all of
    them for ``None``).  Default: 17 classes x 4 subjects x 1 pose = 68
    models of 2,000 vertices, each re-meshed on its own (``remesh=True``),
    each pose drawn for its model: every model is another body in another
    pose, so no two models of a class share a body (as TOSCA's classes of
    similar animals do not).  ``jobs``: processes building the models that
    are not cached (the same meshes for any value).  Other parameters as in
    :func:`generate_model`.
    """
    if classes is None:
        if n_classes is None:
            n_classes = len(SYNTHETIC_CLASSES)
        if (isinstance(n_classes, bool) or not isinstance(n_classes, (int, np.integer))
                or not 1 <= n_classes <= len(SYNTHETIC_CLASSES)):
            raise ValueError(f"n_classes must be in [1, {len(SYNTHETIC_CLASSES)}], got {n_classes!r}")
        classes = SYNTHETIC_CLASSES[: int(n_classes)]
    else:
        classes = list(classes)
        bad = [c for c in classes if c not in CLASS_PROFILES]
        if bad or not classes:
            raise ValueError(f"unknown synthetic class(es) {bad}; known: {', '.join(ALL_CLASSES)}")
    _positive(n_subjects=n_subjects, n_poses=n_poses)
    params = [_params(c, s, p, n_vertices, seed, variant, remesh, pose_strength, False)
              for c in classes for s in range(n_subjects) for p in range(n_poses)]
    return _generate_all(params, cache=cache, cache_dir=cache_dir, jobs=jobs, progress=progress, desc="synthetic")


def human_subject(k: int) -> tuple[str, int]:
    """Subject ``k`` of the humans set as ``(body class, proportion draw)``: ``HUMAN_BODIES[k % 3], k // 3``."""
    return HUMAN_BODIES[k % len(HUMAN_BODIES)], k // len(HUMAN_BODIES)


def generate_humans(
    *,
    n_subjects: int = 10,
    n_poses: int = 10,
    n_vertices: int = 2000,
    seed: int = 0,
    variant: str | None = None,
    remesh: bool = True,
    pose_strength: float = POSE_STRENGTH,
    cache: bool = True,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = False,
    jobs: int = 1,
) -> list[Mesh]:
    """The ``synthetic_humans`` set: ``n_subjects`` human bodies, each in the same ``n_poses`` poses.

    As SHREC'14's humans: a class is a subject (a body shape), and every
    subject is shown in the same poses (``shared_poses=True``), so pose varies
    more than shape.  Subject ``k`` is of class :data:`HUMAN_BODIES` ``[k % 3]``
    (men, women, children-like: height, limb proportions and girth differ)
    with its own proportion draw (:func:`human_subject`).  Models come in
    (subject, pose) order; metadata ``human`` (``"human_03"``) names the
    subject.  Default: 10 subjects x 10 poses = 100 models of 2,000 vertices.
    ``jobs`` as in :func:`generate`.
    """
    _positive(n_subjects=n_subjects, n_poses=n_poses)
    pairs = [(k, p) for k in range(n_subjects) for p in range(n_poses)]
    params = [_params(*human_subject(k), p, n_vertices, seed, variant, remesh, pose_strength, True) for k, p in pairs]
    meshes = _generate_all(params, cache=cache, cache_dir=cache_dir, jobs=jobs, progress=progress,
                           desc="synthetic_humans")
    return [m.with_metadata(human=f"human_{k:02d}") for m, (k, _) in zip(meshes, pairs)]


def edge_length_change(a: Mesh, b: Mesh) -> tuple[float, float]:
    """Mean and max relative edge-length change ``|l_b - l_a| / l_a`` between two meshes with the same faces.

    Raises
    ------
    ValueError
        If the meshes do not share connectivity.
    """
    if a.n_vertices != b.n_vertices or a.faces.shape != b.faces.shape or not np.array_equal(a.faces, b.faces):
        raise ValueError("edge_length_change needs two meshes with identical faces")
    E = a.edges
    la = np.linalg.norm(a.vertices[E[:, 0]] - a.vertices[E[:, 1]], axis=1)
    lb = np.linalg.norm(b.vertices[E[:, 0]] - b.vertices[E[:, 1]], axis=1)
    rel = np.abs(lb - la) / np.maximum(la, 1e-300)
    return float(rel.mean()), float(rel.max())
