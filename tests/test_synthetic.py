"""The built-in data sets' generator: determinism, closed manifolds, near-isometry, variants, cache,
shared plan connectivity, shared poses, and the calibration report."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.validate import validate_mesh
from canonforms.canon.quality import pose_residual
from canonforms.retrieval import synthetic as S
from canonforms.retrieval.synthetic import api as A
from canonforms.retrieval.synthetic import posing as P
from canonforms.retrieval.synthetic import skinning as K
from canonforms.retrieval.synthetic import surface as U
from canonforms.retrieval.synthetic import calibration as C
from canonforms.retrieval.synthetic import (
    CLASS_PROFILES,
    SYNTHETIC_CLASSES,
    edge_length_change,
    generate,
    generate_humans,
    generate_model,
    mesh_topology,
    plan_of,
)

NV = 500  # small meshes keep the file fast; the default is 2,000


def gm(cls, subject=0, pose=0, **kw):
    kw.setdefault("n_vertices", NV)
    kw.setdefault("cache", False)
    return generate_model(cls, subject, pose, **kw)


@pytest.fixture(scope="module")
def poses():
    """Three poses of subject 0 of every class."""
    return {c: [gm(c, 0, p) for p in range(3)] for c in SYNTHETIC_CLASSES}


def test_twelve_plus_classes_several_sharing_a_plan():
    assert len(SYNTHETIC_CLASSES) >= 12
    for c in ("cat", "dog", "wolf", "horse"):
        assert plan_of(c) == "quadruped"
    for c in ("man", "woman", "child"):
        assert plan_of(c) == "humanoid"
    for c in ("bird", "hand", "octopus", "snake", "centaur", "spider"):
        assert c in SYNTHETIC_CLASSES
    # classes of one plan differ by proportions: their profiles are not all equal
    profs = {(tuple(sorted(CLASS_PROFILES[c].length.items())), tuple(sorted(CLASS_PROFILES[c].thickness.items())))
             for c in ("cat", "dog", "wolf", "horse")}
    assert len(profs) == 4
    # the plans' own names stay valid classes (neutral proportions)
    assert generate_model("humanoid", 0, 0, n_vertices=300, cache=False).metadata["plan"] == "humanoid"


def test_same_seed_same_mesh_different_seed_different_mesh():
    a = gm("man", 1, 2, seed=7)
    A._subject_rest.cache_clear()  # recompute from scratch, not from the in-process memos
    A._plan_rest.cache_clear()
    P._subject.cache_clear()
    b = gm("man", 1, 2, seed=7)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.faces, b.faces)
    c = gm("man", 1, 2, seed=8)
    assert c.vertices.shape != a.vertices.shape or not np.allclose(c.vertices, a.vertices)
    r1, r2 = gm("man", 1, 2, seed=7, remesh=True), gm("man", 1, 2, seed=7, remesh=True)
    assert np.array_equal(r1.vertices, r2.vertices) and np.array_equal(r1.faces, r2.faces)
    # another subject of the same class is another body (same plan faces), not a re-pose of this one
    d = gm("man", 0, 2, seed=7, pose_strength=0.0)
    e = gm("man", 1, 2, seed=7, pose_strength=0.0)
    assert np.array_equal(d.faces, e.faces)
    assert pose_residual(d, e) > 0.01


@pytest.mark.parametrize("cls", SYNTHETIC_CLASSES)
def test_every_class_is_a_closed_oriented_genus0_manifold(poses, cls):
    for m in poses[cls]:
        topo = mesh_topology(m)
        assert topo["problem"] is None, f"{m.name}: {topo['problem']}"
        assert topo["genus"] == 0, m.name
        assert m.n_vertices == NV  # F = 2V - 4 for a closed genus-0 mesh: the target is exact
        # an independent oracle: the project's validator
        rep = validate_mesh(m)
        assert rep.n_components == 1
        assert len(rep.boundary_edges) == 0 and len(rep.nonmanifold_edges) == 0
        assert len(rep.nonmanifold_vertices) == 0 and len(rep.inconsistent_edges) == 0
        assert len(rep.degenerate_faces) == 0 and len(rep.unreferenced_vertices) == 0
        assert rep.euler_characteristic == 2
        # faces point outwards: positive enclosed volume
        V, F = m.vertices, m.faces
        vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6
        assert vol > 0


def test_near_isometry_between_poses(poses):
    """Mean relative edge-length change between poses of one subject stays small (skinning)."""
    per_class = {}
    for c, ms in poses.items():
        changes = [edge_length_change(ms[0], ms[k]) for k in (1, 2)]
        per_class[c] = np.mean([x[0] for x in changes])
        for mean, mx in changes:
            assert mean > 1e-4, f"{c}: poses identical, the test would prove nothing"
            # full joint ranges (pose_strength 1): one pair of poses can differ by ~150 degrees at
            # several joints at once, and every blend region stretches on one side of the bend
            assert mean < 0.10, f"{c}: mean relative edge change {mean:.3f}"
            assert mx < 2.0, f"{c}: max relative edge change {mx:.2f}"  # webbing between bones stretches most
    overall = float(np.mean(list(per_class.values())))
    print(f"\nmean relative edge-length change between poses, 500 vertices: {overall:.4f};",
          ", ".join(f"{c} {v:.3f}" for c, v in per_class.items()))
    assert overall < 0.06, f"mean relative edge change over classes {overall:.4f}"


def test_poses_share_connectivity_and_tags(poses):
    for c, ms in poses.items():
        for p, m in enumerate(ms):
            assert np.array_equal(m.faces, ms[0].faces)
            assert m.metadata["class"] == c
            assert m.metadata["subject"] == 0 and m.metadata["pose"] == p
            assert m.metadata["variant"] is None and m.metadata["remesh"] is False
            assert m.metadata["connectivity"] == ms[0].metadata["connectivity"]
            assert m.metadata["plan"] == plan_of(c)
            assert m.name == f"{c}_s0_p{p}"
        assert not np.allclose(ms[0].vertices, ms[1].vertices)


def test_remesh_gives_different_connectivity():
    a = gm("dog", 0, 0, remesh=True)
    b = gm("dog", 0, 1, remesh=True)
    clean = gm("dog", 0, 0)
    for m in (a, b):
        assert mesh_topology(m)["problem"] is None and mesh_topology(m)["genus"] == 0
        assert not (m.faces.shape == clean.faces.shape and np.array_equal(m.faces, clean.faces))
    assert not (a.faces.shape == b.faces.shape and np.array_equal(a.faces, b.faces))
    assert a.metadata["connectivity"] != b.metadata["connectivity"]
    # the same body: surface areas agree within a few percent
    assert abs(a.area - clean.area) / clean.area < 0.05


@pytest.mark.parametrize("cls", ["hand", "spider"])
def test_noise_variant_is_uniform_and_bounded(cls):
    clean = gm(cls, 0, 1)
    noisy = gm(cls, 0, 1, variant="noise")
    assert np.array_equal(noisy.faces, clean.faces)
    d = noisy.vertices - clean.vertices
    a = S.NOISE_AMPLITUDE * clean.bbox_diagonal
    assert np.abs(d).max() <= a * (1 + 1e-12)
    # uniform on [-a, a]: the extremes are reached and the spread is a / sqrt(3)
    assert np.abs(d).max() > 0.95 * a
    assert abs(d.std() - a / np.sqrt(3)) < 0.05 * a
    assert abs(d.mean()) < 0.05 * a
    assert noisy.metadata["variant"] == "noise"
    again = gm(cls, 0, 1, variant="noise")
    assert np.array_equal(again.vertices, noisy.vertices)


#: one class a plan (the snake has its own test); 1,000 vertices, 2,000 for the fish: a bridge
#: from a thin fin tip does not decimate to a clean manifold at fewer vertices (a RuntimeError
#: naming the model, see docs/datasets.md)
TOPO_CLASSES = ["cat", "man"] + [c for c in SYNTHETIC_CLASSES if plan_of(c) == c and c != "snake"]
TOPO_NV = {"fish": 2000}


@pytest.mark.parametrize("cls", TOPO_CLASSES)
def test_topo_noise_fuses_limbs(cls):
    """A bridge between a limb end and a distant part adds a handle: genus >= 1."""
    nv = TOPO_NV.get(cls, 1000)
    m = gm(cls, 0, 0, variant="topo_noise", n_vertices=nv)
    topo = mesh_topology(m)
    assert topo["problem"] is None, topo["problem"]
    assert topo["genus"] >= 1, f"{cls}: topo_noise left genus {topo['genus']}"
    clean = gm(cls, 0, 0, n_vertices=nv)
    assert mesh_topology(clean)["genus"] == 0
    assert m.metadata["variant"] == "topo_noise"
    assert m.metadata["connectivity"] != clean.metadata["connectivity"]


def test_topo_noise_on_the_snake_is_bridged_or_only_remeshed():
    # one limb end: a bridge only where the pose bends the tail back across open air
    from canonforms.retrieval.synthetic.fusion import _bridge

    sk = P._subject("snake", 0, 0)
    for pose in range(2):
        m = gm("snake", 0, pose, variant="topo_noise")
        topo = mesh_topology(m)
        assert topo["problem"] is None
        assert not np.array_equal(m.faces, gm("snake", 0, pose).faces)
        Rg, tg = P._pose_transforms(sk, "snake", 0, pose, 0)
        if _bridge(sk, P._pose_prims(sk.prims, Rg, tg), sk.prims) is None:
            assert topo["genus"] == 0
        else:
            assert topo["genus"] >= 1


def test_generate_order_counts_and_classes():
    ms = generate(n_classes=2, n_subjects=2, n_poses=2, n_vertices=NV, cache=False, remesh=False)
    assert len(ms) == 8
    tags = [(m.metadata["class"], m.metadata["subject"], m.metadata["pose"]) for m in ms]
    c0, c1 = SYNTHETIC_CLASSES[:2]
    assert tags == [(c, s, p) for c in (c0, c1) for s in range(2) for p in range(2)]
    ms = generate(classes=["snake"], n_subjects=1, n_poses=1, n_vertices=NV, cache=False)
    assert [m.metadata["class"] for m in ms] == ["snake"] and ms[0].metadata["remesh"] is True


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(cls="unicorn"), "unknown synthetic class"),
        (dict(cls="hand", n_vertices=50), "n_vertices"),
        (dict(cls="hand", variant="blur"), "variant"),
        (dict(cls="hand", subject=-1), "subject"),
        (dict(cls="hand", pose_strength=-0.1), "pose_strength"),
        (dict(cls="hand", pose_strength=float("nan")), "pose_strength"),
        (dict(cls="hand", pose_strength="big"), "pose_strength"),
    ],
)
def test_bad_arguments(kwargs, match):
    cls = kwargs.pop("cls")
    with pytest.raises(ValueError, match=match):
        generate_model(cls, kwargs.pop("subject", 0), 0, cache=False, **kwargs)


def test_generate_bad_arguments():
    with pytest.raises(ValueError, match="n_classes"):
        generate(n_classes=0)
    with pytest.raises(ValueError, match="unknown synthetic class"):
        generate(classes=["hand", "yeti"])
    with pytest.raises(ValueError, match="n_poses"):
        generate(n_poses=0)


def test_cache_roundtrip_and_corrupted_file(tmp_path):
    a = gm("fish", 0, 1, cache=True, cache_dir=tmp_path)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    b = gm("fish", 0, 1, cache=True, cache_dir=tmp_path)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    files[0].write_bytes(b"not an npz file")  # corrupted: regenerated, not fatal
    c = gm("fish", 0, 1, cache=True, cache_dir=tmp_path)
    assert np.array_equal(a.vertices, c.vertices) and np.array_equal(a.faces, c.faces)
    with np.load(files[0]) as z:  # and rewritten
        assert np.array_equal(z["V"], a.vertices)
    gm("fish", 0, 2, cache=False, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1


def test_cache_key_depends_on_every_parameter():
    base = dict(cls="hand", subject=0, pose=0, n_vertices=500, seed=0, variant=None, remesh=False,
                pose_strength=0.6, shared_poses=False)
    keys = {A._cache_key(base)}
    for k, v in (("subject", 1), ("pose", 1), ("n_vertices", 501), ("seed", 1), ("variant", "noise"),
                 ("remesh", True), ("cls", "bird"), ("pose_strength", 0.3), ("shared_poses", True)):
        keys.add(A._cache_key(dict(base, **{k: v})))
    assert len(keys) == 10


def test_edge_length_change_needs_shared_faces(poses):
    with pytest.raises(ValueError, match="identical faces"):
        edge_length_change(poses["hand"][0], poses["bird"][0])
    assert edge_length_change(poses["hand"][0], poses["hand"][0]) == (0.0, 0.0)


def test_unwritable_cache_is_not_an_error(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    m = gm("fish", 0, 1, cache=True, cache_dir=blocker / "sub")
    assert np.array_equal(m.faces, gm("fish", 0, 1).faces)


def test_default_sizes():
    import inspect

    d = {k: p.default for k, p in inspect.signature(generate).parameters.items()}
    assert (d["n_classes"], d["n_subjects"], d["n_poses"], d["n_vertices"], d["remesh"]) == (None, 4, 1, 2000, True)
    n = len(SYNTHETIC_CLASSES) * 4 * 1
    assert 60 <= n <= 80  # the benchmark's default set: 60-80 models
    assert S.SIZES["small"] == dict(n_classes=len(SYNTHETIC_CLASSES), n_subjects=4, n_poses=1, n_vertices=2000)
    assert inspect.signature(generate_model).parameters["n_vertices"].default == 2000
    h = {k: p.default for k, p in inspect.signature(generate_humans).parameters.items()}
    assert h["n_subjects"] >= 10 and h["n_poses"] >= 10 and h["remesh"] is True


def test_grid_distance_matches_point_distance():
    """The broadcast grid evaluator (float32) agrees with the point evaluator (float64)."""
    sk = P._subject_skeleton("centaur", 0, 0)
    h = U._grid_spacing(sk.prims)
    origin = np.array([-0.31, -0.52, 0.07])
    ax = [(h * np.arange(0, n)).astype(np.float32) for n in (31, 32, 33)]
    X, Y, Z = np.meshgrid(*[a.astype(np.float64) for a in ax], indexing="ij")
    Pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1) + origin
    kinds = set()
    for q in sk.prims:
        d_grid = U._grid_distance(q, origin, ax)
        d_ref, _ = U._prim_distance(q, Pts)
        assert np.abs(d_grid.ravel() - d_ref).max() < 1e-5, q.kind
        kinds.add(q.kind)
    assert kinds == {"capsule", "ellipsoid"}


def test_pose_strength_zero_is_the_rest_pose_and_strain_grows_with_it():
    rest = A._subject_rest("humanoid", 0, 0, NV)[1]
    a = gm("humanoid", 0, 1, pose_strength=0.0)
    b = gm("humanoid", 0, 2, pose_strength=0.0)
    assert np.allclose(a.vertices, rest, atol=1e-12) and np.allclose(b.vertices, rest, atol=1e-12)
    means = []
    for st in (0.2, 1.0):
        x, y = gm("humanoid", 0, 1, pose_strength=st), gm("humanoid", 0, 2, pose_strength=st)
        means.append(edge_length_change(x, y)[0])
    assert 1e-4 < means[0] < means[1]
    assert gm("humanoid", 0, 1).metadata["pose_strength"] == S.POSE_STRENGTH


def test_dual_quaternion_skinning_is_exact_for_one_joint_and_rigid_blends(rng):
    """Weights on one joint give that joint's rigid motion; equal transforms blend to themselves."""
    axes = rng.normal(size=(4, 3))
    R = np.stack([P._rotation(a / np.linalg.norm(a), t) for a, t in zip(axes, rng.uniform(0.1, 3.0, 4))])
    t = rng.normal(size=(4, 3))
    V = rng.normal(size=(37, 3))
    for j in range(4):
        W = np.zeros((37, 4))
        W[:, j] = 1.0
        assert np.allclose(K._skin(V, W, R, t), V @ R[j].T + t[j], atol=1e-12)
    W = rng.dirichlet(np.ones(4), size=37)
    Rs, ts = np.repeat(R[:1], 4, axis=0), np.repeat(t[:1], 4, axis=0)
    assert np.allclose(K._skin(V, W, Rs, ts), V @ R[0].T + t[0], atol=1e-12)
    # a 90 degree bend blended half-half keeps the distance to the joint (LBS shrinks it by cos 45)
    Rb = np.stack([np.eye(3), P._rotation(np.array([0.0, 0.0, 1.0]), np.pi / 2)])
    tb = np.zeros((2, 3))
    x = np.array([[1.0, 0.0, 0.0]])
    Wh = np.array([[0.5, 0.5]])
    assert np.isclose(np.linalg.norm(K._skin(x, Wh, Rb, tb)), 1.0)
    assert np.isclose(np.linalg.norm(K._skin_lbs(x, Wh, Rb, tb)), np.cos(np.pi / 4))


