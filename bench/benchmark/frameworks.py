"""The retrieval stage: every framework on every method's forms, one cached matrix a codebook seed.

A framework (CM-BOF, 3D spatial pyramids) renders / voxelises and describes
the forms once and fits one codebook a seed; the stage asks it for the
missing seeds in consecutive runs (``random_state = first seed``,
``n_codebooks = run length``: the frameworks seed codebook ``i`` with
``random_state + i``), so describing the forms is shared by the seeds of a
run.  Each seed's ``(N, N)`` distance matrix is cached
(:func:`cache.retrieval_key`: framework, options, seed, the ranked forms'
keys, code version) with an atomic write; a rerun only evaluates.  On a host
device the matrices that are not cached are computed in ``--jobs`` spawned
processes, CM-BOF and 3DSP runs alternated; they are evaluated and logged in
the tables' order, so the output does not depend on ``--jobs``.
"""

from __future__ import annotations

import inspect
import time

import numpy as np

from .cache import Cache, atomic_savez, load_npz, retrieval_key
from .forms import _is_gpu, process_pool

__all__ = ["available_frameworks", "check_options", "consecutive_runs", "distance_matrices", "SeedResults"]

METRICS = ("nn", "ft", "st", "e", "dcg")


#: retrieval processes sharing one GPU (module docstring of run_retrieval)
_GPU_RETRIEVAL_PROCESSES = 2


def available_frameworks() -> dict:
    """``{key: (label, class)}`` of the frameworks the library has, in the paper's order."""
    import canonforms.retrieval as R

    fw = {}
    if hasattr(R, "CMBOF"):
        fw["cmbof"] = ("CM-BOF", R.CMBOF)
    if hasattr(R, "SpatialPyramid3D"):
        fw["3dsp"] = ("3DSP", R.SpatialPyramid3D)
    return fw


#: keywords the benchmark itself passes to every framework
RESERVED = ("random_state", "n_codebooks", "device", "progress")


def check_options(frameworks: dict, fw_options) -> None:
    """Refuse ``--fw-options`` the frameworks would reject, before any form is computed.

    ``fw_options`` maps a framework key to its keywords; a key not among
    ``frameworks`` (``{key: (label, class)}``), a keyword the benchmark sets
    itself, or one the framework's constructor does not take is a
    ``SystemExit`` that names it and the accepted ones.
    """
    if not isinstance(fw_options, dict) or not all(isinstance(v, dict) for v in fw_options.values()):
        raise SystemExit(f"--fw-options must be a JSON object of objects, like {{\"3dsp\": {{\"resolution\": 256}}}};"
                         f" got {fw_options!r}")
    for fkey, options in fw_options.items():
        if fkey not in frameworks:
            continue  # options of a framework not run (or not installed) are kept for the record only
        cls = frameworks[fkey][1]
        for bad in RESERVED:
            if bad in options:
                raise SystemExit(f"--fw-options for {fkey} may not set {bad!r}: the benchmark sets it (use --seeds)")
        params = inspect.signature(cls).parameters
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            continue
        unknown = sorted(set(options) - set(params))
        if unknown:
            ok = ", ".join(k for k in params if k not in RESERVED)
            raise SystemExit(f"--fw-options for {fkey}: {cls.__name__} takes no {', '.join(map(repr, unknown))};"
                             f" it takes {ok}")


def consecutive_runs(seeds) -> list:
    """``[3, 0, 1, 5]`` -> ``[[0, 1], [3], [5]]``: the seeds one framework call can fit together."""
    runs = []
    for s in sorted(set(int(x) for x in seeds)):
        if runs and s == runs[-1][-1] + 1:
            runs[-1].append(s)
        else:
            runs.append([s])
    return runs


def _seed_paths(fkey, options, seeds, form_keys, version, cache: Cache) -> dict:
    """``{seed: path}`` of each seed's cached distance matrix (:func:`cache.retrieval_key`)."""
    return {s: cache.retrieval_path(fkey, retrieval_key(fkey, options, s, form_keys, version)) for s in seeds}


