"""The built-in data sets' generator: classed, articulated, near-isometric, watertight shapes.

Two sets are built from it (:func:`canonforms.retrieval.load_dataset`):

``synthetic`` (:func:`generate`, the default)
    Non-rigid classes in the style of TOSCA and SHREC'15: 17 classes, seven
    of which share two body plans and differ by proportions only (cat, dog,
    wolf, horse on the quadruped plan; man, woman, child on the humanoid
    plan), plus one class of each other plan (centaur, bird, hand, octopus,
    snake, spider, dinosaur, fish, insect, starfish).  Several subjects a
    class (proportions drawn around the class's profile), each model in its
    own pose drawn over the joints' full ranges (bent backs, limbs swung
    across and close to the body, tails curled through up to ~225 degrees).
``synthetic_humans`` (:func:`generate_humans`)
    SHREC'14-style humans: a class is a subject (men, women, children-like
    bodies of one humanoid plan, differing in height, limb proportions and
    girth), every subject in the *same* poses; pose labels are kept.

Pipeline (one module a stage)
-----------------------------
:mod:`.templates`
    Body plans (joint trees with rest positions, radii and joint limits,
    plus attached ellipsoids and capsules) and the classes' proportion
    profiles.
:mod:`.posing`
    A subject scales the plan by its class's profile and a seeded spread;
    a pose draws joint swings within their limits with a self-intersection
    check.
:mod:`.surface`
    The rest surface is the zero set of a smooth union of the primitives,
    meshed by marching cubes, decimated, relaxed and checked by
    :func:`canonforms.canon.validate_mesh`.
:mod:`.skinning`
    Smooth weights and dual-quaternion skinning move the rest mesh into the
    pose; the proportion morph carries the plan's reference mesh onto any
    subject with the same faces.
:mod:`.fusion`
    The ``topo_noise`` bridge.
:mod:`.api`
    :func:`generate_model`, :func:`generate`, :func:`generate_humans` and
    the on-disk cache.
:mod:`.calibration`
    How far apart poses, subjects and classes are (the calibration report).

Connectivity
------------
``remesh=True`` (the data sets' default) meshes every model on its own: the
subject's rest union on a grid shifted by a sub-cell offset drawn from the
model's seed, decimation, relaxation, the model's own skinning weights,
then the pose.  No two models share connectivity, as in real data sets.
``remesh=False`` gives every model of one plan the plan's connectivity:
the plan's reference body is meshed once and carried onto each subject's
proportions (:func:`.skinning._morph`), then posed by skinning, so vertex
``i`` is the same body point on every class, subject and pose of the plan
(ground-truth correspondence for pose-residual and calibration checks).

Variants (``variant=``)
-----------------------
``None``
    The clean skinned model.
``"noise"``
    The clean model with uniform vertex turbulence, as the paper's noisy
    TOSCA: every coordinate of every vertex gets an independent
    ``U(-a, a)`` offset with ``a = 0.01 * d`` and ``d`` the bounding-box
    diagonal of the clean model (seeded per model).  Connectivity is the
    clean model's.
``"topo_noise"``
    Topological noise, limbs fused where they come close: in the posed
    skeleton the capsule at a limb end (a bone ending in a leaf joint, or an
    attached fin, ear, feather or beak) that lies closest to a part at
    least three joints away in the tree (and not already touching it at
    rest) is joined to it by a short bridge capsule (radius 0.7 x the
    thinner of the two at the contact), taking the closest such pair whose
    bridge's middle half has a clearance of one bridge radius from the body.
    The surface is then re-meshed from the smooth union of the *posed*
    primitives plus the bridge: one handle more (genus 0 -> 1; more if the
    pose already made parts interpenetrate).  Where no pair qualifies (most
    snake poses) the model is only re-meshed (genus 0).  Connectivity
    differs from the clean model's.

Approximation notes
-------------------
Near-isometry comes from skinning: edges inside a rigid part keep their
length exactly, edges in a joint's blend region stretch on the outside of a
bend and shrink on the inside (a bent tube cannot stay isometric), and
webbing between bones owned by different joints (wings, finger bases)
stretches most; :func:`edge_length_change` measures it.  Dual-quaternion
skinning keeps strongly bent joints from collapsing (linear blending
shrinks a 90 degree blend by cos 45 deg).  Joint ranges and class
proportions are plausible, not measured anatomy; the collision check tests
primitives at sample balls, so near-contacts (and, rarely, a slight overlap
of blended surfaces) can remain.  ``topo_noise`` models come from the posed
primitives instead of skinning, so their joint blends are re-formed.

Models are cached on disk (``~/.cache/canonforms/synthetic`` or
``$CANONFORMS_CACHE/synthetic``), keyed by every parameter,
:data:`GENERATOR_VERSION` and a digest of this package's sources; a
corrupted cache file is regenerated.
"""

from .api import (
    GENERATOR_VERSION,
    HUMAN_BODIES,
    HUMAN_SIZES,
    NOISE_AMPLITUDE,
    SIZES,
    VARIANTS,
    default_cache_dir,
    edge_length_change,
    generate,
    generate_humans,
    generate_model,
    human_subject,
)
from .posing import POSE_STRENGTH
from .surface import mesh_topology
from .templates import ALL_CLASSES, CLASS_PROFILES, PLANS, SYNTHETIC_CLASSES, plan_of

__all__ = [
    "SYNTHETIC_CLASSES",
    "ALL_CLASSES",
    "CLASS_PROFILES",
    "PLANS",
    "plan_of",
    "SIZES",
    "HUMAN_SIZES",
    "HUMAN_BODIES",
    "GENERATOR_VERSION",
    "POSE_STRENGTH",
    "NOISE_AMPLITUDE",
    "VARIANTS",
    "generate_model",
    "generate",
    "generate_humans",
    "human_subject",
    "edge_length_change",
    "mesh_topology",
    "default_cache_dir",
]
