"""The form stage: every method on every mesh, cached, on local processes or a Dask cluster.

One task is one (mesh, method) pair, or one mesh and all its methods with
``--reuse-geodesics`` (the MDS rows then share the mesh's all-pairs geodesic
matrix).  A worker computes and returns the forms; the driver process writes
each into the cache as it arrives (:func:`cache.atomic_savez`), so workers
need no shared file system and an interrupted run loses only the tasks in
flight.  With ``--jobs N`` the tasks run in N spawned processes on any device:
on a GPU they share the card (one CUDA context each), which keeps its SMs busy
while other processes do a row's host work (sorting, isotonic regression,
skeleton extraction, sparse factorisations); each all-pairs job's memory plan
reads the card's free memory when it starts, so N jobs of the largest meshes
may need ``--jobs 1``.  A method raising on a mesh is a *failed* record (its error and
traceback go to the log and the tables), cached like a result so that a
rerun does not repeat a long failing computation (``--retry-failed`` does).

Protocols
---------
``full``   every method on the meshes as loaded.
``paper``  the paper's simplifications (:data:`paper.PAPER_SIMPLIFICATION`):
           the mesh is decimated (:func:`canonforms.canon.meshops.simplify`,
           quadric edge collapse) to the row's size *before* the method runs
           and the form of the simplified mesh is what the frameworks rank,
           as in the paper; meshes already at or below the size run as they
           are.  The decimation is not timed (the paper's Table 7 times the
           methods on the simplified meshes).
"""

from __future__ import annotations

import sys
import time
import traceback
from dataclasses import dataclass

import numpy as np

from .cache import Cache, atomic_savez, form_key, load_npz
from .paper import PAPER_SIMPLIFICATION
from .plugins import load_plugins

__all__ = ["PROTOCOLS", "FormSpec", "compute_forms", "form_specs", "gather_forms", "process_pool", "run_task",
           "worker_init"]

PROTOCOLS = ("full", "paper")


@dataclass(frozen=True)
class FormSpec:
    """How one method runs under one protocol: its keyword parameters and the pre-simplification."""

    method: str
    params: dict
    simplify: int | None

    def effective_simplify(self, n_vertices: int) -> int | None:
        """The decimation target for a mesh of ``n_vertices``: None when it is already small enough."""
        return self.simplify if self.simplify is not None and n_vertices > self.simplify else None

    def key_params(self, n_vertices: int) -> dict:
        """The cache key's parameters: a protocol that leaves the mesh as loaded shares its forms."""
        return {"params": self.params, "simplify": self.effective_simplify(n_vertices)}


