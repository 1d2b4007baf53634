"""The MJX plant: one physics step of the floating biped, and its contact wrench.

`step` is `mjx.step` for the Euler integrator with an `optimization_barrier` between `mjx.forward`
and `mjx.euler`. Same arithmetic; the barrier keeps XLA from fusing the two halves into one
giant program, which on a small CPU turned a 10+ minute compile into tens of seconds
(DESIGN.md section 7, measured again on this model in the closing notes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from slidebal import kinematics
from slidebal._mjx_import import mjx
from slidebal.model import plant_model
from slidebal.params import BipedParams
from slidebal.qp import unrolled

N_FREE_Q, N_FREE_V = 7, 6  # free joint of the stance foot: qpos (pos 3, quat 4), qvel (lin 3, ang 3)
# [m] resting penetration of the stance sole's contact spheres under the body's weight (measured
# quasi-statically at the nominal posture); episodes start there so the floor carries the body at once.
SOLE_SINK = 0.00244


# A planar sink profile over four corners can centre its pressure only inside the diamond
# |u| + |v| <= 1 (u, v: offsets from the sole's centre in half-lengths, half-widths) with every
# corner touching (to first order in the tilt: at 0.99 of it a corner may float by 0.1 mm); the
# initial target is pulled into this fraction of it.
PRESSURE_REACH = 0.99
TILT_NEWTON_STEPS = 4


def _axis_quat(axis: int, angle):
    """(4,) unit quaternion (w, x, y, z) of a rotation by angle [rad] about world axis 0, 1 or 2."""
    return jnp.zeros(4, jnp.result_type(angle)).at[0].set(jnp.cos(0.5 * angle)).at[1 + axis].set(jnp.sin(0.5 * angle))


def _quat_mul(a, b):
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return jnp.concatenate([(w1 * w2 - v1 @ v2)[None], w1 * v2 + w2 * v1 + jnp.cross(v1, v2)])


def _tilted_root(q0, tilt, z, p: BipedParams):
    """(root qpos (7,), ankle (roll, pitch) (2,) [rad]) of a stance foot tilted by tilt = (d_roll,
    d_pitch) [rad] at ankle height z [m], with the ankle angles that keep the shank's world
    orientation Rx(roll0) Ry(pitch0): R_foot = Rx(roll0) Ry(d_pitch) Rx(d_roll - roll0)."""
    roll0, pitch0 = q0[0], q0[1]
    quat = _quat_mul(_quat_mul(_axis_quat(0, roll0), _axis_quat(1, tilt[1])), _axis_quat(0, tilt[0] - roll0))
    root = jnp.concatenate([jnp.zeros(2, q0.dtype), jnp.reshape(z, (1,)), quat])
    return root, jnp.stack([roll0 - tilt[0], pitch0 - tilt[1]])


def _corner_sinks(root, p: BipedParams):
    """(corner xy (4, 2) [m], sink (4,) [m]) of the stance sole's contact spheres below the floor."""
    centres = root[:3] + jnp.array(p.contact_centres(), root.dtype) @ _quat_to_mat(root[3:7]).T
    return centres[:, :2], p.contact_radius - centres[:, 2]


def reachable_cop(cop, p: BipedParams = BipedParams()):
    """(2,) [m] cop pulled into PRESSURE_REACH of the diamond a four-corner planar sink can centre."""
    x0, x1, y0, y1 = p.support_polygon()
    centre, half = jnp.array([x0 + x1, y0 + y1]) / 2, jnp.array([x1 - x0, y1 - y0]) / 2
    uv = (cop - centre) / half
    scale = jnp.minimum(1.0, PRESSURE_REACH / jnp.maximum(jnp.sum(jnp.abs(uv)), 1e-12))
    return centre + scale * uv * half


def initial_qpos(q0, p: BipedParams = BipedParams(), cop=None):
    """(19,) plant qpos: stance ankle above the origin, joints at q0 (12,), at rest on the floor.

    cop None: the foot flat, every corner sphere sunk by SOLE_SINK (uniform pressure, centred on the
    sole). cop (2,) [m]: where the floor's push should start centred (e.g. the COM's ground
    projection; pulled into PRESSURE_REACH of the reachable diamond): the foot is tilted by a fraction of a
    degree so that the corner sinks (mean SOLE_SINK) put the centre of a sink-proportional pressure
    there, and the stance ankle angles take the tilt back so every link above the foot sits where
    q0 puts it (as the controller reads the ankle in world axes, `controller_joints`, it sees q0).
    Without it, a body leaning towards an edge starts on a centred pressure that must travel to
    the edge first, rocking the light foot.
    """
    z_flat = jnp.asarray(p.ankle_z - SOLE_SINK, q0.dtype)
    if cop is None:
        root = jnp.concatenate([jnp.array([0.0, 0.0], q0.dtype), z_flat[None], jnp.array([1.0, 0.0, 0.0, 0.0], q0.dtype)])
        return jnp.concatenate([root, q0])
    target = reachable_cop(jnp.asarray(cop, q0.dtype), p)

    def residual(u):  # u = (d_roll, d_pitch, z)
        xy, sink = _corner_sinks(_tilted_root(q0, u[:2], u[2], p)[0], p)
        return jnp.concatenate([sink @ xy / jnp.sum(sink) - target, jnp.mean(sink)[None] - SOLE_SINK])

    def newton(_, u):
        return u - jnp.linalg.solve(jax.jacfwd(residual)(u), residual(u))

    u = jax.lax.fori_loop(0, TILT_NEWTON_STEPS, newton, jnp.concatenate([jnp.zeros(2, q0.dtype), z_flat[None]]))
    root, ankle = _tilted_root(q0, u[:2], u[2], p)
    return jnp.concatenate([root, q0.at[0].set(ankle[0]).at[1].set(ankle[1])])