@pytest.mark.parametrize("cls", ["man", "spider", "hand"])
def test_posed_parts_do_not_pass_through_each_other(cls):
    """The collision check holds in the final pose: parts clear at rest stay clear of each other."""
    sk = P._subject_skeleton(cls, 0, 0)
    owner = np.array([q.owner for q in sk.prims])
    P0, r, k = P._collision_samples(sk.prims)
    checked = (P._clearance(sk.prims, P0, r) > P._CLEAR_REST * r[:, None]) & (owner[k][:, None] != owner)
    worst_free = np.inf
    for pose in range(4):
        Rg, tg = P._pose_transforms(sk, cls, 0, pose, 0)
        Pp = np.einsum("nab,nb->na", Rg[owner[k]], P0) + tg[owner[k]]
        C = P._clearance(P._pose_prims(sk.prims, Rg, tg), Pp, r)
        assert np.all(C[checked] >= P._CLEAR_POSED * np.broadcast_to(r[:, None], C.shape)[checked])
    # without the check the same strength does let parts collide somewhere (the test can fail)
    for pose in range(8):
        J = len(sk.parent)
        U = P._rng(0, cls, 2, 0, pose).uniform(size=(J, P._POSE_TRIES, 2))
        children = [np.nonzero(sk.parent == j)[0] for j in range(J)]
        Rl = np.stack([P._joint_rotation(sk, j, children, U[j, 0], 1.5) for j in range(J)])
        Rg, tg = P._globals(sk, Rl)
        Pp = np.einsum("nab,nb->na", Rg[owner[k]], P0) + tg[owner[k]]
        C = P._clearance(P._pose_prims(sk.prims, Rg, tg), Pp, r)
        worst_free = min(worst_free, float((C - P._CLEAR_POSED * r[:, None])[checked].min()))
    assert worst_free < 0


