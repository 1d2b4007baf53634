"""The MJX plant: one physics step of the floating biped, and its contact wrench.

`step` is `mjx.step` for the Euler integrator with an `optimization_barrier` between `mjx.forward`
and `mjx.euler`. Same arithmetic; the barrier keeps XLA from fusing the two halves into one
giant program, which on a small CPU turned a 10+ minute compile into tens of seconds
(DESIGN.md section 7, measured again on this model in the closing notes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco import mjx

from slidebal.model import plant_model
from slidebal.params import BipedParams

N_FREE_Q, N_FREE_V = 7, 6  # free joint of the stance foot: qpos (pos 3, quat 4), qvel (lin 3, ang 3)
# [m] resting penetration of the stance sole's contact spheres under the body's weight (measured
# quasi-statically at the nominal posture); episodes start there so the floor carries the body at once.
SOLE_SINK = 0.00244


def initial_qpos(q0, p: BipedParams = BipedParams()):
    """(19,) plant qpos: stance foot flat at the origin, joints at q0 (12,)."""
    root = jnp.array([0.0, 0.0, p.ankle_z - SOLE_SINK, 1.0, 0.0, 0.0, 0.0], q0.dtype)
    return jnp.concatenate([root, q0])


def put_model(p: BipedParams = BipedParams()) -> mjx.Model:
    return mjx.put_model(plant_model(p))


def step(m: mjx.Model, d: mjx.Data, ctrl) -> mjx.Data:
    """Advance the plant one time step with joint torques ctrl (12,) [N m]."""
    d = mjx.forward(m, d.replace(ctrl=ctrl))
    d = jax.lax.optimization_barrier(d)
    return mjx.euler(m, d)


def root_wrench(d) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Net contact wrench on the biped, from the free joint's constraint force.

    Returns (force (3,) [N] world, torque (3,) [N m] world, about origin), origin (3,) = the stance
    foot frame origin (stance ankle). Joint limits act on hinges only, so the free joint's share of
    qfrc_constraint is the floor's push alone. Works on mjx.Data and mujoco.MjData.
    """
    qfrc = d.qfrc_constraint[:N_FREE_V]
    quat = d.qpos[3:7]
    rot = _quat_to_mat(quat)
    return qfrc[:3], rot @ qfrc[3:6], d.qpos[:3]


def _quat_to_mat(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])



def controller_joints(qpos, qvel):
    """(q (12,), qdot (12,)) as the controller's welded-foot model should see them.

    The controller assumes the stance foot flat on the floor. MuJoCo's soft contacts let the light
    foot rock by fractions of a millimetre at high frequency; read through the ankle joints that
    motion would look like fast ankle motion and the loop would feed it back. So the stance ankle
    angles are replaced by the world orientation of the shank, R_foot Rx(roll) Ry(pitch) =
    Rx(roll') Ry(pitch') (the foot's small yaw is dropped), and their rates by the shank's world
    angular velocity in the ankle axes. With the foot exactly flat, this is the identity.
    """
    qpos, qvel = jnp.asarray(qpos), jnp.asarray(qvel)
    q, qdot = qpos[N_FREE_Q:], qvel[N_FREE_V:]
    foot = _quat_to_mat(qpos[3:7])
    roll, pitch = q[0], q[1]
    rx = jnp.array([[1.0, 0.0, 0.0], [0.0, jnp.cos(roll), -jnp.sin(roll)], [0.0, jnp.sin(roll), jnp.cos(roll)]])
    ry = jnp.array([[jnp.cos(pitch), 0.0, jnp.sin(pitch)], [0.0, 1.0, 0.0], [-jnp.sin(pitch), 0.0, jnp.cos(pitch)]])
    shank = foot @ rx @ ry
    roll_w = jnp.arctan2(shank[2, 1], shank[1, 1])
    pitch_w = jnp.arctan2(shank[0, 2], shank[0, 0])
    # Shank angular velocity, world: foot's + ankle roll about the foot's x + pitch about the rolled y.
    omega = foot @ (qvel[3:6] + jnp.array([qdot[0], 0.0, 0.0]) + rx @ jnp.array([0.0, qdot[1], 0.0]))
    axis_roll = jnp.array([1.0, 0.0, 0.0])
    axis_pitch = jnp.array([0.0, jnp.cos(roll_w), jnp.sin(roll_w)])
    rates = jnp.linalg.lstsq(jnp.stack([axis_roll, axis_pitch], 1), omega)[0]
    return q.at[0].set(roll_w).at[1].set(pitch_w), qdot.at[0].set(rates[0]).at[1].set(rates[1])