def form_specs(methods, protocol: str) -> dict:
    """``{method: FormSpec}`` of ``protocol`` (``full`` or ``paper``)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    return {m: FormSpec(m, {}, PAPER_SIMPLIFICATION.get(m) if protocol == "paper" else None) for m in methods}


# ----------------------------------------------------------------------------- worker side

def run_task(task: dict) -> list:
    """Worker: the task's methods on its mesh.  Returns one record (dict) per method.

    A record holds ``idx``, ``method``, ``status`` (``done`` / ``failed``),
    ``seconds``, ``message``, and for ``done`` the form's ``vertices`` and
    ``faces`` and ``n_used`` (the vertex count the method ran on).  The task
    holds only built-in types and arrays (``specs``: ``(method, params,
    decimation target or None)``) so that a Dask worker that cannot import
    this package unpickles it.
    """
    from canonforms.canon import Mesh

    load_plugins(task.get("plugins", ()))  # a spawned process or Dask worker registers them too
    mesh = Mesh(task["V"], task["F"], task["name"])
    out = []
    if task["reuse"]:
        from canonforms.canon.geodesics import reuse_all_pairs

        with reuse_all_pairs():
            for spec in task["specs"]:
                out.append(_one_form(task["idx"], mesh, spec, task["device"]))
    else:
        for spec in task["specs"]:
            out.append(_one_form(task["idx"], mesh, spec, task["device"]))
    return out


def _one_form(idx, mesh, spec, device) -> dict:
    from canonforms.canon import canonical_form

    method, params, target = spec
    rec = {"idx": idx, "method": method}
    t0 = time.perf_counter()
    try:
        work = mesh
        if target is not None:
            from canonforms.canon.meshops import simplify

            work = simplify(mesh, int(target))
        t0 = time.perf_counter()
        cf = canonical_form(work, method, device=device, **params)
        rec.update(status="done", seconds=time.perf_counter() - t0, message="",
                   vertices=np.asarray(cf.vertices, dtype=np.float64),
                   faces=np.asarray(work.faces, dtype=np.int64), n_used=int(work.n_vertices))
    except Exception as exc:  # one method failing on one mesh is recorded, never fatal
        rec.update(status="failed", seconds=time.perf_counter() - t0,
                   message=f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}")
    return rec


# ----------------------------------------------------------------------------- driver side

def _save(cache: Cache, key: str, rec: dict) -> None:
    path = cache.form_path(rec["method"], key)
    if rec["status"] == "done":
        atomic_savez(path, vertices=rec["vertices"], faces=rec["faces"], seconds=rec["seconds"],
                     n_used=rec["n_used"], status="done")
    else:
        atomic_savez(path, seconds=rec["seconds"], status="failed", message=rec["message"])


def worker_init(cuda_wait: str | None) -> None:
    """A spawned worker's start: on a CUDA run, set how its CUDA context waits for the GPU
    (:func:`canonforms.kernels.cuda_wait.set_cuda_wait`) before its first CUDA work."""
    if cuda_wait is not None:
        from canonforms.kernels.cuda_wait import set_cuda_wait

        set_cuda_wait(cuda_wait)


def process_pool(workers: int, device, cuda_wait: str | None):
    """``workers`` spawned processes; on a CUDA ``device`` each first sets the ``cuda_wait`` policy."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=worker_init,
                               initargs=(cuda_wait if _is_gpu(device) else None,))


class _Executor:
    """Local processes (``jobs``), a Dask client (``scheduler``) or the driver itself."""

    def __init__(self, jobs: int, scheduler: str | None, device: str, log, cuda_wait: str | None = "auto"):
        self.kind, self.pool, self.client = "serial", None, None
        self.resources = None
        if scheduler:
            try:
                from dask.distributed import Client
            except ImportError as exc:
                raise SystemExit("--scheduler needs dask: pip install 'canonforms[dask]'") from exc
            self.client = Client(scheduler)
            self.kind = "dask"
            if _is_gpu(device):
                workers = self.client.scheduler_info().get("workers", {})
                if not any((w.get("resources") or {}).get("GPU", 0) >= 1 for w in workers.values()):
                    self.client.close()
                    raise SystemExit(
                        f"--device {device} with --scheduler: no worker offers the GPU resource; start one"
                        " worker a card: CUDA_VISIBLE_DEVICES=i dask worker ADDRESS --nworkers 1"
                        " --nthreads 1 --resources GPU=1")
                self.resources = {"GPU": 1}
            log(f"forms on the Dask cluster at {scheduler}"
                f" ({len(self.client.scheduler_info().get('workers', {}))} workers"
                + (", one GPU task a worker)" if self.resources else ")"))
        elif jobs > 1:
            self.pool = process_pool(jobs, device, cuda_wait)
            self.kind = "processes"

    def map_unordered(self, tasks):
        if self.kind == "serial":
            for t in tasks:
                yield run_task(t)
        elif self.kind == "processes":
            from concurrent.futures import as_completed

            futures = [self.pool.submit(run_task, t) for t in tasks]
            for f in as_completed(futures):
                yield f.result()
        else:
            from dask.distributed import as_completed

            import cloudpickle

            kw = {"resources": self.resources} if self.resources else {}
            # the workers import canonforms but not this package (bench/benchmark/): each task is
            # shipped as a cloudpickle payload holding run_task by value, which calls it when unpickled
            for name in (__package__, __name__):
                if name not in cloudpickle.list_registry_pickle_by_value():
                    cloudpickle.register_pickle_by_value(sys.modules[name])
            futures = [self.client.submit(cloudpickle.loads, cloudpickle.dumps(_Call(run_task, t)), pure=False, **kw)
                       for t in tasks]
            for f in as_completed(futures):
                yield f.result()

    def close(self):
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)
        if self.client is not None:
            self.client.close()