def test_one_plan_shares_connectivity_and_the_morph_lies_on_each_body():
    """remesh=False: every class and subject of a plan has the plan's faces, on its own surface."""
    cat, horse = gm("cat", 0, 0), gm("horse", 1, 1)
    assert np.array_equal(cat.faces, horse.faces)
    assert cat.metadata["connectivity"] == horse.metadata["connectivity"]
    assert not np.array_equal(cat.faces, gm("man", 0, 0).faces)
    for cls, sub in (("cat", 0), ("horse", 1), ("child", 1)):
        sk, V, F, _ = A._subject_rest(cls, sub, 0, NV)
        h = U._grid_spacing(sk.prims)
        f = U._union(sk.prims, V, 2 * h)[0]
        # on the subject's implicit surface: far below the grid cell the meshes are made on
        assert np.abs(f).max() < 0.1 * h, f"{cls}: |f| up to {np.abs(f).max() / h:.3f} cells"
        assert mesh_topology(gm(cls, sub, 0, pose_strength=0.0))["problem"] is None
    # onto the plan's own body the morph only re-relaxes: vertices slide by a fraction of an edge
    sk0 = P._reference("quadruped")
    V0, F0 = A._plan_rest("quadruped", NV)
    E = np.sort(np.concatenate([F0[:, [0, 1]], F0[:, [1, 2]], F0[:, [2, 0]]]), axis=1)
    mean_edge = np.linalg.norm(V0[E[:, 0]] - V0[E[:, 1]], axis=1).mean()
    moved = np.linalg.norm(K._morph(np.array(V0), F0, sk0.prims, sk0.prims) - V0, axis=1)
    assert moved.mean() < 0.25 * mean_edge, moved.mean() / mean_edge