def distance_matrices(fkey: str, cls, forms, form_keys, seeds, *, options: dict, cache: Cache, version: str,
                      device, progress: bool = False, log=print):
    """``({seed: D}, computed_seeds, seconds)`` for one framework on one method's forms.

    Raises whatever the framework raises (the caller records it as a failure).
    """
    check_options({fkey: (fkey, cls)}, {fkey: options})
    paths = _seed_paths(fkey, options, seeds, form_keys, version, cache)
    out, missing = {}, []
    for s in seeds:
        z = load_npz(paths[s])
        if z is not None:
            out[s] = z["D"]
        else:
            missing.append(s)
    seconds = 0.0
    for run in consecutive_runs(missing):
        t0 = time.perf_counter()
        fw = cls(device=device, progress=progress, random_state=run[0], n_codebooks=len(run), **options)
        fw.distance_matrix(forms)
        Ds = getattr(fw, "distance_matrices_", None)
        if Ds is None or len(Ds) != len(run):
            raise RuntimeError(f"{fkey} returned {0 if Ds is None else len(Ds)} matrices for {len(run)} seeds")
        dt = time.perf_counter() - t0
        seconds += dt
        for s, D in zip(run, Ds):
            atomic_savez(paths[s], D=np.asarray(D, dtype=np.float64),
                         seconds=dt / len(run))
            out[s] = np.asarray(D, dtype=np.float64)
    return {s: out[s] for s in seeds}, missing, seconds


class SeedResults:
    """Scores of one (framework, method) over the codebook seeds: mean, sd and every seed's figures."""

    def __init__(self, per_seed: dict, n: int, failed_forms: int, pose=None):
        self.per_seed = per_seed  # seed -> RetrievalScores
        self.n = n
        self.failed_forms = failed_forms
        self.pose = pose or {}  # seed -> PoseConfusion

    def mean(self, k: str) -> float:
        return float(np.mean([getattr(s, k) for s in self.per_seed.values()]))

    def sd(self, k: str) -> float:
        return float(np.std([getattr(s, k) for s in self.per_seed.values()]))

    def pr(self):
        P = np.stack([np.asarray(s.pr_precision) for s in self.per_seed.values()])
        return P.mean(axis=0), P.std(axis=0)

    def as_dict(self) -> dict:
        d = {"n": self.n, "failed_forms": self.failed_forms,
             "mean": {k: self.mean(k) for k in METRICS}, "sd": {k: self.sd(k) for k in METRICS},
             "per_seed": {str(s): sc.as_dict() for s, sc in self.per_seed.items()}}
        if self.pose:
            d["pose_confusion"] = {str(s): pc.as_dict() for s, pc in self.pose.items()}
        return d


def _matrices_task(fkey, cls, arrays, form_keys, seeds, **kw):
    """:func:`distance_matrices` in a worker process; the forms travel as ``(V, F, name)`` arrays."""
    from canonforms.canon import Mesh

    return distance_matrices(fkey, cls, [Mesh(V, F, name) for V, F, name in arrays], form_keys, seeds, **kw)




def _interleaved(plan):
    """The pairs in submission order: the frameworks alternated (CM-BOF runs on about two cores of
    its own, 3DSP on one, so a CM-BOF and a 3DSP matrix side by side keep a 2-core host busy)."""
    by_fw = {}
    for item in plan:
        by_fw.setdefault(item[0], []).append(item)
    out, queues = [], list(by_fw.values())
    while any(queues):
        for q in queues:
            if q:
                out.append(q.pop(0))
    return out


