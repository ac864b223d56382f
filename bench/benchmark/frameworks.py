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

__all__ = ["available_frameworks", "check_options", "consecutive_runs", "distance_matrices", "RetrievalPool",
           "retrieval_workers", "run_retrieval", "SeedResults"]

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


def _ranked(ds, forms_m):
    """``(ok, n_fail, reason)``: the indices of the forms that exist and, when they cannot be ranked, why."""
    labels_all = np.asarray(ds.labels)
    ok = [i for i, f in enumerate(forms_m) if f is not None]
    n_fail = len(ds.meshes) - len(ok)
    n_cls = len(set(labels_all[ok].tolist()))
    reason = None if len(ok) >= 2 and n_cls >= 2 else f"only {len(ok)} form(s) in {n_cls} class(es): nothing to rank"
    return ok, n_fail, reason


def _job(fkey, forms_m, info_m, ok, *, fw_options, cache, version, device):
    """The forms one (framework, method) ranks, their cache keys, and distance_matrices' keywords."""
    kw = {"options": fw_options.get(fkey, {}), "cache": cache, "version": version, "device": device}
    return [forms_m[i] for i in ok], [info_m[i]["key"] for i in ok], kw


def _all_cached(fkey, keys, *, seeds, fw_options, cache, version) -> bool:
    return all(p.is_file() for p in _seed_paths(fkey, fw_options.get(fkey, {}), seeds, keys, version, cache).values())


def _submit(pool, fkey, cls, fs, keys, seeds, kw):
    arrays = [(f.vertices, f.faces, f.name) for f in fs]
    return pool.submit(_matrices_task, fkey, cls, arrays, keys, seeds, **kw)


def retrieval_workers(jobs: int, device) -> int:
    """Processes computing retrieval matrices: ``jobs`` on a host device, at most
    :data:`_GPU_RETRIEVAL_PROCESSES` on a GPU (see :func:`run_retrieval`)."""
    return min(jobs, _GPU_RETRIEVAL_PROCESSES) if _is_gpu(device) else jobs


class RetrievalPool:
    """Retrieval matrices computed ahead, in spawned processes, while the driver does other work.

    The benchmark's ``--overlap`` mode: as soon as every form of a method is
    cached, :meth:`submit` queues that method's (framework, method) jobs that
    are not cached -- the same jobs, with the same forms and keys, that
    :func:`run_retrieval` would run -- under a ``tag`` naming the (data set,
    protocol); :func:`run_retrieval` given this pool and tag takes their
    futures instead of computing the matrices.  A matrix depends on its forms,
    options and seed only, so the tables do not depend on when it was computed.
    """

    def __init__(self, workers: int, device=None, cuda_wait: str | None = "blocking"):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self._pool = process_pool(workers, device, cuda_wait)
        self._futures = {}

    def submit(self, tag, ds, method, forms_m, info_m, frameworks, *, seeds, fw_options, cache: Cache,
               version: str, device) -> int:
        """Queue ``method``'s uncached matrices, one job a framework.  Returns how many were queued."""
        ok, _, reason = _ranked(ds, forms_m)
        if reason is not None:
            return 0  # run_retrieval records it
        n = 0
        for fkey, (_, cls) in frameworks.items():
            fs, keys, kw = _job(fkey, forms_m, info_m, ok, fw_options=fw_options, cache=cache, version=version,
                                device=device)
            if (tag, fkey, method) in self._futures or _all_cached(fkey, keys, seeds=seeds, fw_options=fw_options,
                                                                   cache=cache, version=version):
                continue
            self._futures[(tag, fkey, method)] = _submit(self._pool, fkey, cls, fs, keys, seeds, kw)
            n += 1
        return n

    def take(self, tag, fkey, method):
        """The future of a queued job (removed from the pool's list), or None."""
        return self._futures.pop((tag, fkey, method), None)

    def close(self):
        self._pool.shutdown(cancel_futures=True)


def run_retrieval(ds, methods, forms, info, frameworks, *, seeds, fw_options, cache: Cache, version: str,
                  device, progress=True, log=print, shared_poses=False, psb_dir=None, jobs: int = 1,
                  ahead: RetrievalPool | None = None, tag=None, cuda_wait: str | None = "blocking"):
    """Every framework on every method.  Returns ``(results, failures)``.

    ``results[(fkey, method)]`` is a :class:`SeedResults`; ``failures`` lists
    ``(framework label, method, message)`` for framework errors.  Missing
    forms are left out of the ranking (logged, counted in the tables); the
    ``psb_dir`` matrix of such a method then comes with its own ``.cla`` of the
    models it ranks.  With ``jobs > 1`` the matrices that are not cached are
    computed in that many spawned processes on a host device, in two on a GPU
    (the frameworks alternated, so the host-bound CM-BOF of one method runs
    beside the 3DSP of another); results, log lines and files come in the
    same order, with the same values, as with ``jobs = 1``.  Jobs that
    ``ahead`` (a :class:`RetrievalPool`) holds under ``tag`` are taken from it.
    ``cuda_wait``: the CUDA wait policy of the spawned processes (:func:`forms.worker_init`).
    """
    from tqdm import tqdm

    from canonforms.retrieval import evaluate, pose_confusion, write_cla, write_psb_matrix

    results, failures = {}, []
    labels_all = np.asarray(ds.labels)
    plan = []  # (fkey, method, future from `ahead` or None, indices of the forms that exist), in the tables' order
    for fkey in frameworks:
        for m in methods:
            flabel = frameworks[fkey][0]
            ok, n_fail, reason = _ranked(ds, forms[m])
            if n_fail:
                log(f"{flabel}/{m}: {n_fail} form(s) missing; ranking the {len(ok)} that exist")
            if reason is not None:
                failures.append((flabel, m, reason))
                continue
            plan.append((fkey, m, ahead.take(tag, fkey, m) if ahead is not None else None, ok))
    opts = {"fw_options": fw_options, "cache": cache, "version": version, "device": device}

    def job(fkey, m, ok):
        return _job(fkey, forms[m], info[m], ok, **opts)

    pool = None
    futures = {(fkey, m): fut for fkey, m, fut, _ in plan if fut is not None}
    todo = [(fkey, m, ok) for fkey, m, fut, ok in plan
            if fut is None and not _all_cached(fkey, job(fkey, m, ok)[1], seeds=seeds, fw_options=fw_options,
                                               cache=cache, version=version)]
    # on a GPU at most two processes: the frameworks alternate, so a CM-BOF run (bounded by the host's
    # SIFT threads) overlaps a 3DSP run (mostly device work) instead of queueing behind it
    workers = retrieval_workers(jobs, device)
    if workers > 1 and len(todo) > 1:
        pool = process_pool(workers, device, cuda_wait)
        for fkey, m, ok in _interleaved(todo):
            fs, keys, kw = job(fkey, m, ok)
            futures[(fkey, m)] = _submit(pool, fkey, frameworks[fkey][1], fs, keys, seeds, kw)
    bar = tqdm(plan, desc=f"retrieval {ds.name}", unit="run", disable=not progress)
    try:
        for fkey, m, _, ok in bar:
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
