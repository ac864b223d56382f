"""validate_mesh: every bad array raises its named error; every report field on awkward meshes."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import Mesh, MeshError, MeshReport, NonManifoldError, validate_mesh
from canonforms.canon.validate import vertex_components
from meshes import OCTA_F, OCTA_V

# -- small awkward meshes ------------------------------------------------------------


def grid(nx=3, ny=3):
    """Open (nx x ny)-vertex planar grid, two triangles a cell, consistently oriented."""
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="xy")
    V = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(nx * ny)])
    F = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            b, c, d = a + 1, a + nx, a + nx + 1
            F += [[a, b, d], [a, d, c]]
    return V, np.array(F)


def test_octahedron_is_clean():
    r = validate_mesh(OCTA_V, OCTA_F)
    assert isinstance(r, MeshReport)
    assert (r.n_vertices, r.n_faces, r.n_edges) == (6, 8, 12)
    assert r.euler_characteristic == 2
    assert r.is_clean and r.is_manifold and r.is_edge_manifold and r.is_watertight
    assert r.is_oriented and r.is_connected
    assert r.n_boundary_loops == 0 and r.n_boundary_edges == 0
    assert r.component_labels.tolist() == [0] * 6
    for arr in (r.degenerate_faces, r.duplicate_faces, r.unreferenced_vertices, r.nonmanifold_vertices):
        assert arr.size == 0 and arr.dtype == np.int64
    assert r.nonmanifold_edges.shape == (0, 2)
    assert "clean" in r.summary() and "watertight" in r.summary()
    assert r.require(manifold=True, watertight=True, connected=True, oriented=True, no_degenerate=True) is r


def test_mesh_and_arrays_agree():
    r1 = validate_mesh(Mesh(OCTA_V, OCTA_F, "octa"))
    r2 = validate_mesh(OCTA_V, OCTA_F)
    assert r1.name == "octa" and r1.summary().startswith("octa: ")
    assert r1.summary()[len("octa: "):] == r2.summary()


def test_report_arrays_are_read_only():
    r = validate_mesh(OCTA_V, OCTA_F)
    with pytest.raises(ValueError):
        r.component_labels[0] = 5


# -- raised errors ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "V, F, match",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "empty: it has no vertices"),
        (OCTA_V, np.zeros((0, 3), int), "empty: it has no faces"),
        (OCTA_V[:, :2], OCTA_F, r"vertices must be \(n, 3\), got shape \(6, 2\)"),
        (OCTA_V.ravel(), OCTA_F, r"vertices must be \(n, 3\), got shape \(18,\)"),
        (OCTA_V, OCTA_F[:, :2], r"faces must be \(m, 3\) int, got shape \(8, 2\)"),
        (OCTA_V, OCTA_F.ravel(), r"faces must be \(m, 3\) int, got shape \(24,\)"),
    ],
)
def test_bad_shapes(V, F, match):
    with pytest.raises(ValueError, match=match):
        validate_mesh(V, F)


def test_quads_rejected_with_shape():
    F4 = np.array([[0, 1, 2, 3]])
    with pytest.raises(ValueError, match=r"faces must be \(m, 3\) int, got shape \(1, 4\)"):
        validate_mesh(OCTA_V, F4)


@pytest.mark.parametrize(
    "V, F, match",
    [
        (OCTA_V.astype(str), OCTA_F, "dtype"),
        (OCTA_V.astype(complex), OCTA_F, "dtype"),
        (OCTA_V > 0, OCTA_F, "dtype bool"),
        (OCTA_V, OCTA_F.astype(str), "dtype"),
        (OCTA_V, OCTA_F > 0, "dtype bool"),
        (OCTA_V, OCTA_F + 0.5, "non-integral"),
    ],
)
def test_bad_dtypes(V, F, match):
    with pytest.raises(ValueError, match=match):
        validate_mesh(V, F)


def test_integral_float_faces_accepted():
    r = validate_mesh(OCTA_V, OCTA_F.astype(np.float32))
    assert r.is_clean


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_vertices(bad):
    V = OCTA_V.copy()
    V[3, 1] = bad
    with pytest.raises(ValueError, match=r"NaN/inf.*first at index 3"):
        validate_mesh(V, OCTA_F)


def test_index_too_large_is_caught_by_max():
    # every other index is valid, only the maximum is out of range: a bound
    # check against min (the bug style.md warns of) would let it through
    F = OCTA_F.copy()
    F[5, 2] = 6
    with pytest.raises(ValueError, match=r"out of range.*\[0, 6\).*max 6"):
        validate_mesh(OCTA_V, F)


def test_index_negative():
    F = OCTA_F.copy()
    F[0, 0] = -1
    with pytest.raises(ValueError, match=r"out of range.*min -1"):
        validate_mesh(OCTA_V, F)


def test_index_equal_to_n_minus_one_is_fine():
    assert validate_mesh(OCTA_V, OCTA_F).n_vertices == 6  # max index 5 == n - 1


def test_needs_faces_with_arrays():
    with pytest.raises(TypeError, match="needs a Mesh or two arrays"):
        validate_mesh(OCTA_V)
    with pytest.raises(TypeError, match="not both"):
        validate_mesh(Mesh(OCTA_V, OCTA_F), OCTA_F)


# -- reported facts ------------------------------------------------------------------------


def test_open_grid_boundary():
    V, F = grid(4, 3)
    r = validate_mesh(V, F)
    assert r.n_boundary_loops == 1
    assert r.n_boundary_edges == 2 * (3 + 2)  # perimeter of a 3 x 2 cell grid
    assert r.is_manifold and r.is_edge_manifold and not r.is_watertight and r.is_oriented
    assert r.euler_characteristic == 1  # a disk
    with pytest.raises(MeshError, match=r"watertight.*1 boundary loop\(s\) \(10 boundary edges\)"):
        r.require(watertight=True)
    assert not isinstance_nonmanifold(r, watertight=True)


def isinstance_nonmanifold(r, **req) -> bool:
    try:
        r.require(**req)
    except NonManifoldError:
        return True
    except MeshError:
        return False
    return False


def test_two_holes():
    # octahedron with two opposite faces removed (no shared vertex): an open tube
    r = validate_mesh(OCTA_V, OCTA_F[[1, 2, 3, 4, 5, 7]])
    assert r.n_boundary_loops == 2
    assert r.n_boundary_edges == 6


def test_nonmanifold_edge_fin():
    # three triangles on the edge (0, 1)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    r = validate_mesh(V, F)
    assert r.nonmanifold_edges.tolist() == [[0, 1]]
    assert r.n_nonmanifold_edges == 1
    assert not r.is_edge_manifold and not r.is_manifold and not r.is_watertight
    assert r.nonmanifold_vertices.tolist() == [0, 1]  # endpoints of the fin edge
    with pytest.raises(NonManifoldError, match=r"1 non-manifold edge\(s\), first \(0, 1\)"):
        r.require(edge_manifold=True, what="ls_mds")
    with pytest.raises(NonManifoldError, match="^ls_mds needs"):
        r.require(manifold=True, what="ls_mds")
    assert "non-manifold edge" in r.summary()


def test_nonmanifold_bowtie_vertex():
    # two triangles touching only at vertex 0: edge-manifold, vertex not
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    F = np.array([[0, 1, 2], [0, 3, 4]])
    r = validate_mesh(V, F)
    assert r.is_edge_manifold
    assert r.nonmanifold_vertices.tolist() == [0]
    assert not r.is_manifold
    assert r.n_components == 1  # connected through the shared vertex
    r.require(edge_manifold=True)
    with pytest.raises(NonManifoldError, match=r"1 non-manifold vertex\(es\), first 0"):
        r.require(manifold=True)


def test_bowtie_of_two_closed_fans():
    # two octahedra glued at one vertex: every edge has two faces, but the
    # faces around the shared vertex form two separate closed fans
    V2 = np.vstack([OCTA_V, OCTA_V + [2.0, 0, 0]])  # the copy's vertex 1 (index 7) is at (1, 0, 0)
    F2 = OCTA_F + 6
    F2[F2 == 7] = 0  # weld it onto vertex 0, also at (1, 0, 0)
    r = validate_mesh(V2, np.vstack([OCTA_F, F2]))
    assert r.is_edge_manifold and r.n_boundary_edges == 0
    assert r.is_watertight  # an edge-level property
    assert r.nonmanifold_vertices.tolist() == [0]
    assert not r.is_manifold
    assert r.unreferenced_vertices.tolist() == [7]
    assert r.n_components == 1


def test_disconnected_components_and_labels():
    V = np.vstack([OCTA_V, OCTA_V + 5.0, [[9.0, 9.0, 9.0]]])
    F = np.vstack([OCTA_F + 6, OCTA_F])  # second copy listed first: labels follow vertex index
    r = validate_mesh(V, F)
    assert r.n_components == 2
    assert r.component_labels.tolist() == [0] * 6 + [1] * 6 + [-1]
    assert r.unreferenced_vertices.tolist() == [12]
    assert not r.is_connected and not r.is_clean
    with pytest.raises(MeshError, match="connected mesh; mesh has 2 components"):
        r.require(connected=True)
    n, lab = vertex_components(F, 13)
    assert n == 2 and np.array_equal(lab, r.component_labels)


def test_degenerate_faces_zero_area_and_repeated_index():
    V = np.vstack([OCTA_V, [[0.5, 0.5, 0.0]]])  # vertex 6 on the segment 0-2
    F = np.vstack([OCTA_F, [[0, 2, 6], [1, 1, 3]]])  # collinear (zero area) and repeated index
    r = validate_mesh(V, F)
    assert r.degenerate_faces.tolist() == [8, 9]
    assert not r.is_clean
    with pytest.raises(MeshError, match="no degenerate faces; mesh has 2, first face 8"):
        r.require(no_degenerate=True)


def test_tiny_but_valid_face_not_degenerate():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1e-4, 0]], float)
    assert validate_mesh(V, [[0, 1, 2]]).degenerate_faces.size == 0


def test_duplicate_faces_any_orientation():
    F = np.vstack([OCTA_F, OCTA_F[[3]], OCTA_F[[5], ::-1]])
    r = validate_mesh(OCTA_V, F)
    assert r.duplicate_faces.tolist() == [8, 9]
    assert not r.is_edge_manifold  # each duplicated edge now has three or four faces
    with pytest.raises(MeshError, match="no duplicate faces; mesh has 2"):
        r.require(no_duplicates=True)


def test_duplicate_vertices_split_the_surface():
    # octahedron whose vertex 4 is duplicated (same position) and used by two faces
    V = np.vstack([OCTA_V, OCTA_V[[4]]])
    F = OCTA_F.copy()
    F[[0, 1], 2] = 6
    r = validate_mesh(V, F)
    assert r.n_boundary_edges == 4  # a crack opens along the split
    assert r.n_boundary_loops == 1
    assert r.degenerate_faces.size == 0 and r.duplicate_faces.size == 0


def test_unreferenced_vertex():
    V = np.vstack([OCTA_V[:3], [[7.0, 7.0, 7.0]], OCTA_V[3:]])
    F = np.where(OCTA_F >= 3, OCTA_F + 1, OCTA_F)
    r = validate_mesh(V, F)
    assert r.unreferenced_vertices.tolist() == [3]
    assert r.component_labels[3] == -1 and r.n_components == 1
    assert r.is_manifold and not r.is_clean
    assert r.euler_characteristic == 2  # counted over referenced vertices
    with pytest.raises(MeshError, match="unreferenced vertices; mesh has 1, first vertex 3"):
        r.require(no_unreferenced=True)


def test_inconsistent_orientation():
    F = OCTA_F.copy()
    F[0] = F[0, ::-1]
    r = validate_mesh(OCTA_V, F)
    assert not r.is_oriented
    assert r.inconsistent_edges.shape == (3, 2)
    assert sorted(map(tuple, r.inconsistent_edges.tolist())) == [(0, 2), (0, 4), (2, 4)]
    assert r.is_manifold  # orientation is reported, not part of manifoldness
    with pytest.raises(MeshError, match="consistently oriented"):
        r.require(oriented=True)


def test_summary_lists_every_problem():
    V = np.vstack([OCTA_V, [[9.0, 9.0, 9.0]]])
    F = np.vstack([OCTA_F, OCTA_F[:1], [[0, 0, 1]]])
    s = validate_mesh(V, F).summary()
    for word in ("degenerate", "duplicate", "unreferenced", "non-manifold edge"):
        assert word in s, s
    assert isinstance(s, str) and "\n" not in s


def test_report_to_dict_is_json():
    import json

    V = np.vstack([OCTA_V, [[9.0, 9.0, 9.0]]])
    F = np.vstack([OCTA_F, OCTA_F[:1], [[0, 0, 1]]])
    r = validate_mesh(V, F)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["n_unreferenced_vertices"] == 1 and d["n_duplicate_faces"] == 1 and d["n_degenerate_faces"] == 1
    assert d["is_clean"] is False and d["n_vertices"] == 7 and d["summary"] == r.summary()


def test_larger_mesh_is_clean_and_fast(rng):
    import time

    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=4)
    t = time.perf_counter()
    r = validate_mesh(tm.vertices, tm.faces)
    dt = time.perf_counter() - t
    assert r.is_clean and r.is_watertight and r.euler_characteristic == 2
    assert r.n_edges == 3 * len(tm.faces) // 2
    assert dt < 2.0, f"validate_mesh took {dt:.2f} s on {len(tm.faces)} faces"
    # random orientation flips are all found
    F = tm.faces.copy()
    flip = rng.random(len(F)) < 0.1
    F[flip] = F[flip][:, ::-1]
    assert not validate_mesh(tm.vertices, F).is_oriented


def test_boundary_loops_follow_fans_at_a_pinch_vertex():
    # octahedron minus two faces that share only vertex 0.  Splitting the
    # pinch vertex into its two fans leaves an annulus-like strip with ONE
    # boundary curve 0a-3-5-0b-2-4-0a: the fans pair an edge of each hole.
    r = validate_mesh(OCTA_V, OCTA_F[[1, 2, 3, 4, 5, 6]])
    assert r.n_boundary_edges == 6
    assert r.nonmanifold_vertices.tolist() == [0]
    assert r.n_boundary_loops == 1
    # a plain boundary-edge graph would also say 1 here but 1 (not 2) for the
    # two-triangle bow-tie, which the fan rule counts right:
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    assert validate_mesh(V, [[0, 1, 2], [0, 3, 4]]).n_boundary_loops == 2