def run_retrieval(ds, methods, forms, info, frameworks, *, seeds, fw_options, cache: Cache, version: str,
                  device, progress=True, log=print, shared_poses=False, psb_dir=None, jobs: int = 1,
                  cuda_wait: str | None = "auto"):
    """Every framework on every method.  Returns ``(results, failures)``.

    ``results[(fkey, method)]`` is a :class:`SeedResults`; ``failures`` lists
    ``(framework label, method, message)`` for framework errors.  Missing
    forms are left out of the ranking (logged, counted in the tables); the
    ``psb_dir`` matrix of such a method then comes with its own ``.cla`` of the
    models it ranks.  With ``jobs > 1`` the matrices that are not cached are
    computed in that many spawned processes on a host device, in two on a GPU
    (the frameworks alternated, so the host-bound CM-BOF of one method runs
    beside the 3DSP of another); results, log lines and files come in the
    same order, with the same values, as with ``jobs = 1``.  ``cuda_wait``:
    the CUDA wait policy of those processes (:func:`forms.worker_init`).
    """
    from tqdm import tqdm

    from canonforms.retrieval import evaluate, pose_confusion, write_cla, write_psb_matrix

    results, failures = {}, []
    labels_all = np.asarray(ds.labels)
    plan = []  # (fkey, method, indices of the forms that exist), in the tables' order
    for fkey in frameworks:
        for m in methods:
            flabel = frameworks[fkey][0]
            ok = [i for i, f in enumerate(forms[m]) if f is not None]
            n_fail = len(ds.meshes) - len(ok)
            if n_fail:
                log(f"{flabel}/{m}: {n_fail} form(s) missing; ranking the {len(ok)} that exist")
            if len(ok) < 2 or len(set(labels_all[ok].tolist())) < 2:
                failures.append((flabel, m, f"only {len(ok)} form(s) in {len(set(labels_all[ok].tolist()))}"
                                 " class(es): nothing to rank"))
                continue
            plan.append((fkey, m, ok))

    def job(fkey, m, ok):
        """The forms one (framework, method) ranks, their cache keys, and distance_matrices' keywords."""
        kw = {"options": fw_options.get(fkey, {}), "cache": cache, "version": version, "device": device}
        return [forms[m][i] for i in ok], [info[m][i]["key"] for i in ok], kw

    pool, futures = None, {}
    todo = [(fkey, m, ok) for fkey, m, ok in plan
            if not all(p.is_file() for p in _seed_paths(fkey, fw_options.get(fkey, {}), seeds, job(fkey, m, ok)[1],
                                                       version, cache).values())]
    # on a GPU at most two processes: the frameworks alternate, so a CM-BOF run (bounded by the host's
    # SIFT threads) overlaps a 3DSP run (mostly device work) instead of queueing behind it
    workers = min(jobs, _GPU_RETRIEVAL_PROCESSES) if _is_gpu(device) else jobs
    if workers > 1 and len(todo) > 1:
        pool = process_pool(workers, device, cuda_wait)
        for fkey, m, ok in _interleaved(todo):
            fs, keys, kw = job(fkey, m, ok)
            arrays = [(f.vertices, f.faces, f.name) for f in fs]
            futures[(fkey, m)] = pool.submit(_matrices_task, fkey, frameworks[fkey][1], arrays, keys, seeds, **kw)
    bar = tqdm(plan, desc=f"retrieval {ds.name}", unit="run", disable=not progress)
    try:
        for fkey, m, ok in bar:
            flabel = frameworks[fkey][0]
            n_fail = len(ds.meshes) - len(ok)
            try:
                if (fkey, m) in futures:
                    Ds, computed, secs = futures.pop((fkey, m)).result()
                else:
                    fs, keys, kw = job(fkey, m, ok)
                    Ds, computed, secs = distance_matrices(fkey, frameworks[fkey][1], fs, keys, seeds, **kw)
            except Exception as exc:  # a framework failing on a method's forms is recorded, never fatal
                import traceback

                msg = f"{type(exc).__name__}: {exc}"
                log(f"FAILED {flabel} on {m}: {msg}\n{traceback.format_exc(limit=4)}")
                failures.append((flabel, m, msg))
                continue
            labels = labels_all[ok]
            per = {s: evaluate(D, labels) for s, D in Ds.items()}
            pose = {}
            if shared_poses:
                poses = np.asarray(ds.poses)[ok]
                pose = {s: pose_confusion(D, labels, poses) for s, D in Ds.items()}
            r = SeedResults(per, len(ok), n_fail, pose)
            results[(fkey, m)] = r
            if psb_dir is not None:
                psb_dir.mkdir(parents=True, exist_ok=True)
                write_psb_matrix(psb_dir / f"{fkey}_{m}.psb", Ds[seeds[0]])
                if n_fail:  # the matrix ranks only the forms that exist: its own .cla lists them, in its order
                    write_cla(psb_dir / f"{fkey}_{m}.cla", [ds.meshes[i].name for i in ok], list(labels))
            log(f"{flabel:7s} {m:22s} " + " ".join(f"{k.upper()} {r.mean(k):.2f}+-{r.sd(k):.2f}" for k in METRICS)
                + (f"  ({secs:.1f} s for seed(s) {computed})" if computed else "  (cached)"))
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return results, failures
