"""bench/run.py, the benchmark's command line (bench/benchmark/): resume, failures, Dask, several sets.

One tiny configuration throughout: the built-in ``synthetic`` set at 300
vertices, 12 models (4 classes x 3 subjects), CM-BOF with a 64-pixel view,
a 40-word codebook and 30 features a view, two codebook seeds; figures off.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from benchmark import main  # noqa: E402
from benchmark.data import parse_specs, stratified_limit  # noqa: E402
from benchmark.frameworks import consecutive_runs  # noqa: E402
from conftest import BACKENDS  # noqa: E402

#: the run's first backend ("cpu" here; "cuda:0" on the GPU box, whose Warp has no CPU compiler)
DEVICE = ["--device", BACKENDS[0]]

PLUGIN = str(ROOT / "tests" / "data" / "bench_plugin.py")
FW = json.dumps({"cmbof": {"resolution": 64, "n_words": 40, "max_features_per_view": 30, "pose_resolution": 32}})
BASE = ["--dataset", "synthetic", "--n-vertices", "300", "--size", '{"n_classes": 4, "n_subjects": 3}',
        "--frameworks", "cmbof", "--fw-options", FW, "--seeds", "0,1", "--jobs", "1", "--no-progress",
        "--no-figures", "--plugin", PLUGIN] + DEVICE
METHODS = ["--methods", "gps,fast_mds,bench_slow,bench_broken,bench_flaky"]


def _retrieval(out: Path, sub="synthetic_full"):
    with open(out / sub / "retrieval.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {(r["framework"], r["method"]): r for r in rows}


def _same_tables(a: Path, b: Path):
    ra, rb = _retrieval(a), _retrieval(b)
    assert ra.keys() == rb.keys()
    for k in ra:
        for col, va in ra[k].items():
            vb = rb[k][col]
            if va in ("", vb):
                assert va == vb, (k, col, va, vb)
            else:
                assert float(va) == pytest.approx(float(vb), abs=1e-12), (k, col, va, vb)
    sa = (a / "synthetic_full" / "retrieval_per_seed.csv").read_text()
    sb = (b / "synthetic_full" / "retrieval_per_seed.csv").read_text()
    assert sa == sb


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted local run: every later run's tables must equal its tables."""
    out = tmp_path_factory.mktemp("bench_ref")
    assert main(BASE + METHODS + ["--out", str(out)]) == 0
    return out


def test_failing_method_is_shown_not_fatal(reference):
    tab = _retrieval(reference)
    assert tab[("cmbof", "bench_broken")]["n"] == "0"  # every form failed: no ranking, shown as failed
    assert tab[("cmbof", "bench_flaky")]["failed_forms"] == "4"  # subject 1 of each of the 4 classes
    assert tab[("cmbof", "bench_flaky")]["n"] == "8"
    assert tab[("cmbof", "gps")]["failed_forms"] == "0" and tab[("cmbof", "gps")]["n"] == "12"
    from canonforms.retrieval import read_cla, read_psb_matrix

    dist = reference / "synthetic_full" / "distances"
    ranked = read_cla(dist / "cmbof_bench_flaky.cla")  # the flaky matrix's own .cla: the 8 models it ranks
    assert len(ranked) == 8 and not any("_s1_" in name for name, _ in ranked)
    assert read_psb_matrix(dist / "cmbof_bench_flaky.psb").shape == (8, 8)
    assert not (dist / "cmbof_gps.cla").exists()  # nothing failed: the data set's .cla is the one
    md = (reference / "synthetic_full" / "table_retrieval_cmbof.md").read_text()
    assert "| Broken (test) | failed:" in md
    t7 = {r["method"]: r for r in csv.DictReader(open(reference / "synthetic_full" / "timings.csv"))}
    assert t7["bench_broken"]["failed"] == "12" and t7["bench_flaky"]["failed"] == "4"
    assert t7["gps"]["failed"] == "0"
    res = (reference / "synthetic_full" / "results.md").read_text()
    assert "deliberate failure of the test plugin" in res and "Form failures: 16" in res
    log = (reference / "log.txt").read_text()
    assert log.count("FAILED bench_broken") == 12 and "Traceback" in log
    js = json.loads((reference / "synthetic_full" / "results.json").read_text())
    per = js["retrieval"]["cmbof/gps"]["per_seed"]
    assert set(per) == {"0", "1"}
    mean_nn = js["retrieval"]["cmbof/gps"]["mean"]["nn"]
    assert mean_nn == pytest.approx(np.mean([per[s]["nn"] for s in per]))