def test_humans_share_poses_and_pose_outweighs_body():
    ms = generate_humans(n_subjects=3, n_poses=3, n_vertices=NV, remesh=False, cache=False)
    assert [m.metadata["human"] for m in ms] == [f"human_{k:02d}" for k in range(3) for _ in range(3)]
    assert [m.metadata["class"] for m in ms[::3]] == list(S.HUMAN_BODIES)
    assert all(m.metadata["shared_poses"] for m in ms)
    # pose p is the same joint rotations on every subject
    Rl = A._shared_pose("humanoid", 1, 0, S.POSE_STRENGTH)
    for k in range(3):
        body, draw = S.human_subject(k)
        sk = P._subject(body, draw, 0)
        Rg, _ = A._pose(sk, body, draw, 1, 0, S.POSE_STRENGTH, True)
        assert np.allclose(Rg, P._globals(sk, Rl)[0])
    same_pose = [pose_residual(ms[3 * a + p], ms[3 * b + p]) for a in range(3) for b in range(a) for p in range(3)]
    same_body = [pose_residual(ms[3 * k + p], ms[3 * k + q]) for k in range(3) for p in range(3) for q in range(p)]
    assert np.mean(same_pose) < np.mean(same_body), (np.mean(same_pose), np.mean(same_body))