class _Call:
    """``fn(*args)`` on unpickling: a task that runs wherever ``cloudpickle.loads`` does."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def __reduce__(self):
        return self.fn, self.args


def _is_gpu(device) -> bool:
    return bool(device) and str(device).startswith("cuda")


def _version_of(version, method: str) -> str:
    """``version`` is one code version for every method, or ``{method: version}``
    (:func:`cache.form_versions`)."""
    return version[method] if isinstance(version, dict) else version


def compute_forms(meshes, specs: dict, *, cache: Cache, version, device: str, jobs: int = 1,
                  scheduler: str | None = None, reuse_geodesics: bool = False, retry_failed: bool = False,
                  progress: bool = True, log=print, desc: str = "canonical forms", plugins=(),
                  cuda_wait: str | None = "auto") -> dict:
    """Compute every missing (mesh, method) form into ``cache``.  Returns counts.

    ``{"cached": c, "computed": n, "failed": f}``: forms found in the cache,
    forms computed now (failures included) and the failures among them.
    ``cuda_wait``: the CUDA wait policy of the local worker processes (:func:`worker_init`).
    """
    from tqdm import tqdm

    methods = list(specs)
    todo = {}  # mesh index -> [spec, ...]
    keys = {}
    cached = 0
    for i, mesh in enumerate(meshes):
        for m in methods:
            key = form_key(mesh.fingerprint, m, specs[m].key_params(mesh.n_vertices), _version_of(version, m))
            keys[(i, m)] = key
            path = cache.form_path(m, key)
            if path.is_file():
                z = load_npz(path)
                if z is not None and (str(z["status"]) == "done" or not retry_failed):
                    cached += 1
                    continue
            sp = specs[m]
            todo.setdefault(i, []).append((m, dict(sp.params), sp.effective_simplify(mesh.n_vertices)))
    tasks = []
    for i, ss in todo.items():
        mesh = meshes[i]
        base = {"idx": i, "V": mesh.vertices, "F": mesh.faces, "name": mesh.name, "device": device,
                "reuse": reuse_geodesics, "plugins": tuple(plugins)}
        if reuse_geodesics:
            tasks.append(dict(base, specs=ss))
        else:
            tasks.extend(dict(base, specs=[s]) for s in ss)
    n_todo = sum(len(t["specs"]) for t in tasks)
    log(f"{desc}: {cached} cached, {n_todo} to compute")
    counts = {"cached": cached, "computed": 0, "failed": 0}
    if not tasks:
        return counts
    ex = _Executor(jobs, scheduler, device, log, cuda_wait)
    bar = tqdm(total=cached + n_todo, initial=cached, desc=desc, unit="form", disable=not progress)
    try:
        for recs in ex.map_unordered(tasks):
            for rec in recs:
                _save(cache, keys[(rec["idx"], rec["method"])], rec)
                counts["computed"] += 1
                if rec["status"] == "failed":
                    counts["failed"] += 1
                    log(f"FAILED {rec['method']} on {meshes[rec['idx']].name}: {rec['message'].rstrip()}")
            bar.update(len(recs))
    finally:
        bar.close()
        ex.close()
    return counts


def gather_forms(meshes, specs: dict, *, cache: Cache, version):
    """``forms[m]``: list of Mesh (None where failed or missing), ``info[m]``: per-mesh dicts.

    ``info[m][i]`` is ``{"seconds", "n_used", "status", "message", "key"}``.
    """
    forms, info = {}, {}
    for m, spec in specs.items():
        fs, inf = [], []
        for mesh in meshes:
            key = form_key(mesh.fingerprint, m, spec.key_params(mesh.n_vertices), _version_of(version, m))
            z = load_npz(cache.form_path(m, key))
            if z is None:
                fs.append(None)
                inf.append({"status": "missing", "seconds": None, "n_used": None, "message": "not computed",
                            "key": key})
            elif str(z["status"]) == "done":
                from canonforms.canon import Mesh

                fs.append(Mesh(z["vertices"], z["faces"], mesh.name))
                inf.append({"status": "done", "seconds": float(z["seconds"]), "n_used": int(z["n_used"]),
                            "message": "", "key": key})
            else:
                fs.append(None)
                inf.append({"status": "failed", "seconds": float(z["seconds"]), "n_used": None,
                            "message": str(z["message"]), "key": key})
        forms[m], info[m] = fs, inf
    return forms, info