def test_kill_and_resume(reference, tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "bench" / "run.py")] + BASE + METHODS + ["--out", str(out)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    slow = out / "cache" / "forms" / "bench_slow"
    t0 = time.time()
    try:
        while not (slow.is_dir() and len(list(slow.glob("*.npz"))) >= 3):
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.time() - t0 < 90, "no forms cached in 90 s"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    done = {p: p.stat().st_mtime_ns for p in (out / "cache" / "forms").rglob("*.npz")}
    n_slow = len(list(slow.glob("*.npz")))
    assert 3 <= n_slow < 12  # killed midway through the slow row
    from benchmark.cache import load_npz

    assert all(load_npz(p) is not None for p in done)  # atomic writes: no half-written result under its name
    assert main(BASE + METHODS + ["--out", str(out)]) == 0
    for p, mt in done.items():  # finished work untouched
        assert p.stat().st_mtime_ns == mt, p
    log = (out / "log.txt").read_text().split("--- run ")[-1]
    assert f"forms synthetic_full: {len(done)} cached, {60 - len(done)} to compute" in log
    _same_tables(reference, out)
    # a third run recomputes nothing: every form and every (framework, method, seed) matrix is cached
    assert main(BASE + METHODS + ["--out", str(out)]) == 0
    log = (out / "log.txt").read_text().split("--- run ")[-1]
    assert "forms synthetic_full: 60 cached, 0 to compute" in log
    assert "for seed(s)" not in log and log.count("(cached)") == 4
    _same_tables(reference, out)


def test_two_jobs_same_tables(reference, tmp_path):
    """--jobs 2: forms and the retrieval matrices in two spawned processes, the same tables."""
    out = tmp_path / "jobs2"
    args = list(BASE)
    args[args.index("--jobs") + 1] = "2"
    assert main(args + METHODS + ["--out", str(out)]) == 0
    _same_tables(reference, out)
    log = (out / "log.txt").read_text()
    assert log.count("for seed(s) [0, 1]") == 4  # every matrix computed (by the workers), none cached
    meta = json.loads((out / "synthetic_full" / "results.json").read_text())["meta"]
    assert meta["cuda_wait"] == "auto"  # recorded; it acts only on CUDA runs (tests/test_cuda_wait.py)


def test_dask_local_cluster_same_tables(reference, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        assert main(BASE + METHODS + ["--out", str(out), "--scheduler", cluster.scheduler_address]) == 0
    assert "forms on the Dask cluster" in (out / "log.txt").read_text()
    _same_tables(reference, out)


def test_several_datasets_index(tmp_path):
    out = tmp_path / "multi"
    args = ["--dataset", "synthetic,synthetic_humans", "--n-vertices", "300", "--limit", "6", "--methods", "gps",
            "--frameworks", "cmbof", "--fw-options", FW, "--seeds", "0", "--jobs", "1", "--no-progress",
            "--no-figures", "--out", str(out)] + DEVICE
    assert main(args) == 0
    index = (out / "index.md").read_text()
    links = [line.split("](")[1].rstrip(")") for line in index.splitlines() if line.startswith("- [")]
    assert links and all((out / link).is_file() for link in links)
    for sub in ("synthetic_full", "synthetic_humans_full"):
        assert f"{sub}/table_retrieval_cmbof.md" in links and f"{sub}/table7_timing.md" in links
    assert "synthetic_humans_full/table6_pose.md" in links  # shared poses: Table 6
    assert "synthetic_full/table6_pose.md" not in links
    assert len(list(csv.DictReader(open(out / "synthetic_full" / "retrieval.csv")))) == 1


def test_paper_protocol_sizes(tmp_path):
    out = tmp_path / "paper"
    args = ["--dataset", "synthetic", "--n-vertices", "1700", "--size", '{"n_classes": 2, "n_subjects": 2}',
            "--methods", "original,fast_mds,yusuf", "--frameworks", "none", "--protocol", "both", "--jobs", "1",
            "--no-progress", "--no-figures", "--out", str(out)] + DEVICE
    assert main(args) == 0
    full = {r["method"]: r for r in csv.DictReader(open(out / "synthetic_full" / "timings.csv"))}
    pap = {r["method"]: r for r in csv.DictReader(open(out / "synthetic_paper" / "timings.csv"))}
    n_full = float(full["original"]["mean_vertices"])
    assert n_full > 1600
    for m in ("original", "fast_mds", "yusuf"):
        assert float(full[m]["mean_vertices"]) == n_full
    assert float(pap["original"]["mean_vertices"]) == n_full  # not a simplified row
    assert float(pap["fast_mds"]["mean_vertices"]) == n_full  # at or below 2,000: runs as loaded
    assert float(pap["yusuf"]["mean_vertices"]) == pytest.approx(1500, rel=0.03)  # simplified to 1,500
    assert "| Yusuf |" in (out / "synthetic_paper" / "table7_timing.md").read_text()
    assert "protocols side by side" in (out / "index.md").read_text()


def test_parse_specs_and_limit():
    s = parse_specs("synthetic,synthetic_humans+noise,tosca:/data/TOSCA", variant=None)
    assert [(x.name, x.variant, x.layout) for x in s] == [
        ("synthetic", None, None), ("synthetic_humans", "noise", None), ("/data/TOSCA", None, "tosca")]
    assert [x.label for x in s][:2] == ["synthetic", "synthetic_humans_noise"]
    with pytest.raises(SystemExit, match="variant"):
        parse_specs("synthetic+wobble")
    with pytest.raises(SystemExit, match="twice"):
        parse_specs("synthetic,synthetic")
    labels = np.repeat(np.arange(17), 4)
    sel = stratified_limit(labels, 12)
    counts = np.bincount(labels[sel])
    assert sel.size == 12 and set(counts[counts > 0]) == {2}
    sel = stratified_limit(labels, 7)
    assert sel.size == 7 and np.bincount(labels[sel])[np.bincount(labels[sel]) > 0].min() >= 2
    assert stratified_limit(labels, 100).size == 68
    assert consecutive_runs([3, 0, 1, 5]) == [[0, 1], [3], [5]]


def test_folder_layouts(tmp_path):
    """``LAYOUT:PATH`` specs on tiny fake folders: a PSB folder (.cla) and a TOSCA one (class from the name)."""
    from canonforms.canon.io import save_mesh
    from canonforms.retrieval import load_dataset

    ds = load_dataset("synthetic", size={"n_classes": 2, "n_subjects": 2}, n_vertices=300, progress=False)
    ds.to_folder(tmp_path / "psbset")
    (tmp_path / "toscaset").mkdir()
    for i, (m, c) in enumerate(zip(ds.meshes, ds.labels)):
        save_mesh(m, tmp_path / "toscaset" / f"{c}{i}.off")
    out = tmp_path / "out"
    args = ["--dataset", f"psb:{tmp_path / 'psbset'},tosca:{tmp_path / 'toscaset'}", "--methods", "gps",
            "--frameworks", "none", "--jobs", "1", "--no-progress", "--no-figures", "--out", str(out)] + DEVICE
    assert main(args) == 0
    for sub in ("psbset_psb_full", "toscaset_tosca_full"):
        t7 = {r["method"]: r for r in csv.DictReader(open(out / sub / "timings.csv"))}
        assert t7["gps"]["models"] == "4" and t7["gps"]["failed"] == "0"
    assert "toscaset_tosca_full/table7_timing.md" in (out / "index.md").read_text()


def test_bad_fw_options_refused_before_forms(tmp_path):
    """A misspelt or reserved framework keyword stops the run at once, naming it; nothing is computed."""
    from benchmark.frameworks import available_frameworks, check_options

    fws = available_frameworks()
    with pytest.raises(SystemExit, match="takes no 'n_wrods'"):
        check_options(fws, {"cmbof": {"n_wrods": 40}})
    with pytest.raises(SystemExit, match="may not set 'random_state'"):
        check_options(fws, {"cmbof": {"random_state": 3}})
    with pytest.raises(SystemExit, match="JSON object of objects"):
        check_options(fws, {"cmbof": 40})
    check_options(fws, json.loads(FW))
    out = tmp_path / "bad"
    argv = [a if a != FW else json.dumps({"cmbof": {"n_wrods": 40}}) for a in BASE]
    with pytest.raises(SystemExit, match="n_wrods"):
        main(argv + ["--methods", "gps", "--out", str(out)])
    assert not (out / "cache").exists() or not any((out / "cache").rglob("*.npz"))


def test_sweep_stale_tmp(tmp_path):
    """A killed writer's old ``*.tmp`` goes at the next run; a young one (a live writer) stays."""
    from benchmark.cache import Cache, atomic_savez

    cache = Cache(tmp_path / "cache")
    assert cache.sweep_stale() == 0  # no folder yet
    kept = atomic_savez(cache.form_path("gps", "k1"), X=np.zeros(3))
    old = cache.form_path("gps", "k2").with_suffix(".npz.123.tmp")
    young = cache.form_path("gps", "k3").with_suffix(".npz.456.tmp")
    old.write_bytes(b"half")
    young.write_bytes(b"half")
    os.utime(old, (time.time() - 7200, time.time() - 7200))
    assert cache.sweep_stale(max_age_s=3600) == 1
    assert not old.exists() and young.exists() and kept.exists()


def test_fw_options_laid_over_defaults():
    from benchmark.cli import DEFAULT_FW_OPTIONS, _with_defaults

    got = _with_defaults({"3dsp": {"resolution": 256}, "cmbof": {"n_words": 40}})
    assert got["3dsp"] == {**DEFAULT_FW_OPTIONS["3dsp"], "resolution": 256}
    assert got["cmbof"] == {"n_words": 40}
    assert _with_defaults({}) == DEFAULT_FW_OPTIONS and _with_defaults({}) is not DEFAULT_FW_OPTIONS


def test_form_versions_follow_each_methods_sources():
    """A method's cache key hashes its own import closure: editing one row's code keeps the others' forms."""
    from benchmark.cache import form_versions, method_sources

    import canonforms.canon.methods.yusuf as yusuf_mod
    from canonforms.canon import METHODS

    names = {m: {p.name for p in method_sources(m)} for m in ("gps", "yusuf", "classic_mds")}
    for m, files in names.items():
        assert "registry.py" in files and "forms.py" in files, m
    assert Path(yusuf_mod.__file__).resolve() in method_sources("yusuf")
    assert "unfold.cl" in names["yusuf"] and "unfold_global.py" in names["yusuf"]  # kernels and .cl reached
    assert "yusuf.py" not in names["gps"] and "unfold.py" not in names["gps"] and "smacof" not in str(
        method_sources("gps"))
    assert "mds.py" in names["classic_mds"] and "yusuf.py" not in names["classic_mds"]
    v = form_versions(["gps", "yusuf"])
    assert set(v) == {"gps", "yusuf"} and v["gps"] != v["yusuf"] and v == form_versions(["gps", "yusuf"])
    if "bench_flaky" in METHODS:  # the plugin (loaded by other tests here): its own file counts
        assert any(p.name == "bench_plugin.py" for p in method_sources("bench_flaky"))
