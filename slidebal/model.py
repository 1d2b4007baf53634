"""The biped as MuJoCo models, built from `BipedParams` (paper section II.A).

Tree rooted at the stance (left) foot, seven links:

    stance_foot -> stance_shank -> stance_thigh -> torso (HAT) -> swing_thigh -> swing_shank -> swing_foot

Every body frame is aligned with the world at q = 0 (all hinge axes along world x, y or z). Each
body's frame origin is its proximal joint (toward the stance foot): the stance shank's at the
stance ankle, the torso's at the stance hip, the swing thigh's at the swing hip, and so on.

- plant: a free joint on the stance foot + 12 hinges, foot boxes against a floor plane, 12 torque
  motors (`slidebal/assets/biped.xml`, shipped in the package).
- controller model: the same tree with the stance foot welded to the world (12 DOF), the
  controller's "slightly simplified model" (paper section II.D) when its masses and inertias are
  scaled by error factors.
"""

from __future__ import annotations

import functools
import importlib.resources
import pathlib

import mujoco
import numpy as np

from slidebal.params import BipedParams
from slidebal.shipped import ASSET

LINKS = ("stance_foot", "stance_shank", "stance_thigh", "torso", "swing_thigh", "swing_shank", "swing_foot")
SOLES = ("stance_sole", "swing_sole")  # sole boxes (shape, tilt and clearance measures)
CONTACTS = tuple(f"{foot}_contact{i}" for foot in ("stance_foot", "swing_foot") for i in range(4))
# The legs' capsules, stance side then swing side (a foot's capsule spans its sole box); each swing
# capsule touches each stance capsule (LEG_PAIRS), frictionless, in the plant and nowhere else.
LEG_CAPSULES = tuple(f"{side}_{part}_geom" for side in ("stance", "swing") for part in ("thigh", "shank", "foot"))
LEG_PAIRS = tuple((a, b) for a in range(3) for b in range(3, 6))  # (stance, swing) indices into LEG_CAPSULES


def _add_link(parent, name, pos, mass, com, inertia):
    """A body with explicit inertial data: mass [kg], com (3,) [m] in body frame, diag inertia [kg m^2]."""
    body = parent.add_body(name=name, pos=list(pos))
    body.explicitinertial = True
    body.mass = mass
    body.ipos = list(com)
    body.inertia = list(inertia)
    return body


def _segment_inertia(mass, length, gyration, radius):
    """Diagonal inertia of a long segment along z: transverse from the Winter radius of gyration."""
    transverse = mass * (gyration * length) ** 2
    return (transverse, transverse, 0.5 * mass * radius**2)


def _add_capsule(body, name, a, b, radius, y=0.0, z=0.0, axis=2):
    """A capsule from a to b [m] along body axis `axis` (2: z, at x = 0, y; 0: x, at y, z); it
    collides only through explicit pairs (LEG_PAIRS)."""
    ends = np.array([[0.0, y, z]] * 2)
    ends[:, axis] = a, b
    geom = body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[radius, 0, 0])
    geom.fromto = list(ends.reshape(-1))
    geom.contype = geom.conaffinity = 0
    geom.rgba = [0.7, 0.6, 0.5, 1]