def test_icp_residual_oracles(rng):
    m = gm("dog", 0, 1)
    R = P._rotation(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 2.1)
    moved = m.with_vertices(3.0 * m.vertices @ R.T + np.array([1.0, -2.0, 0.5]))
    assert C.icp_residual(m, m) < 1e-9
    assert C.icp_residual(m, moved) < 1e-6  # a similarity copy: ICP from the principal axes finds it
    other = gm("octopus", 0, 1)
    assert C.icp_residual(m, other) > 0.1


def test_calibration_report_on_a_small_set(capsys):
    ms = generate(classes=["cat", "horse", "hand"], n_subjects=2, n_poses=2, n_vertices=NV, remesh=False,
                  cache=False)
    subj = [f"{m.metadata['class']}_s{m.metadata['subject']}" for m in ms]
    rep = C.calibration(ms, subject_ids=subj, shared_poses=False, max_pairs=6)
    assert set(rep) == {"same subject, other pose", "same class, other subject", "same plan, other class",
                        "other plan"}
    assert np.isnan(rep["other plan"]["procrustes"]) and rep["other plan"]["icp"] > 0
    for k in ("same subject, other pose", "same class, other subject", "same plan, other class"):
        assert 0 < rep[k]["procrustes"] < 1 and rep[k]["pairs"] <= 6
    # another plan is farther than a re-pose of the same body
    assert rep["other plan"]["icp"] > rep["same subject, other pose"]["icp"]
    with capsys.disabled():
        print("\n" + C.format_calibration(rep, "calibration (3 classes x 2 subjects x 2 poses, 500 vertices)"))


