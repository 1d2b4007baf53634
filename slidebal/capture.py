"""The physical bound on a recovery from rest: how far past each sole edge a COM displaced from
rest can be brought back by any controller of this body (the basin maps' dotted line).

With the COM at rest past an edge, the centre of pressure can go no further than that edge, so the
ankle alone cannot bring the COM back. The rest of the body can, by turning part of itself about
the stance hip: the linear inverted pendulum with a flywheel of Pratt et al. (2006, "Capture
point: a step toward humanoid push recovery"), a point mass m at height z over the edge p and a
flywheel of inertia I driven by the hip torque tau:

    xddot = omega^2 (x - p) - tau / (m z),      omega = sqrt(g / z)

The most it can capture is the bang-bang torque, +tau_max for t1 and -tau_max for t1, which starts
and stops the flywheel with it turned by theta = tau_max t1^2 / I, its usable range. Starting at
rest at x0 past p, the COM comes to rest over p (its capture point does not run off) if

    x0 - p = tau_max / (m g) (1 - exp(-omega t1))^2,      t1 = sqrt(theta I / tau_max).

Where the ankle's torque limit holds the COM nearer than the edge (tau_ankle / (m g) < edge: 150 N m
holds 0.204 m, the toe is 0.220 m ahead of the ankle) the pendulum pivots there, and the bound past
that edge is the difference plus the flywheel's reach.

The numbers come from the model itself: its mass, its COM height at the joints' nominal angles, the
stance ankle's and hip's torque limits, and the centroidal inertia of the flywheel (the trunk, or
the trunk and the swing leg as one rigid body in the nominal posture), turned at most by the
stance hip's range from its nominal angle (0.7 rad of adduction sideways).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from slidebal import model
from slidebal.params import BipedParams

GRAVITY = 9.81  # [m/s^2]
TRUNK = ("torso",)
TRUNK_AND_SWING_LEG = ("torso", "swing_thigh", "swing_shank", "swing_foot")
FLYWHEEL_ANGLE = 1.0  # [rad] the flywheel's usable turn of the maps' bound, at most the hip's range


class Edges(NamedTuple):
    """One value per sole edge [m]: ahead of the toe, behind the heel, past the stance-side and the
    swing-side edges (dx > 0 forward, dy > 0 toward the stance side)."""

    toe: float
    heel: float
    stance: float
    swing: float


def flywheel_reach(torque, inertia, angle, mass, com_height):
    """[m] the farthest offset from rest past the pivot that the flywheel captures (module text):
    torque [N m], inertia [kg m^2], angle [rad], mass [kg], com_height [m]; numpy broadcasting."""
    omega = np.sqrt(GRAVITY / com_height)  # [1/s]
    t1 = np.sqrt(angle * inertia / torque)  # [s] each half of the bang-bang torque
    return torque / (mass * GRAVITY) * (1.0 - np.exp(-omega * t1)) ** 2


def _composite_inertia(m: mujoco.MjModel, d: mujoco.MjData, bodies: tuple[str, ...]) -> np.ndarray:
    """(3, 3) [kg m^2] the bodies' inertia about their common COM, world axes (d after mj_forward)."""
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    masses = m.body_mass[ids]
    com = masses @ d.xipos[ids] / masses.sum()
    inertia = np.zeros((3, 3))
    for i, mass in zip(ids, masses):
        rotation = d.ximat[i].reshape(3, 3)
        r = d.xipos[i] - com
        inertia += rotation @ np.diag(m.body_inertia[i]) @ rotation.T + mass * (r @ r * np.eye(3) - np.outer(r, r))
    return inertia


def _nominal(p: BipedParams) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The welded model and its data at the joints' nominal angles (after mj_forward)."""
    m = model.controller_model(p)
    d = mujoco.MjData(m)
    d.qpos[:] = [j.nominal for j in p.joints]
    mujoco.mj_forward(m, d)
    return m, d


def omega(p: BipedParams = BipedParams()) -> float:
    """[1/s] sqrt(g / z), z the COM height at the joints' nominal angles. A COM at x moving at xdot
    has its capture point at x + xdot / omega; the bound holds for it as for a COM at rest there
    (the pendulum's capture point moves by itself alone: xi_dot = omega (xi - p - tau / (m g)))."""
    _, d = _nominal(p)
    return float(np.sqrt(GRAVITY / d.subtree_com[0][2]))


def bound(p: BipedParams = BipedParams(), flywheel: tuple[str, ...] = TRUNK_AND_SWING_LEG,
          angle: float = FLYWHEEL_ANGLE) -> Edges:
    """[m] how far past each sole edge a COM displaced from rest can be recovered, the flywheel
    turned by `angle` [rad] or the stance hip's range, whichever is less (negative: the ankle's
    torque limit stops it short of the edge by more than the flywheel reaches)."""
    m, d = _nominal(p)
    mass, com_height = float(m.body_subtreemass[0]), float(d.subtree_com[0][2])
    inertia = _composite_inertia(m, d, flywheel)
    joints = {j.name: j for j in p.joints}
    weight = mass * GRAVITY  # [N]
    x_min, x_max, y_min, y_max = p.support_polygon()

    def past(edge, ankle, hip, axis):
        held = min(edge, joints[ankle].torque / weight)  # [m] the farthest the ankle pivots the body from
        low, high = joints[hip].range
        turn = min(angle, joints[hip].nominal - low, high - joints[hip].nominal)  # [rad] within the hip's range
        return held - edge + float(flywheel_reach(joints[hip].torque, inertia[axis, axis], turn, mass, com_height))

    sagittal = dict(ankle="stance_ankle_pitch", hip="stance_hip_flexion", axis=1)
    lateral = dict(ankle="stance_ankle_roll", hip="stance_hip_adduction", axis=0)
    return Edges(toe=past(x_max, **sagittal), heel=past(-x_min, **sagittal),
                 stance=past(y_max, **lateral), swing=past(-y_min, **lateral))