def _add_foot(parent, name, pos, p: BipedParams):
    """Foot body at the ankle: a sole box (shape only) and four contact spheres at its corners.

    Contacts are spheres rather than the box because MJX's plane-box collision keeps only the
    corners within 1 mm of the deepest one: on a soft floor a foot tilted by 0.2 degrees lost two
    of its four contacts for a step (normal force 750 N -> 294 N, every ~18 steps), which C MuJoCo
    never does. Sphere-plane contacts are the same in both. The spheres' lowest points are the
    sole's corners, so the support polygon is the sole's outline.
    """
    m = p.foot.mass * p.mass
    lx, ly, lz = p.foot_length, 2 * p.foot_half_width, p.ankle_z
    centre = (p.toe - 0.5 * lx, 0.0, -0.5 * lz)
    k = p.foot.gyration * lx
    inertia = (m * (ly**2 + lz**2) / 12, m * k**2, m * k**2)
    body = _add_link(parent, name, pos, m, centre, inertia)
    radius = 0.5 * ly  # the leg contacts' foot: a capsule as wide as the sole, along it
    _add_capsule(body, f"{name}_geom", p.toe - lx + radius, p.toe - radius, radius, z=centre[2], axis=0)
    sole = body.add_geom(name=name.replace("foot", "sole"), type=mujoco.mjtGeom.mjGEOM_BOX)
    sole.size = [0.5 * lx, 0.5 * ly, 0.5 * lz]
    sole.pos = list(centre)
    sole.contype = sole.conaffinity = 0
    sole.rgba = [0.3, 0.3, 0.35, 1]
    for i, centre in enumerate(p.contact_centres()):
        ball = body.add_geom(name=f"{name}_contact{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[p.contact_radius, 0, 0])
        ball.pos = list(centre)
        ball.friction = [p.friction, 0.005, 0.0001]
        ball.solref = [p.contact_timeconst, 1.0]
        ball.rgba = [0.3, 0.3, 0.35, 1]
    return body


def build_spec(p: BipedParams = BipedParams(), floating: bool = True) -> mujoco.MjSpec:
    """The biped as an MjSpec: the plant (`floating`) or the welded controller model."""
    spec = mujoco.MjSpec()
    spec.modelname = "slidebal_biped" if floating else "slidebal_biped_controller"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.degree = False  # joint ranges in radians
    spec.option.timestep = p.timestep
    spec.option.iterations = p.solver_iterations
    spec.option.ls_iterations = p.ls_iterations
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    world = spec.worldbody
    if floating:
        floor = world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
        floor.friction = [p.friction, 0.005, 0.0001]
        world.add_light(name="sun", pos=[0, -2, 4], dir=[0, 0.4, -1])
        world.add_camera(name="side", pos=[0.3, -4.0, 1.0], quat=[0.7071068, 0.7071068, 0, 0])

    ls, lt, lh = p.length(p.shank), p.length(p.thigh), p.length(p.hat)
    ms, mt, mh = (s.mass * p.mass for s in (p.shank, p.thigh, p.hat))
    w = p.hip_separation

    stance_foot = _add_foot(world, "stance_foot", (0, 0, p.ankle_z), p)
    if floating:
        stance_foot.add_freejoint(name="root")
    # Stance leg, distal to proximal: COM at (1 - com) of the length above the distal joint.
    shank = _add_link(stance_foot, "stance_shank", (0, 0, 0), ms, (0, 0, (1 - p.shank.com) * ls),
                      _segment_inertia(ms, ls, p.shank.gyration, p.shank.radius))
    _add_capsule(shank, "stance_shank_geom", 0, ls, p.shank.radius)
    thigh = _add_link(shank, "stance_thigh", (0, 0, ls), mt, (0, 0, (1 - p.thigh.com) * lt),
                      _segment_inertia(mt, lt, p.thigh.gyration, p.thigh.radius))
    _add_capsule(thigh, "stance_thigh_geom", 0, lt, p.thigh.radius)
    torso = _add_link(thigh, "torso", (0, 0, lt), mh, (0, -0.5 * w, p.hat.com * lh),
                      _segment_inertia(mh, lh, p.hat.gyration, p.hat.radius))
    _add_capsule(torso, "torso_geom", 0.1 * lh, lh, p.hat.radius, y=-0.5 * w)
    torso.add_site(name="pelvis", pos=[0, -0.5 * w, 0])
    # Swing leg, proximal to distal.
    sthigh = _add_link(torso, "swing_thigh", (0, -w, 0), mt, (0, 0, -p.thigh.com * lt),
                       _segment_inertia(mt, lt, p.thigh.gyration, p.thigh.radius))
    _add_capsule(sthigh, "swing_thigh_geom", 0, -lt, p.thigh.radius)
    sshank = _add_link(sthigh, "swing_shank", (0, 0, -lt), ms, (0, 0, -p.shank.com * ls),
                       _segment_inertia(ms, ls, p.shank.gyration, p.shank.radius))
    _add_capsule(sshank, "swing_shank_geom", 0, -ls, p.shank.radius)
    _add_foot(sshank, "swing_foot", (0, 0, -ls), p)
    # The feet touch the floor only: without this the two feet's 4 x 4 corner spheres are 16 more
    # contacts, which MJX carries in every step (64 of its 108 constraint rows) though they touch
    # only where two corners meet (docs/benchmarks.md of commit cd071cf, "The feet no longer collide with each other").
    spec.add_exclude(bodyname1="stance_foot", bodyname2="swing_foot")
    if floating:  # the legs collide with each other (frictionless: one constraint row a pair)
        for a, b in LEG_PAIRS:
            pair = spec.add_pair(geomname1=LEG_CAPSULES[a], geomname2=LEG_CAPSULES[b])
            pair.condim = 1

    for j in p.joints:
        joint = spec.body(j.body).add_joint(name=j.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(j.axis))
        joint.range = list(j.range)
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        act = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.ctrlrange = [-j.torque, j.torque]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return spec


@functools.lru_cache(maxsize=8)
def plant_model(p: BipedParams = BipedParams()) -> mujoco.MjModel:
    return build_spec(p, floating=True).compile()


@functools.lru_cache(maxsize=8)
def controller_model(p: BipedParams = BipedParams()) -> mujoco.MjModel:
    return build_spec(p, floating=False).compile()


def scaled_controller_model(p: BipedParams, mass_error: float, inertia_error: float) -> mujoco.MjModel:
    """A copy of the controller model whose link masses and inertias are scaled (model error)."""
    m = build_spec(p, floating=False).compile()  # a fresh model; an XML round trip rounds to 6 digits
    m.body_mass[1:] *= mass_error
    m.body_inertia[1:] *= inertia_error
    return m


def mjcf(p: BipedParams = BipedParams()) -> str:
    return build_spec(p, floating=True).to_xml()


def write_asset(p: BipedParams = BipedParams()) -> pathlib.Path:
    """Write the plant's MJCF over the shipped copy (ASSET); its path."""
    with importlib.resources.as_file(ASSET) as path:
        path.write_text(mjcf(p))
    return path


def nominal_joint_angles(p: BipedParams = BipedParams()) -> np.ndarray:
    """(12,) [rad] the joints' nominal angles from the parameter table (before balancing)."""
    return np.array([j.nominal for j in p.joints])


if __name__ == "__main__":  # python -m slidebal.model: regenerate slidebal/assets/biped.xml
    print(write_asset())
