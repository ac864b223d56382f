"""load_mesh / save_mesh: round trips for every format, hand-written variants, every broken file."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from canonforms.canon import Mesh, MeshReport, load_mesh, save_mesh
from canonforms.canon.io import MeshFileError
from meshes import OCTA_F, OCTA_V


@pytest.fixture
def mesh(rng):
    # perturbed octahedron plus one unreferenced vertex: coordinates with
    # full float64 mantissas, and a vertex a sloppy loader would drop
    V = np.vstack([OCTA_V + rng.normal(scale=0.1, size=OCTA_V.shape), [[3.25, -1e-300, 7e10]]])
    return Mesh(V, OCTA_F, "octa")


# -- round trips -------------------------------------------------------------------


@pytest.mark.parametrize("suffix, kw", [(".off", {}), (".obj", {}), (".ply", {"binary": True}),
                                        (".ply", {"binary": False}), (".mat", {})])
def test_round_trip_exact(tmp_path, mesh, suffix, kw):
    p = save_mesh(mesh, tmp_path / f"cat0{suffix}", **kw)
    m = load_mesh(p)
    assert m.V.dtype == np.float64 and m.F.dtype == np.int64
    assert np.array_equal(m.V, mesh.V), "vertices must round-trip bit for bit"
    assert np.array_equal(m.F, mesh.F)
    assert m.name == "cat0"
    assert m.metadata["source"] == str(tmp_path / f"cat0{suffix}")
    assert m.metadata["format"] == suffix[1:]
    assert m.metadata["n_triangles_added"] == 0
    rep = m.metadata["report"]
    assert isinstance(rep, MeshReport)
    assert rep.unreferenced_vertices.tolist() == [6]


def test_round_trip_stl(tmp_path, mesh):
    p = save_mesh(mesh, tmp_path / "s.stl")
    assert p.stat().st_size == 84 + 50 * mesh.n_faces
    raw = load_mesh(p)
    # STL has no shared vertices: three per face, in face order
    assert raw.n_vertices == 3 * mesh.n_faces
    assert np.array_equal(raw.F, np.arange(3 * mesh.n_faces).reshape(-1, 3))
    np.testing.assert_allclose(raw.V[raw.F], mesh.V[mesh.F], rtol=1e-7, atol=1e-7)  # float32
    assert raw.V[raw.F].astype(np.float32).tobytes() == mesh.V[mesh.F].astype(np.float32).tobytes()
    assert raw.metadata["report"].n_components == mesh.n_faces  # every face its own island
    welded = load_mesh(p, merge_vertices=True)
    assert welded.n_vertices == 6 and welded.n_faces == 8
    # same triangles, renumbered in order of first appearance
    np.testing.assert_allclose(welded.V[welded.F], mesh.V[mesh.F], rtol=1e-7, atol=1e-7)
    assert welded.metadata["report"].is_watertight
    assert welded.metadata["vertex_map"].shape == (24,)


def test_ascii_stl(tmp_path):
    text = (
        "solid t\n"
        " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n"
        "  endloop\n endfacet\n"
        " facet normal 0 0 1\n  outer loop\n   vertex 1 0 0\n   vertex 1 1 0\n   vertex 0 1 0\n"
        "  endloop\n endfacet\n"
        "endsolid t\n"
    )
    p = tmp_path / "a.stl"
    p.write_text(text)
    m = load_mesh(p)
    assert m.n_vertices == 6 and m.n_faces == 2
    w = load_mesh(p, merge_vertices=True)
    assert w.n_vertices == 4
    assert w.V.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    assert w.F.tolist() == [[0, 1, 2], [1, 3, 2]]


def test_merge_vertices_on_indexed_formats_is_identity_when_nothing_repeats(tmp_path, mesh):
    p = save_mesh(mesh, tmp_path / "a.off")
    m = load_mesh(p, merge_vertices=True)
    assert np.array_equal(m.V, mesh.V) and np.array_equal(m.F, mesh.F)
    assert m.metadata["vertex_map"].tolist() == list(range(7))


def test_validate_false_skips_report(tmp_path, mesh):
    p = save_mesh(mesh, tmp_path / "a.obj")
    assert "report" not in load_mesh(p, validate=False).metadata
    assert load_mesh(p, name="x").name == "x"


def test_suffix_case_insensitive(tmp_path, mesh):
    p = save_mesh(mesh, tmp_path / "UP.OFF")
    assert load_mesh(p).n_faces == 8


# -- TOSCA .mat -----------------------------------------------------------------------


def _write_tosca_v73(path, V, F, *, userblock=True, name="surface"):
    """Write a .mat v7.3 file the way MATLAB does (HDF5, column-major, double)."""
    import h5py

    kw = {"userblock_size": 512} if userblock else {}
    with h5py.File(path, "w", **kw) as h:
        g = h.create_group(name)
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        for k, col in zip("XYZ", V.T):
            d = g.create_dataset(k, data=col[None, :])  # MATLAB (n, 1) is HDF5 (1, n)
            d.attrs["MATLAB_class"] = np.bytes_("double")
        d = g.create_dataset("TRIV", data=(F + 1).astype(np.float64).T)  # (m, 3) -> (3, m)
        d.attrs["MATLAB_class"] = np.bytes_("double")
    if userblock:
        hdr = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 ."
        with open(path, "r+b") as f:
            f.write(hdr.ljust(116, b" ") + b"\x00" * 8 + struct.pack("<H", 0x0200) + b"IM")


@pytest.mark.parametrize("userblock", [True, False])
def test_tosca_v73_hdf5(tmp_path, mesh, userblock):
    p = tmp_path / "david0.mat"
    _write_tosca_v73(p, mesh.V, mesh.F, userblock=userblock)
    m = load_mesh(p)
    assert np.array_equal(m.V, mesh.V) and np.array_equal(m.F, mesh.F)
    assert m.name == "david0"


def test_tosca_v5_other_struct_name_and_int_triv(tmp_path, mesh):
    import scipy.io

    p = tmp_path / "horse3.mat"
    shape = {"X": mesh.V[:, 0], "Y": mesh.V[:, 1], "Z": mesh.V[:, 2], "TRIV": (mesh.F + 1).astype(np.int32)}
    scipy.io.savemat(str(p), {"meta": np.arange(3.0), "shape": shape})
    m = load_mesh(p)
    assert np.array_equal(m.V, mesh.V) and np.array_equal(m.F, mesh.F)


def test_tosca_missing_fields(tmp_path):
    import scipy.io

    p = tmp_path / "bad.mat"
    scipy.io.savemat(str(p), {"surface": {"X": np.zeros(3), "Y": np.zeros(3)}})
    with pytest.raises(MeshFileError, match=r"bad\.mat: no struct with fields X, Y, Z, TRIV.*surface"):
        load_mesh(p)


def test_tosca_zero_based_triv_is_out_of_range(tmp_path, mesh):
    import scipy.io

    p = tmp_path / "zero.mat"
    surf = {"X": mesh.V[:, 0], "Y": mesh.V[:, 1], "Z": mesh.V[:, 2], "TRIV": mesh.F.astype(float)}
    scipy.io.savemat(str(p), {"surface": surf})  # 0-based: index -1 after the 1-based shift
    with pytest.raises(MeshFileError, match=r"zero\.mat: faces index out of range.*min -1"):
        load_mesh(p)


# -- OFF variants ------------------------------------------------------------------------


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_coff_with_rgba_columns(tmp_path):
    p = _write(tmp_path, "c.off", "COFF\n4 2 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n"
               "0 1 0 0 0 255 255\n1 1 0 9 9 9 9\n3 0 1 2\n3 1 3 2 0.5 0.5 0.5\n")
    m = load_mesh(p)
    assert m.V.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    assert m.F.tolist() == [[0, 1, 2], [1, 3, 2]]


def test_noff_quads_comments_and_inline_counts(tmp_path):
    p = _write(tmp_path, "n.off", "# exported by hand\nNOFF 5 2 0\n"
               "0 0 0  0 0 1\n1 0 0 0 0 1\n1 1 0 0 0 1   # a comment\n\n0 1 0 0 0 1\n2 2 0 0 0 1\n"
               "4 0 1 2 3\n3 1 4 2\n")
    m = load_mesh(p)
    assert m.n_vertices == 5
    assert m.F.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]  # quad split as a fan
    assert m.metadata["n_triangles_added"] == 1


def test_cnoff_and_stoff_headers(tmp_path):
    body = "3 1 0\n0 0 0 1 1 1 1 1 1 1\n1 0 0 1 1 1 1 1 1 1\n0 1 0 1 1 1 1 1 1 1\n3 0 1 2\n"
    for hdr in ("CNOFF", "STOFF", "STCNOFF"):
        m = load_mesh(_write(tmp_path, f"{hdr}.off", f"{hdr}\n{body}"))
        assert m.F.tolist() == [[0, 1, 2]]


def test_obj_variants(tmp_path):
    p = _write(tmp_path, "o.obj", "# c\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 0 1 0 0.1 0.2 0.3\n"
               "v 5 5 5\nv 1 1 0\nvt 0 0\nvn 0 0 1\ng a\ns off\nf 1/1/1 2/1/1 3/1/1\n"
               "f -4//1 -1//1 -3//1\nf 1 2 5 3\nl 1 2\n")
    m = load_mesh(p)
    assert m.n_vertices == 5  # the unreferenced vertex 4 (1-based) is kept
    assert m.F.tolist() == [[0, 1, 2], [1, 4, 2], [0, 1, 4], [0, 4, 2]]
    assert m.metadata["report"].unreferenced_vertices.tolist() == [3]


def test_ply_quads_triangulated(tmp_path):
    p = _write(tmp_path, "q.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n"
               "property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
               "end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    m = load_mesh(p)
    assert m.n_faces == 2 and m.metadata["n_triangles_added"] == 1
    assert m.metadata["report"].n_boundary_edges == 4


# -- broken files ------------------------------------------------------------------------


def test_missing_file(tmp_path):
    p = tmp_path / "nope.off"
    with pytest.raises(FileNotFoundError, match="nope.off"):
        load_mesh(p)


def test_unknown_suffix(tmp_path):
    p = _write(tmp_path, "m.xyz", "1 2 3\n")
    with pytest.raises(MeshFileError, match=r"m\.xyz: unknown mesh format '\.xyz'"):
        load_mesh(p)
    assert issubclass(MeshFileError, ValueError)


def test_save_unknown_suffix(tmp_path, mesh):
    with pytest.raises(ValueError, match="unknown mesh format"):
        save_mesh(mesh, tmp_path / "a.vtk")
    with pytest.raises(TypeError):
        save_mesh(OCTA_V, tmp_path / "a.off")


OFF_OK = "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("OFF\n", "no vertex/face counts"),
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n", "truncated: header says 4 vertices, file has 2"),
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n", "truncated: header says 2 faces, file has 1"),
        ("OFF\n4 2 0\n0 0 0\n1 zero 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n", "line 4: cannot read vertex"),
        ("OFF\n4 2 0\n0 0 0\n1 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n", "line 4: cannot read vertex"),
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 x 2\n", "line 8: cannot read face"),
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n2 1 3\n", "line 8: face needs at least 3"),
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 4 2\n", r"out of range.*max 4"),
        ("OFF\nfour two\n", "bad counts"),
        ("PLY\n4 2 0\n", "not an OFF file"),
        ("4OFF\n1 1 0\n", "non-3D"),
        ("OFF BINARY\n", "binary OFF"),
        ("OFF\n1 1 0\nnan 0 0\n3 0 0 0\n", "NaN/inf"),
        ("OFF\n0 0 0\n", "empty"),
    ],
)
def test_broken_off(tmp_path, text, match):
    p = _write(tmp_path, "broken.off", text)
    with pytest.raises(MeshFileError, match=r"^broken\.off: .*" + match):
        load_mesh(p)


def test_off_ok_control(tmp_path):
    assert load_mesh(_write(tmp_path, "ok.off", OFF_OK)).n_faces == 2


def test_binary_garbage_as_off(tmp_path):
    p = tmp_path / "g.off"
    p.write_bytes(bytes(np.random.default_rng(3).integers(0, 256, 300, dtype=np.uint8)))
    with pytest.raises(MeshFileError, match=r"^g\.off: "):
        load_mesh(p)


@pytest.mark.parametrize(
    "text, match",
    [
        ("v 0 0 0\nv 1 0\n", "line 2: vertex needs 3"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "line 4: face needs at least 3"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "1-based, got 0"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 a\n", "cannot read face corner 'a'"),
        ("v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", "line 2: cannot read vertex"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", r"out of range.*max 3"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", r"out of range.*min -1"),
        ("f 1 2 3\n", "no vertices"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
    ],
)
def test_broken_obj(tmp_path, text, match):
    p = _write(tmp_path, "b.obj", text)
    with pytest.raises(MeshFileError, match=r"^b\.obj: .*" + match):
        load_mesh(p)


def test_broken_ply(tmp_path, mesh):
    good = save_mesh(mesh, tmp_path / "good.ply").read_bytes()
    (tmp_path / "trunc.ply").write_bytes(good[: len(good) - 40])
    with pytest.raises(MeshFileError, match=r"^trunc\.ply: PLY parse failed"):
        load_mesh(tmp_path / "trunc.ply")
    (tmp_path / "garb.ply").write_text("ply\nformat ascii 1.0\nwhat is this\n")
    with pytest.raises(MeshFileError, match=r"^garb\.ply: "):
        load_mesh(tmp_path / "garb.ply")
    (tmp_path / "notply.ply").write_text("OFF\n")
    with pytest.raises(MeshFileError, match=r"^notply\.ply: not a PLY file"):
        load_mesh(tmp_path / "notply.ply")
    (tmp_path / "points.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                                         "property float y\nproperty float z\nend_header\n0 0 0\n")
    with pytest.raises(MeshFileError, match=r"^points\.ply: "):
        load_mesh(tmp_path / "points.ply")


def test_broken_stl(tmp_path, mesh):
    good = save_mesh(mesh, tmp_path / "good.stl").read_bytes()
    (tmp_path / "trunc.stl").write_bytes(good[:-10])
    with pytest.raises(MeshFileError, match=r"^trunc\.stl: binary STL of 474 bytes does not match"):
        load_mesh(tmp_path / "trunc.stl")
    (tmp_path / "tiny.stl").write_bytes(b"\x01\x02\x03")
    with pytest.raises(MeshFileError, match=r"^tiny\.stl: not an STL file"):
        load_mesh(tmp_path / "tiny.stl")
    ascii_trunc = "solid t\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n"
    (tmp_path / "at.stl").write_text(ascii_trunc)
    with pytest.raises(MeshFileError, match=r"^at\.stl: truncated ASCII STL"):
        load_mesh(tmp_path / "at.stl")
    (tmp_path / "two.stl").write_text(ascii_trunc + "  endloop\n endfacet\nendsolid t\n")
    with pytest.raises(MeshFileError, match=r"^two\.stl: line 6: facet has 2 vertices"):
        load_mesh(tmp_path / "two.stl")
    (tmp_path / "empty.stl").write_text("solid t\nendsolid t\n")
    with pytest.raises(MeshFileError, match=r"^empty\.stl: .*empty"):
        load_mesh(tmp_path / "empty.stl")


def test_broken_mat(tmp_path, mesh):
    (tmp_path / "g.mat").write_bytes(b"hello world, not matlab" * 10)
    with pytest.raises(MeshFileError, match=r"^g\.mat: not a MATLAB \.mat file"):
        load_mesh(tmp_path / "g.mat")
    good = save_mesh(mesh, tmp_path / "good.mat").read_bytes()
    (tmp_path / "t.mat").write_bytes(good[: len(good) // 2])
    with pytest.raises(MeshFileError, match=r"^t\.mat: MATLAB v5 parse failed"):
        load_mesh(tmp_path / "t.mat")
    (tmp_path / "h.mat").write_bytes(b"MATLAB 7.3 MAT-file".ljust(600, b" "))
    with pytest.raises(MeshFileError, match=r"^h\.mat: MATLAB v7.3 \(HDF5\) open failed"):
        load_mesh(tmp_path / "h.mat")


def test_directory_is_not_a_mesh(tmp_path):
    d = tmp_path / "dir.off"
    d.mkdir()
    with pytest.raises(MeshFileError, match="is a directory"):
        load_mesh(d)


def test_data_folder_meshes_load():
    """The awkward files in tests/data load and report what they are."""
    from pathlib import Path

    data = Path(__file__).parent / "data"
    fin = load_mesh(data / "fin.off")
    assert fin.metadata["report"].n_nonmanifold_edges == 1
    bowtie = load_mesh(data / "bowtie.obj")
    assert bowtie.metadata["report"].nonmanifold_vertices.tolist() == [0]
    soup = load_mesh(data / "tetra_soup.stl", merge_vertices=True)
    assert soup.n_vertices == 4 and soup.metadata["report"].is_watertight
