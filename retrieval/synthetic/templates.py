"""Body plans of the synthetic generator: joint trees with rest positions, radii and limits.

A *plan* (:data:`PLANS`) is a skeleton template: a joint tree with rest
positions, radii, per-joint rotation limits, plus a few attached ellipsoids
and capsules for torsos, heads, palms, fins and wings.  A *class*
(:data:`CLASS_PROFILES`) is a plan with a proportion profile: factors on the
bone lengths and thicknesses of each body part (joint ``group``), optional
per-joint overrides (a woman's narrower shoulders and wider hips), and a
subject spread (how much the subjects of the class vary around the
profile).  Classes of one plan -- cat, dog, wolf, horse; man, woman, child --
differ by proportions only, as TOSCA's and SHREC'15's similar animals do.

Coordinates: z up; quadrupeds face +y, humanoids face -y.  Angles in
degrees.  Rotation axes are pseudovectors: mirrored across ``x = 0`` they
become ``(ax, -ay, -az)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["PLANS", "CLASS_PROFILES", "Profile", "SYNTHETIC_CLASSES", "ALL_CLASSES", "plan_of"]


@dataclass
class _Joint:
    name: str
    parent: int  # -1 for the root
    pos: np.ndarray  # (3,) rest position
    radius: float
    group: str  # body part whose proportions a subject varies together
    limit: tuple  # ("none",) | ("ball", max_deg) | ("hinge", axis(3,), lo_deg, hi_deg) | ("swing", ...)
    bone: bool  # draw a capsule from the parent to this joint


@dataclass
class _Prim:
    kind: str  # "capsule" | "ellipsoid"
    owner: int  # joint whose transform moves it
    a: np.ndarray  # capsule start / ellipsoid centre
    b: np.ndarray  # capsule end / unused for ellipsoids
    ra: float  # capsule radius at a
    rb: float  # capsule radius at b
    radii: np.ndarray  # ellipsoid semi-axes (3,)
    rot: np.ndarray  # ellipsoid axes as columns (3, 3)


class _Template:
    """A joint tree under construction; positions are absolute rest positions."""

    def __init__(self):
        self.joints: list[_Joint] = []
        self.extras: list[_Prim] = []

    def idx(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(name)

    def joint(self, name, parent, pos, r, group, limit=("none",), bone=True):
        p = -1 if parent is None else self.idx(parent)
        self.joints.append(_Joint(name, p, np.asarray(pos, float), float(r), group, limit, bone))

    def capsule(self, owner, a, b, ra, rb):
        self.extras.append(
            _Prim("capsule", self.idx(owner), np.asarray(a, float), np.asarray(b, float),
                  float(ra), float(rb), np.ones(3), np.eye(3))
        )

    def ellipsoid(self, owner, c, radii, rot=None):
        self.extras.append(
            _Prim("ellipsoid", self.idx(owner), np.asarray(c, float), np.asarray(c, float),
                  0.0, 0.0, np.asarray(radii, float), np.eye(3) if rot is None else np.asarray(rot, float))
        )

    def sym(self, build):
        """Call ``build(s, side)`` for the left (x > 0, "L") and right (x < 0, "R") copies."""
        build(1.0, "L")
        build(-1.0, "R")


def _mx(p, s):
    """Mirror a point across the x = 0 plane when ``s == -1``."""
    return (s * p[0], p[1], p[2])


def _hinge(axis, lo, hi, s=1.0):
    # a rotation axis is a pseudovector: mirrored across x it becomes (ax, -ay, -az)
    ax = np.asarray(axis, float)
    if s < 0:
        ax = np.array([ax[0], -ax[1], -ax[2]])
    return ("hinge", ax / np.linalg.norm(ax), float(lo), float(hi))


def _ball(deg):
    return ("ball", float(deg))


def _swing(axis, lo, hi, lo2=0.0, hi2=0.0, s=1.0):
    """A swing joint: rotation vector ``a1 e1 + a2 e2`` with ``e1 = axis`` and ``e2 = d x e1``.

    ``d`` is the bone direction at pose time; both axes are made perpendicular
    to it there, so the rotation is a pure swing (no twist).  ``a1`` is drawn
    in ``[lo, hi]`` and ``a2`` in ``[lo2, hi2]`` degrees: an anisotropic
    cone, e.g. a shoulder that lifts the arm far more than it lowers it.  On
    the mirrored side ``e1`` is mirrored as a pseudovector and ``e2``'s
    angle changes sign, so the two sides have mirror-image ranges.
    """
    ax = np.asarray(axis, float)
    if s < 0:
        ax = np.array([ax[0], -ax[1], -ax[2]])
    return ("swing", ax / np.linalg.norm(ax), float(lo), float(hi), float(lo2), float(hi2), float(s))


def _humanoid():
    t = _Template()
    t.joint("pelvis", None, (0, 0, 0.52), 0.085, "torso")
    # about +x a positive angle bends forward (towards -y); the second axis bends sideways
    t.joint("spine", "pelvis", (0, 0, 0.64), 0.08, "torso", _swing((1, 0, 0), -10, 25, -10, 10))
    t.joint("chest", "spine", (0, 0, 0.78), 0.09, "torso", _swing((1, 0, 0), -5, 15, -8, 8))
    t.joint("neck", "chest", (0, 0, 0.88), 0.038, "head", _ball(35))
    t.joint("head", "neck", (0, -0.005, 0.95), 0.045, "head", _ball(25))
    t.ellipsoid("head", (0, -0.01, 0.99), (0.058, 0.066, 0.078))
    t.ellipsoid("chest", (0, 0, 0.79), (0.14, 0.075, 0.1))
    t.ellipsoid("pelvis", (0, 0, 0.53), (0.115, 0.075, 0.085))

    def arm(s, n):
        # shoulder: about +y a negative angle lifts the arm (80 deg), a positive one lowers it;
        # the second axis swings it forward (negative, 90 deg) or back (40 deg)
        t.joint("shoulder" + n, "chest", _mx((0.15, 0, 0.84), s), 0.042, "torso",
                _swing((0, 1, 0), -80, 55, -90, 40, s))
        # elbow: a hinge flexing the forearm forward (axis = bone x forward)
        t.joint("elbow" + n, "shoulder" + n, _mx((0.36, 0, 0.74), s), 0.032, "arm",
                _hinge((-0.43, 0, -0.9), 0, 110, s))
        t.joint("wrist" + n, "elbow" + n, _mx((0.55, 0, 0.65), s), 0.025, "arm",
                _hinge((0, 0, 1), -60, 30, s))
        t.joint("hand" + n, "wrist" + n, _mx((0.63, 0, 0.61), s), 0.022, "arm", _ball(30))
        t.ellipsoid("wrist" + n, _mx((0.6, 0, 0.63), s), (0.045, 0.018, 0.03))

    def leg(s, n):
        # hip: about +x a negative angle swings the thigh forward (90 deg), positive back (30);
        # the second axis spreads it outwards (45 deg) or inwards (10)
        t.joint("hip" + n, "pelvis", _mx((0.085, 0, 0.48), s), 0.058, "torso",
                _swing((1, 0, 0), -90, 30, -10, 45, s))
        # knee: a hinge flexing the shin backwards
        t.joint("knee" + n, "hip" + n, _mx((0.1, 0, 0.27), s), 0.043, "leg", _hinge((1, 0, 0), 0, 110, s))
        t.joint("ankle" + n, "knee" + n, _mx((0.1, 0.01, 0.06), s), 0.032, "leg",
                _hinge((1, 0, 0), -20, 45, s))
        t.joint("toe" + n, "ankle" + n, _mx((0.1, -0.1, 0.025), s), 0.027, "leg",
                _hinge((1, 0, 0), -15, 20, s))

    t.sym(arm)
    t.sym(leg)
    return t


def _quadruped(t=None, centaur=False):
    t = _Template() if t is None else t
    t.joint("hips", None, (0, -0.33, 0.56), 0.11, "torso")
    # about +z: the back bends sideways; the second axis arches it
    t.joint("spine", "hips", (0, -0.02, 0.58), 0.12, "torso", _swing((0, 0, 1), -12, 12, -5, 5))
    t.joint("chest", "spine", (0, 0.28, 0.6), 0.12, "torso", _swing((0, 0, 1), -12, 12, -5, 5))
    t.ellipsoid("spine", (0, -0.02, 0.58), (0.14, 0.3, 0.15))
    if not centaur:
        t.joint("neck", "chest", (0, 0.42, 0.8), 0.065, "head", _ball(45))
        t.joint("head", "neck", (0, 0.5, 0.88), 0.06, "head", _ball(30))
        t.ellipsoid("head", (0, 0.58, 0.86), (0.055, 0.11, 0.06))
        t.capsule("head", (0.03, 0.49, 0.92), (0.04, 0.47, 0.99), 0.022, 0.01)
        t.capsule("head", (-0.03, 0.49, 0.92), (-0.04, 0.47, 0.99), 0.022, 0.01)

    def front(s, n):
        # leg roots: about +x a positive angle swings the leg forward; the second axis spreads it
        t.joint("shoulder" + n, "chest", _mx((0.085, 0.32, 0.5), s), 0.055, "torso",
                _swing((1, 0, 0), -45, 70, -10, 35, s))
        t.joint("elbow" + n, "shoulder" + n, _mx((0.09, 0.33, 0.3), s), 0.04, "leg", _ball(50))
        t.joint("fwrist" + n, "elbow" + n, _mx((0.09, 0.33, 0.09), s), 0.03, "leg",
                _hinge((1, 0, 0), -100, 10, s))
        t.joint("ffoot" + n, "fwrist" + n, _mx((0.09, 0.38, 0.025), s), 0.028, "leg", _ball(15))

    def hind(s, n):
        t.joint("hip" + n, "hips", _mx((0.085, -0.36, 0.5), s), 0.06, "torso",
                _swing((1, 0, 0), -50, 60, -10, 35, s))
        t.joint("knee" + n, "hip" + n, _mx((0.09, -0.29, 0.31), s), 0.045, "leg", _ball(50))
        t.joint("hankle" + n, "knee" + n, _mx((0.09, -0.38, 0.12), s), 0.032, "leg",
                _hinge((1, 0, 0), -20, 70, s))
        t.joint("hfoot" + n, "hankle" + n, _mx((0.09, -0.35, 0.025), s), 0.028, "leg", _ball(15))

    t.sym(front)
    t.sym(hind)
    # wide tail joints: three 75 degree cones curl the tail through up to ~225 degrees
    t.joint("tail1", "hips", (0, -0.5, 0.6), 0.03, "tail", _ball(75))
    t.joint("tail2", "tail1", (0, -0.65, 0.55), 0.024, "tail", _ball(75))
    t.joint("tail3", "tail2", (0, -0.78, 0.47), 0.016, "tail", _ball(75))
    return t


def _centaur():
    t = _quadruped(centaur=True)
    t.joint("waist", "chest", (0, 0.36, 0.8), 0.085, "upper", _ball(25))
    t.joint("uchest", "waist", (0, 0.37, 1.0), 0.085, "upper", _ball(15))
    t.ellipsoid("uchest", (0, 0.37, 1.0), (0.13, 0.075, 0.1))
    t.joint("neck", "uchest", (0, 0.37, 1.1), 0.036, "head", _ball(35))
    t.joint("head", "neck", (0, 0.36, 1.17), 0.045, "head", _ball(25))
    t.ellipsoid("head", (0, 0.355, 1.21), (0.055, 0.062, 0.074))

    def arm(s, n):
        # as the humanoid's, but this torso faces +y: the second axis swings forward when positive
        t.joint("ushoulder" + n, "uchest", _mx((0.14, 0.37, 1.05), s), 0.04, "upper",
                _swing((0, 1, 0), -80, 55, -40, 90, s))
        t.joint("uelbow" + n, "ushoulder" + n, _mx((0.33, 0.37, 0.96), s), 0.03, "arm",
                _hinge((0.43, 0, 0.9), 0, 110, s))
        t.joint("uwrist" + n, "uelbow" + n, _mx((0.5, 0.37, 0.88), s), 0.024, "arm",
                _hinge((0, 0, 1), -75, 0, s))
        t.joint("uhand" + n, "uwrist" + n, _mx((0.58, 0.37, 0.84), s), 0.021, "arm", _ball(30))
        t.ellipsoid("uwrist" + n, _mx((0.55, 0.37, 0.86), s), (0.042, 0.017, 0.028))

    t.sym(arm)
    return t


def _bird():
    t = _Template()
    t.joint("body", None, (0, 0, 0.5), 0.09, "torso")
    t.ellipsoid("body", (0, 0, 0.5), (0.11, 0.2, 0.11))
    t.joint("neck", "body", (0, 0.15, 0.64), 0.05, "head", _ball(45))
    t.joint("head", "neck", (0, 0.2, 0.75), 0.05, "head", _ball(35))
    t.ellipsoid("head", (0, 0.22, 0.77), (0.055, 0.065, 0.055))
    t.capsule("head", (0, 0.27, 0.77), (0, 0.37, 0.75), 0.026, 0.012)

    def wing(s, n):
        # wing root: about +y a negative angle raises the wing (70 deg), positive lowers it (50);
        # the second axis sweeps it forward (positive) or back
        t.joint("shoulder" + n, "body", _mx((0.09, 0.05, 0.56), s), 0.038, "torso",
                _swing((0, 1, 0), -70, 50, -40, 30, s))
        t.joint("elbow" + n, "shoulder" + n, _mx((0.32, 0.03, 0.6), s), 0.03, "wing", _ball(45))
        t.joint("wrist" + n, "elbow" + n, _mx((0.55, 0.0, 0.6), s), 0.022, "wing", _ball(35))
        t.joint("tip" + n, "wrist" + n, _mx((0.78, -0.04, 0.6), s), 0.014, "wing", _ball(15))
        t.capsule("shoulder" + n, _mx((0.16, 0.04, 0.58), s), _mx((0.19, -0.12, 0.57), s), 0.028, 0.014)
        t.capsule("shoulder" + n, _mx((0.27, 0.03, 0.6), s), _mx((0.3, -0.15, 0.59), s), 0.024, 0.014)
        t.capsule("elbow" + n, _mx((0.42, 0.02, 0.6), s), _mx((0.45, -0.16, 0.6), s), 0.022, 0.014)
        t.capsule("wrist" + n, _mx((0.6, -0.01, 0.6), s), _mx((0.66, -0.17, 0.6), s), 0.02, 0.013)
        t.capsule("wrist" + n, _mx((0.7, -0.03, 0.6), s), _mx((0.8, -0.15, 0.6), s), 0.017, 0.012)

    def leg(s, n):
        t.joint("hip" + n, "body", _mx((0.055, -0.02, 0.42), s), 0.04, "torso", _ball(40))
        t.joint("knee" + n, "hip" + n, _mx((0.06, 0.04, 0.26), s), 0.025, "leg", _ball(45))
        t.joint("ankle" + n, "knee" + n, _mx((0.06, 0.0, 0.07), s), 0.017, "leg",
                _hinge((1, 0, 0), -30, 60, s))
        t.joint("toe" + n, "ankle" + n, _mx((0.06, 0.1, 0.02), s), 0.014, "leg", _ball(15))
        t.capsule("ankle" + n, _mx((0.06, 0.0, 0.06), s), _mx((0.06, -0.07, 0.02), s), 0.016, 0.013)

    t.sym(wing)
    t.sym(leg)
    t.joint("tail", "body", (0, -0.28, 0.46), 0.04, "tail", _ball(35))
    for x in (-0.06, 0.0, 0.06):
        t.capsule("tail", (0, -0.22, 0.47), (x, -0.42, 0.44), 0.03, 0.014)
    return t


def _hand():
    t = _Template()
    t.joint("wrist", None, (0, 0, 0), 0.09, "palm")
    t.capsule("wrist", (0, 0, -0.22), (0, 0, 0.0), 0.085, 0.09)
    t.ellipsoid("wrist", (0, 0, 0.2), (0.19, 0.065, 0.2))
    # index .. little finger: knuckle x, finger length, fan angle (deg, about y)
    for k, (x, L, fan) in enumerate([(0.13, 0.38, -8), (0.045, 0.42, -2), (-0.045, 0.4, 4), (-0.13, 0.32, 10)]):
        n = str(k)
        d = np.array([np.sin(np.radians(-fan)), 0.0, np.cos(np.radians(fan))])
        base = np.array([x, 0.0, 0.37])
        # finger root: flexion towards the palm (85 deg) and a little spread (second axis)
        t.joint("mcp" + n, "wrist", base, 0.038, "palm", _swing((1, 0, 0), -15, 85, -15, 15), bone=False)
        t.joint("pip" + n, "mcp" + n, base + 0.45 * L * d, 0.034, "finger",
                _hinge((1, 0, 0), 0, 100))
        t.joint("dip" + n, "pip" + n, base + 0.75 * L * d, 0.03, "finger", _hinge((1, 0, 0), 0, 80))
        t.joint("tip" + n, "dip" + n, base + 0.95 * L * d, 0.026, "finger", _hinge((1, 0, 0), 0, 60))
    t.joint("cmc", "wrist", (0.15, -0.02, 0.1), 0.048, "palm", _ball(35), bone=False)
    t.joint("tmcp", "cmc", (0.27, -0.04, 0.24), 0.042, "thumb", _ball(40))
    t.joint("tip_", "tmcp", (0.35, -0.06, 0.35), 0.036, "thumb", _hinge((0.6, 0.3, -0.4), -10, 70))
    t.joint("ttip", "tip_", (0.41, -0.07, 0.44), 0.031, "thumb", _hinge((0.6, 0.3, -0.4), 0, 50))
    return t


def _radial_arms(t, angles, rings, root_deg, arm_deg):
    """One chain of ball joints from ``"body"`` a direction ``phi`` in ``angles``.

    Ring ``(rho, z, r)`` of a chain sits at ``(rho cos phi, rho sin phi, z)``
    with radius ``r``; the first ring is part of the torso and swings up to
    ``root_deg``, the others are the arm and swing up to ``arm_deg``.
    """
    for k, phi in enumerate(angles):
        c, s = np.cos(phi), np.sin(phi)
        prev = "body"
        for i, (rho, z, r) in enumerate(rings):
            name = f"a{k}_{i}"
            limit = _ball(root_deg) if i == 0 else _ball(arm_deg)
            t.joint(name, prev, (rho * c, rho * s, z), r, "arm" if i else "torso", limit)
            prev = name


def _octopus():
    t = _Template()
    t.joint("body", None, (0, 0, 0.4), 0.15, "torso")
    t.ellipsoid("body", (0, 0, 0.58), (0.17, 0.17, 0.25))
    rings = [(0.13, 0.3, 0.065), (0.3, 0.22, 0.05), (0.48, 0.15, 0.04), (0.66, 0.1, 0.03), (0.82, 0.07, 0.02)]
    _radial_arms(t, [2 * np.pi * (k + 0.5) / 8 for k in range(8)], rings, 40, 30)
    return t


def _starfish():
    t = _Template()
    t.joint("body", None, (0, 0, 0.07), 0.08, "torso")
    t.ellipsoid("body", (0, 0, 0.07), (0.16, 0.16, 0.07))
    rings = [(0.1, 0.07, 0.075), (0.28, 0.065, 0.062), (0.45, 0.06, 0.048), (0.6, 0.055, 0.034), (0.72, 0.05, 0.02)]
    _radial_arms(t, [2 * np.pi * k / 5 + np.pi / 2 for k in range(5)], rings, 35, 35)
    return t


def _snake():
    t = _Template()
    n = 12
    xs = np.linspace(0.0, 1.6, n)
    rs = np.concatenate([np.full(8, 0.05), np.linspace(0.045, 0.012, n - 8)])
    t.joint("s0", None, (xs[0], 0, 0.06), rs[0], "body")
    t.ellipsoid("s0", (-0.05, 0, 0.065), (0.085, 0.06, 0.045))
    for i in range(1, n):
        t.joint(f"s{i}", f"s{i - 1}", (xs[i], 0, 0.06), rs[i], "body", _swing((0, 0, 1), -28, 28, -6, 6))
    return t


def _splayed_legs(t, root, angles, base, root_radius, segments):
    """A pair of four-joint legs from ``root`` for each angle in ``angles`` (degrees about +z).

    ``base(a)`` is the leg root at angle ``a`` (radians) on the +x side and
    ``d = (cos a, sin a, 0)`` the leg's direction; joint ``i`` of the leg is
    ``segments[i - 1] = (reach, lift, radius, max_deg)``: a ball joint at
    ``base + reach d + (0, 0, lift)``.  ``t.sym`` mirrors each leg to -x.
    """
    for k, alpha in enumerate(angles):
        a = np.radians(alpha)

        def leg(s, n, k=k, a=a):
            d = np.array([np.cos(a), np.sin(a), 0.0])
            b = base(a)
            pre = f"l{k}{n}"
            # leg root: sweeps forward/back about +z (35 deg), up/down about the second axis (25)
            t.joint(pre + "0", root, _mx(b, s), root_radius, "torso", _swing((0, 0, 1), -35, 35, -25, 25, s),
                    bone=False)
            for i, (reach, lift, r, deg) in enumerate(segments, start=1):
                t.joint(pre + str(i), pre + str(i - 1), _mx(b + reach * d + (0, 0, lift), s), r, "leg", _ball(deg))

        t.sym(leg)


def _spider():
    t = _Template()
    t.joint("ceph", None, (0, 0.1, 0.26), 0.08, "torso")
    t.ellipsoid("ceph", (0, 0.1, 0.26), (0.12, 0.14, 0.08))
    t.joint("pedicel", "ceph", (0, -0.06, 0.27), 0.045, "torso", _ball(30))
    t.ellipsoid("pedicel", (0, -0.26, 0.3), (0.15, 0.21, 0.13))
    _splayed_legs(t, "ceph", (50, 18, -15, -48), lambda a: np.array([0.07, 0.1 + 0.1 * np.sin(a), 0.25]), 0.034,
                  [(0.27, 0.15, 0.03, 40), (0.52, 0.0, 0.025, 40), (0.66, -0.22, 0.019, 20)])
    return t


def _dinosaur():
    t = _Template()
    t.joint("pelvis", None, (0, 0, 0.58), 0.12, "torso")
    t.joint("chest", "pelvis", (0, 0.3, 0.7), 0.12, "torso", _ball(10))
    t.ellipsoid("pelvis", (0, 0.12, 0.64), (0.14, 0.26, 0.15))
    t.joint("neck", "chest", (0, 0.45, 0.86), 0.07, "head", _ball(40))
    t.joint("head", "neck", (0, 0.55, 0.96), 0.07, "head", _ball(35))
    t.ellipsoid("head", (0, 0.63, 0.96), (0.065, 0.14, 0.075))

    def arm(s, n):
        t.joint("shoulder" + n, "chest", _mx((0.09, 0.38, 0.66), s), 0.03, "torso", _ball(60))
        t.joint("elbow" + n, "shoulder" + n, _mx((0.13, 0.46, 0.56), s), 0.024, "arm", _ball(60))
        t.joint("hand" + n, "elbow" + n, _mx((0.13, 0.54, 0.58), s), 0.02, "arm", _ball(40))

    def leg(s, n):
        # about +x a positive angle swings the thigh forward; the second axis spreads it
        t.joint("hip" + n, "pelvis", _mx((0.11, 0, 0.52), s), 0.085, "torso",
                _swing((1, 0, 0), -40, 60, -10, 30, s))
        t.joint("knee" + n, "hip" + n, _mx((0.14, 0.09, 0.3), s), 0.058, "leg", _ball(50))
        t.joint("ankle" + n, "knee" + n, _mx((0.14, -0.04, 0.1), s), 0.036, "leg",
                _hinge((1, 0, 0), -45, 45, s))
        t.joint("toe" + n, "ankle" + n, _mx((0.14, 0.1, 0.025), s), 0.03, "leg", _ball(15))

    t.sym(arm)
    t.sym(leg)
    t.joint("t1", "pelvis", (0, -0.26, 0.57), 0.09, "tail", _ball(20))
    t.joint("t2", "t1", (0, -0.52, 0.51), 0.065, "tail", _ball(45))
    t.joint("t3", "t2", (0, -0.76, 0.44), 0.042, "tail", _ball(50))
    t.joint("t4", "t3", (0, -0.96, 0.37), 0.022, "tail", _ball(50))
    return t


def _fish():
    t = _Template()
    t.joint("mid", None, (0, 0, 0.3), 0.11, "body")
    t.ellipsoid("mid", (0, 0.02, 0.3), (0.12, 0.26, 0.13))
    t.joint("head", "mid", (0, 0.28, 0.3), 0.09, "body", _swing((0, 0, 1), -25, 25, -10, 10))
    t.joint("snout", "head", (0, 0.5, 0.28), 0.035, "head", _ball(10))
    t.ellipsoid("head", (0, 0.33, 0.3), (0.09, 0.14, 0.09))
    t.joint("t1", "mid", (0, -0.28, 0.3), 0.075, "tail", _swing((0, 0, 1), -40, 40, -10, 10))
    t.joint("t2", "t1", (0, -0.5, 0.3), 0.045, "tail", _swing((0, 0, 1), -45, 45, -10, 10))
    t.joint("t3", "t2", (0, -0.66, 0.3), 0.025, "tail", _swing((0, 0, 1), -45, 45, -10, 10))
    t.capsule("mid", (0, -0.02, 0.4), (0, -0.14, 0.55), 0.035, 0.012)
    for s in (1.0, -1.0):
        t.capsule("t3", (0, -0.66, 0.3), _mx((0.18, -0.8, 0.3), s), 0.028, 0.012)
        t.capsule("head", _mx((0.07, 0.22, 0.24), s), _mx((0.24, 0.1, 0.17), s), 0.028, 0.012)
    return t


def _insect():
    # an ant: head, thorax, petiole and gaster in a line; six legs from the thorax; two antennae
    t = _Template()
    t.joint("thorax", None, (0, 0.12, 0.22), 0.05, "torso")
    t.ellipsoid("thorax", (0, 0.12, 0.23), (0.055, 0.16, 0.06))
    t.joint("neck", "thorax", (0, 0.32, 0.25), 0.03, "head", _ball(35))
    t.ellipsoid("neck", (0, 0.44, 0.27), (0.08, 0.09, 0.075))
    t.joint("waist", "thorax", (0, -0.08, 0.22), 0.03, "torso", _ball(35))
    t.joint("petiole", "waist", (0, -0.16, 0.25), 0.035, "torso", _ball(25))
    t.ellipsoid("petiole", (0, -0.38, 0.27), (0.12, 0.22, 0.11))
    _splayed_legs(t, "thorax", (60, 5, -50), lambda a: np.array([0.035, 0.12 + 0.09 * np.sin(a), 0.2]), 0.026,
                  [(0.2, 0.1, 0.021, 40), (0.38, -0.08, 0.018, 40), (0.46, -0.19, 0.015, 20)])

    def antenna(s, n):
        t.joint("ant0" + n, "neck", _mx((0.035, 0.52, 0.31), s), 0.018, "head", _ball(40), bone=False)
        t.joint("ant1" + n, "ant0" + n, _mx((0.08, 0.58, 0.47), s), 0.016, "antenna", _ball(40))
        t.joint("ant2" + n, "ant1" + n, _mx((0.15, 0.78, 0.47), s), 0.014, "antenna", _ball(25))

    t.sym(antenna)
    return t


#: every body plan: name -> builder of its :class:`_Template`
PLANS = {
    "humanoid": _humanoid,
    "quadruped": _quadruped,
    "bird": _bird,
    "hand": _hand,
    "octopus": _octopus,
    "snake": _snake,
    "centaur": _centaur,
    "spider": _spider,
    "dinosaur": _dinosaur,
    "fish": _fish,
    "insect": _insect,
    "starfish": _starfish,
}


@dataclass(frozen=True)
class Profile:
    """The proportions of one class of a plan.

    Parameters
    ----------
    plan : str
        Key of :data:`PLANS`.
    length, thickness : dict of str -> float
        Factor per joint group on the bone offsets from the parent joint and
        on radii (groups not named keep 1.0).
    joint_length, joint_thickness : dict of str -> float
        Extra factors per joint name (a joint and its left/right copies are
        named ``<name>L`` / ``<name>R``: give the name without the side).
    spread : float
        Subjects of the class draw every group factor in
        ``[1 - spread, 1 + spread]`` around the profile (seeded, symmetric):
        0.12 for the classes sharing a plan (subjects of neighbouring classes
        overlap in proportions, as a large dog and a small wolf do), 0.22
        for a class alone on its plan.
    """

    plan: str
    length: dict = field(default_factory=dict)
    thickness: dict = field(default_factory=dict)
    joint_length: dict = field(default_factory=dict)
    joint_thickness: dict = field(default_factory=dict)
    spread: float = 0.12

    def length_of(self, group: str, joint: str) -> float:
        return self.length.get(group, 1.0) * self.joint_length.get(joint.rstrip("LR"), 1.0)

    def thickness_of(self, group: str, joint: str) -> float:
        return self.thickness.get(group, 1.0) * self.joint_thickness.get(joint.rstrip("LR"), 1.0)


# Quadrupeds (groups torso, head, leg, tail) and humanoids (torso, head, arm, leg) differ by
# proportions only.  The factors are plausible, not measured: a horse has long legs, neck and head,
# a cat a long thin tail and short legs, a wolf a long snout and a thick tail; a woman narrower
# shoulders and wider hips than a man, a child a large head and short limbs.
_QUADRUPEDS = {
    "cat": Profile("quadruped", length={"torso": 0.92, "head": 0.75, "leg": 0.78, "tail": 1.45},
                   thickness={"torso": 0.8, "head": 1.05, "leg": 0.78, "tail": 0.75}),
    "dog": Profile("quadruped", length={"torso": 1.0, "head": 1.0, "leg": 1.0, "tail": 0.9},
                   thickness={"torso": 1.0, "head": 1.05, "leg": 1.0, "tail": 1.0}),
    "wolf": Profile("quadruped", length={"torso": 1.12, "head": 1.2, "leg": 1.12, "tail": 1.05},
                    thickness={"torso": 1.05, "head": 1.0, "leg": 0.95, "tail": 1.55}),
    "horse": Profile("quadruped", length={"torso": 1.15, "head": 1.45, "leg": 1.45, "tail": 0.75},
                     thickness={"torso": 1.2, "head": 0.95, "leg": 0.85, "tail": 1.3}),
}
_HUMANOIDS = {
    "man": Profile("humanoid", length={"torso": 1.03, "head": 0.95, "arm": 1.05, "leg": 1.05},
                   thickness={"torso": 1.12, "head": 1.0, "arm": 1.1, "leg": 1.05},
                   joint_length={"shoulder": 1.08}),
    "woman": Profile("humanoid", length={"torso": 0.97, "head": 0.95, "arm": 0.95, "leg": 1.03},
                     thickness={"torso": 0.92, "head": 0.95, "arm": 0.85, "leg": 1.0},
                     joint_length={"shoulder": 0.86, "hip": 1.2}, joint_thickness={"pelvis": 1.18, "hip": 1.12}),
    "child": Profile("humanoid", length={"torso": 0.9, "head": 1.15, "arm": 0.8, "leg": 0.72},
                     thickness={"torso": 1.0, "head": 1.4, "arm": 0.95, "leg": 1.0}),
}

#: every class the generator knows: the default set's classes, then each plan under its own name
#: (the plan's neutral proportions)
CLASS_PROFILES: dict = {**_QUADRUPEDS, **_HUMANOIDS,
                        # a class alone on its plan varies more (several species of one kind)
                        **{p: Profile(p, spread=0.22) for p in PLANS if p not in ("humanoid", "quadruped")},
                        "humanoid": Profile("humanoid"), "quadruped": Profile("quadruped")}

#: the default set's classes, in the order ``generate(n_classes=k)`` takes them: the seven classes
#: sharing two plans first, then one class of each other plan
SYNTHETIC_CLASSES: list = [*_QUADRUPEDS, *_HUMANOIDS,
                           *[p for p in PLANS if p not in ("humanoid", "quadruped")]]

#: every accepted class name (:data:`SYNTHETIC_CLASSES` plus the plans' neutral classes)
ALL_CLASSES: list = list(CLASS_PROFILES)


def plan_of(cls: str) -> str:
    """The body plan of class ``cls``."""
    return CLASS_PROFILES[cls].plan