def initial_qvel(chain: kinematics.Chain, qpos, axes, v):
    """(18,) plant qvel: the stance foot at rest, the body moving along the lean's joint rates
    axes (12, 2) (posture.lean_axes) so that the whole-body COM's horizontal velocity is v (2,)
    [m/s], at the plant state qpos (19,) (initial_qpos) of the true model's chain.

    With the foot at rest the COM moves at R_foot J_com(q) qdot: J_com (3, 12) the welded chain's
    COM Jacobian at the plant's hinge angles q, R_foot the foot's orientation (tilted by a fraction
    of a degree, initial_qpos). So qdot = axes a_dot with a_dot (2,) [rad/s] the stance ankle's
    (roll, pitch) rates solving the 2 x 2 system (R_foot J_com axes)[:2] a_dot = v. The vertical
    velocity is what the lean's turn about the ankle gives; v = 0 gives zeros.
    """
    def com(q):  # (3,) [m] whole-body COM, welded frame
        links = kinematics.link_coms(chain, kinematics.forward(chain, q))  # (L, 3) [m]
        return unrolled.matmul(chain.mass / jnp.sum(chain.mass), links)

    rates = unrolled.matmul(_quat_to_mat(qpos[3:7]), jax.jacfwd(com)(qpos[N_FREE_Q:]))  # (3, 12) world
    a_dot = jnp.linalg.solve(unrolled.matmul(rates[:2], axes), jnp.asarray(v, qpos.dtype))
    return jnp.concatenate([jnp.zeros(N_FREE_V, qpos.dtype), unrolled.matmul(axes, a_dot)])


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
    return qfrc[:3], unrolled.matmul(rot, qfrc[3:6]), d.qpos[:3]


def _quat_to_mat(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _shank(qpos):
    """(shank, foot, Rx(roll)), each (3, 3): the stance shank's world orientation
    R_foot Rx(roll) Ry(pitch), the foot's R_foot, and Rx of the stance ankle's roll joint angle."""
    roll, pitch = qpos[N_FREE_Q], qpos[N_FREE_Q + 1]
    rx = jnp.array([[1.0, 0.0, 0.0], [0.0, jnp.cos(roll), -jnp.sin(roll)], [0.0, jnp.sin(roll), jnp.cos(roll)]])
    ry = jnp.array([[jnp.cos(pitch), 0.0, jnp.sin(pitch)], [0.0, 1.0, 0.0], [-jnp.sin(pitch), 0.0, jnp.cos(pitch)]])
    foot = _quat_to_mat(qpos[3:7])
    return unrolled.matmul(unrolled.matmul(foot, rx), ry), foot, rx


def _yaw_roll_pitch(r):
    """(yaw, roll, pitch) [rad] of a rotation r = Rz(yaw) Rx(roll) Ry(pitch)."""
    return (jnp.arctan2(-r[0, 1], r[1, 1]), jnp.arctan2(r[2, 1], jnp.hypot(r[2, 0], r[2, 2])),
            jnp.arctan2(-r[2, 0], r[2, 2]))


def stance_pose(qpos):
    """(ankle xy (2,) [m], heading (cos yaw, sin yaw) (2,)) of the plant's stance leg: the ankle's
    horizontal position and the stance shank's yaw, the turn `controller_joints` takes out."""
    qpos = jnp.asarray(qpos)
    yaw, _, _ = _yaw_roll_pitch(_shank(qpos)[0])
    return qpos[:2], jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])


def controller_joints(qpos, qvel):
    """(q (12,), qdot (12,)) as the controller's welded-foot model should see them.

    The controller assumes the stance foot flat on the floor, facing +x. MuJoCo's soft contacts let
    the light foot rock by fractions of a millimetre at high frequency; read through the ankle
    joints that motion would look like fast ankle motion and the loop would feed it back. So the
    stance ankle angles are replaced by the shank's world orientation written as
    R_foot Rx(roll) Ry(pitch) = Rz(yaw') Rx(roll') Ry(pitch'), less its yaw': (roll', pitch'), and
    their rates by the shank's angular velocity in the same axes. Every link above the ankle then
    sits in the model as in the plant turned by -yaw' about the ankle, exactly (`stance_pose` gives
    the turn). With the foot flat and facing +x, this is the identity. (Until 2026-12-17 yaw' was
    dropped from a roll-pitch reading of the world orientation: on a turned foot the leaned
    shank's roll leaked into pitch, 0.029 rad at a 6.3 deg turn, 26 mm at the COM.)
    """
    qpos, qvel = jnp.asarray(qpos), jnp.asarray(qvel)
    q, qdot = qpos[N_FREE_Q:], qvel[N_FREE_V:]
    shank, foot, rx = _shank(qpos)
    yaw, roll_w, pitch_w = _yaw_roll_pitch(shank)
    # Shank angular velocity, world: foot's (its free joint's rate is in the foot's frame) + ankle
    # roll about the foot's x + ankle pitch about the rolled y; = yaw' z + roll' Rz x + pitch' Rz Rx y.
    omega = unrolled.matmul(foot, qvel[3:6] + jnp.array([qdot[0], 0.0, 0.0]) + rx[:, 1] * qdot[1])
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    axes = jnp.array([[0.0, c, -s * jnp.cos(roll_w)], [0.0, s, c * jnp.cos(roll_w)], [1.0, 0.0, jnp.sin(roll_w)]])
    rates = unrolled.matmul(unrolled.inv3(axes), omega)  # (yaw', roll', pitch') rates
    return q.at[0].set(roll_w).at[1].set(pitch_w), qdot.at[0].set(rates[1]).at[1].set(rates[2])
