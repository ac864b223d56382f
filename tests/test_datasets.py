"""Dataset container, load_dataset("synthetic"), and the folder loaders on small fixture layouts."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import Mesh, save_mesh
from canonforms.retrieval import Dataset, load_dataset
from canonforms.retrieval.datasets import (
    SHREC07_CLASSES,
    load_faust,
    load_psb_folder,
    load_shrec,
    load_tosca,
)
from canonforms.retrieval.psb import write_cla


def _icosa(scale=1.0, name="") -> Mesh:
    t = (1 + 5**0.5) / 2
    V = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return Mesh(V * scale, F, name)


def _broken_off(path):
    path.write_text("OFF\n12 20 0\n0 0 0\n1 1 1\n")  # truncated: header promises 12 vertices
    return path


def _assert_failed(ds, path_part, reason_part):
    hits = [(p, r) for p, r in ds.failures if path_part in p]
    assert hits, f"{path_part} not in failures {ds.failures}"
    assert any(reason_part in r for _, r in hits), hits


# ---------------------------------------------------------------------------
# the container
# ---------------------------------------------------------------------------
def test_dataset_container():
    ms = [_icosa(s, f"m{i}") for i, s in enumerate((1, 2, 3, 4, 5))]
    ds = Dataset("t", ms, ["b", "a", "b", "c", "a"], subjects=["x", "y", "x", "z", "y"], poses=[0, 1, 2, 0, 1],
                 failures=[("bad.off", "truncated")])
    assert len(ds) == 5 and ds[2] is ms[2] and list(ds) == ms
    assert ds.classes == ["b", "a", "c"]
    assert ds.class_indices.tolist() == [0, 1, 0, 2, 1]
    assert ds.labels.dtype.kind == "U" and not ds.labels.flags.writeable
    sub = ds.subset(np.array([False, True, False, True, True]))
    assert sub.labels.tolist() == ["a", "c", "a"] and sub.poses.tolist() == [1, 0, 1]
    assert sub.subjects.tolist() == ["y", "z", "y"] and sub.failures == ds.failures
    assert ds.subset([4, 0]).names == ["m4", "m0"]
    assert ds.subset(slice(1, 3)).names == ["m1", "m2"]
    assert len(ds.subset([])) == 0
    text = ds.summary()
    assert "5 meshes, 3 classes" in text and "bad.off: truncated" in text
    with pytest.raises(ValueError, match="one label per mesh"):
        Dataset("t", ms, ["a"])
    with pytest.raises(ValueError, match="one pose per mesh"):
        Dataset("t", ms, list("abcde"), poses=[0])
    with pytest.raises(ValueError, match="must be a Mesh"):
        Dataset("t", [np.zeros((3, 3))], ["a"])
    with pytest.raises(ValueError, match="out of range"):
        ds.subset([7])
    with pytest.raises(ValueError, match="mask"):
        ds.subset(np.array([True, False]))


# ---------------------------------------------------------------------------
# synthetic
# ---------------------------------------------------------------------------
SMALL = dict(n_classes=2, n_subjects=2, n_poses=2, n_vertices=300)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return load_dataset("synthetic", size=SMALL, progress=False, cache=False)


def test_load_synthetic_tags(synth):
    assert synth.name == "synthetic" and len(synth) == 8 and not synth.failures
    assert synth.classes == ["cat", "dog"]
    assert synth.subjects.tolist()[:4] == ["cat_s0", "cat_s0", "cat_s1", "cat_s1"]
    assert synth.poses.tolist() == [0, 1, 0, 1] * 2
    assert all(m.n_vertices == 300 for m in synth)
    assert synth.info["n_vertices"] == 300 and synth.info["layout"] == "synthetic"
    # re-meshed by default: no two models share connectivity
    assert synth.info["remesh"] is True and not synth.info["shared_poses"]
    assert len({m.metadata["connectivity"] for m in synth}) == len(synth)


def test_load_synthetic_humans_tags_and_shared_poses():
    ds = load_dataset("synthetic_humans", size=dict(n_subjects=3, n_poses=2, n_vertices=300), progress=False,
                      cache=False)
    assert ds.name == "synthetic_humans" and len(ds) == 6 and not ds.failures
    assert ds.classes == ["human_00", "human_01", "human_02"]
    assert ds.subjects.tolist() == ds.labels.tolist()
    assert ds.poses.tolist() == [0, 1] * 3
    assert ds.info["shared_poses"] is True and ds.info["bodies"] == ["man", "woman", "child"]
    assert len({m.metadata["connectivity"] for m in ds}) == len(ds)
    with pytest.raises(ValueError, match="unknown synthetic_humans size parameter"):
        load_dataset("synthetic_humans", size={"n_classes": 3})
    with pytest.raises(ValueError, match="does not apply"):
        load_dataset("synthetic_humans", layout="psb")


def test_load_synthetic_sizes_and_errors():
    with pytest.raises(ValueError, match="size must be one of"):
        load_dataset("synthetic", size="huge")
    with pytest.raises(ValueError, match="unknown synthetic size parameter"):
        load_dataset("synthetic", size={"n_legs": 3})
    with pytest.raises(ValueError, match="variant"):
        load_dataset("synthetic", size=dict(SMALL, n_classes=1, n_subjects=1), variant="sparkle", cache=False)
    ds = load_dataset("synthetic", size=dict(SMALL, n_classes=1, n_subjects=1, n_poses=1), variant="noise",
                      progress=False, cache=False)
    assert ds.name == "synthetic_noise" and ds[0].metadata["variant"] == "noise"


def test_to_folder_roundtrip_through_psb_loader(synth, tmp_path):
    cla = synth.to_folder(tmp_path / "out")
    assert cla.exists() and cla.suffix == ".cla"
    ds = load_dataset(tmp_path / "out", progress=False)  # a .cla: detected as PSB layout
    assert ds.info["layout"] == "psb" and not ds.failures
    assert ds.labels.tolist() == synth.labels.tolist()
    for a, b in zip(ds, synth):
        assert a.name == b.name
        assert np.array_equal(a.faces, b.faces) and np.array_equal(a.vertices, b.vertices)


# ---------------------------------------------------------------------------
# PSB folder
# ---------------------------------------------------------------------------
def test_psb_folder_with_missing_and_broken_models(tmp_path):
    root = tmp_path / "psb"
    for k, s in ((1, 1.0), (2, 2.0), (3, 3.0)):
        d = root / "db" / "0" / f"m{k}"
        d.mkdir(parents=True)
        save_mesh(_icosa(s), d / f"m{k}.off")
    _broken_off(root / "db" / "0" / "m4.off")
    write_cla(root / "classes.cla", ["1", "2", "3", "4", "5"], ["human", "human", "ant", "ant", "fish"])
    ds = load_psb_folder(root, progress=False)
    assert ds.names == ["m1", "m2", "m3"]
    assert ds.labels.tolist() == ["human", "human", "ant"]
    assert ds[1].bbox_diagonal == pytest.approx(2 * _icosa().bbox_diagonal)
    assert ds[0].metadata["class"] == "human"
    assert len(ds.failures) == 2
    _assert_failed(ds, "m4.off", "truncated")
    _assert_failed(ds, "5", "no mesh file")
    # explicit cla_path and load_dataset's auto-detection agree
    ds2 = load_dataset(root, cla_path=root / "classes.cla", progress=True)
    assert ds2.names == ds.names and ds2.failures == ds.failures


# ---------------------------------------------------------------------------
# TOSCA
# ---------------------------------------------------------------------------
@pytest.fixture
def tosca(tmp_path):
    root = tmp_path / "tosca"
    root.mkdir()
    save_mesh(_icosa(1), root / "cat0.off")
    save_mesh(_icosa(1.1), root / "cat1.off")
    save_mesh(_icosa(2), root / "dog3.mat")
    save_mesh(_icosa(9), root / "dog3.off")  # same stem: the .mat wins
    m = _icosa(3)
    np.savetxt(root / "centaur2.vert", m.vertices)
    np.savetxt(root / "centaur2.tri", m.faces + 1, fmt="%d")  # TOSCA ASCII: 1-based
    save_mesh(_icosa(1.01), root / "cat0_noise.off")
    _broken_off(root / "wolf0.off")
    save_mesh(_icosa(1), root / "readme.off")
    return root


def test_tosca_names_classes_poses_and_failures(tosca):
    ds = load_tosca(tosca, progress=False)
    assert ds.names == ["cat0", "cat1", "centaur2", "dog3"]
    assert ds.labels.tolist() == ["cat", "cat", "centaur", "dog"]
    assert ds.poses.tolist() == [0, 1, 2, 3]
    assert ds.subjects.tolist() == ["cat", "cat", "centaur", "dog"]
    assert ds[3].bbox_diagonal == pytest.approx(2 * _icosa().bbox_diagonal)  # from dog3.mat
    assert ds[2].metadata["format"] == "vert+tri"
    assert np.array_equal(ds[2].faces, _icosa().faces)
    _assert_failed(ds, "wolf0.off", "truncated")
    _assert_failed(ds, "readme.off", "does not follow TOSCA naming")
    noisy = load_tosca(tosca, variant="noise", progress=False)
    assert noisy.names == ["cat0_noise"] and noisy.labels.tolist() == ["cat"]
    assert len(load_tosca(tosca, variant="all", progress=False)) == 5
    auto = load_dataset(tosca, progress=False)
    assert auto.info["layout"] == "tosca" and auto.names == ds.names


# ---------------------------------------------------------------------------
# FAUST
# ---------------------------------------------------------------------------
def test_faust_subject_and_pose_from_the_id(tmp_path):
    reg = tmp_path / "MPI-FAUST" / "training" / "registrations"
    reg.mkdir(parents=True)
    for k in (0, 13, 27):
        save_mesh(_icosa(1 + k / 100), reg / f"tr_reg_{k:03d}.ply")
    (reg / "tr_reg_099.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\n")
    save_mesh(_icosa(), reg / "notes.ply")
    ds = load_faust(tmp_path, progress=False)
    assert ds.names == ["tr_reg_000", "tr_reg_013", "tr_reg_027"]
    assert ds.subjects.tolist() == ["0", "1", "2"]
    assert ds.poses.tolist() == [0, 3, 7]
    assert ds.labels.tolist() == ["subject_0", "subject_1", "subject_2"]
    _assert_failed(ds, "tr_reg_099.ply", "")
    _assert_failed(ds, "notes.ply", "is not tr_reg_NNN")
    assert load_dataset(tmp_path, progress=False).info["layout"] == "faust"


# ---------------------------------------------------------------------------
# SHREC layouts
# ---------------------------------------------------------------------------
def test_shrec15_layout(tmp_path):
    db = tmp_path / "SHREC15NonRigidTestDB"
    kit = tmp_path / "SHREC15_Non-rigid_ToolKit"
    db.mkdir()
    kit.mkdir()
    for k in (0, 1, 3):
        save_mesh(_icosa(1 + k), db / f"T{k}.off")
    _broken_off(db / "T2.off")
    write_cla(kit / "test.cla", ["0", "1", "2", "3"], ["alien", "ants", "alien", "ants"])
    write_cla(kit / "train.cla", ["0"], ["alien"])  # the toolkit's split file: not the one to use
    ds = load_shrec(tmp_path, 2015, progress=False)
    assert ds.names == ["T0", "T1", "T3"] and ds.labels.tolist() == ["alien", "ants", "ants"]
    _assert_failed(ds, "T2.off", "truncated")
    assert ds.info["cla"].endswith("test.cla")
    auto = load_dataset(tmp_path, progress=False)
    assert auto.info["layout"] == "shrec15" and auto.names == ds.names


def test_shrec11_and_shrec14_layouts(tmp_path):
    d11 = tmp_path / "s11"
    d11.mkdir()
    for k in (5, 9):
        save_mesh(_icosa(), d11 / f"T{k}.off")
    write_cla(d11 / "categories.cla", ["9", "5"], ["hand", "octopus"])
    ds = load_shrec(d11, 2011, progress=False)
    assert ds.names == ["T9", "T5"] and ds.labels.tolist() == ["hand", "octopus"]
    d14 = tmp_path / "Real"
    (d14 / "Data").mkdir(parents=True)
    for k in range(3):
        save_mesh(_icosa(1 + k), d14 / "Data" / f"{k}.obj")
    _broken_off(d14 / "Data" / "3.off")
    write_cla(tmp_path / "Real_test.cla", ["0", "1", "2", "3"], ["s0", "s0", "s1", "s1"])
    ds = load_shrec(d14, 14, cla_path=tmp_path / "Real_test.cla", progress=False)
    assert ds.names == ["0", "1", "2"] and ds.labels.tolist() == ["s0", "s0", "s1"]
    _assert_failed(ds, "3.off", "truncated")
    with pytest.raises(ValueError, match="no .cla"):
        load_shrec(d14, 2014)


def test_shrec07_layout(tmp_path):
    for k in (1, 20, 21, 400):
        save_mesh(_icosa(), tmp_path / f"{k}.off")
    save_mesh(_icosa(), tmp_path / "401.off")
    ds = load_shrec(tmp_path, 2007, progress=False)
    assert ds.names == ["1", "20", "21", "400"]
    assert ds.labels.tolist() == ["human", "human", "cup", SHREC07_CLASSES[-1]]
    _assert_failed(ds, "401.off", "outside SHREC'07")
    assert load_dataset(tmp_path, progress=False).info["layout"] == "shrec07"


def test_load_dataset_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_dataset(tmp_path / "nowhere")
    save_mesh(_icosa(), tmp_path / "cat0.off")
    with pytest.raises(ValueError, match="layout must be one of"):
        load_dataset(tmp_path, layout="modelnet")
    with pytest.raises(ValueError, match="synthetic data sets only"):
        load_dataset(tmp_path, size="small")
    with pytest.raises(ValueError, match="variant"):
        load_dataset(tmp_path, layout="faust", variant="noise")
    with pytest.raises(ValueError, match="year"):
        load_shrec(tmp_path, 2010)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no mesh files"):
        load_dataset(empty)