def test_generation_in_processes_gives_the_same_meshes(tmp_path):
    kw = dict(n_subjects=2, n_poses=3, n_vertices=400, cache=False)
    serial = S.generate_humans(**kw)
    spread = S.generate_humans(**kw, jobs=3)
    assert [m.name for m in spread] == [m.name for m in serial]
    for a, b in zip(serial, spread):
        np.testing.assert_array_equal(a.V, b.V)
        np.testing.assert_array_equal(a.F, b.F)
        assert a.metadata == b.metadata
    # through the cache: the workers write it, a second call reads it back
    first = S.generate(n_classes=2, n_subjects=2, n_vertices=400, cache_dir=tmp_path, jobs=2)
    assert len(list(tmp_path.glob("*.npz"))) == 4
    again = S.generate(n_classes=2, n_subjects=2, n_vertices=400, cache_dir=tmp_path, jobs=2)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a.V, b.V)
    with pytest.raises(ValueError, match="jobs"):
        S.generate(n_classes=1, n_subjects=1, n_vertices=400, cache=False, jobs=0)


def test_generation_in_processes_from_an_unguarded_script_says_why(tmp_path):
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text("from canonforms.retrieval.synthetic import generate_humans\n"
                      "generate_humans(n_subjects=1, n_poses=2, n_vertices=400, cache=False, jobs=2)\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode != 0
    assert "__main__" in proc.stderr and "jobs=1" in proc.stderr, proc.stderr[-2000:]
