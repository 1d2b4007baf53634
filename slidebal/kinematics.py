"""Forward kinematics of the controller's 12-DOF chain in JAX, and link-level Jacobians.

The controller model is a serial chain of seven links rooted at the welded stance foot
(`slidebal.model.LINKS`). Forward kinematics follows MuJoCo's `mj_kinematics` exactly (a body's
joints rotate it in order about their world axes through their anchors), so every quantity here
can be checked against the C API. Written by hand rather than with `mjx.kinematics`: a 12-hinge
chain compiles in a fraction of a second this way.

Jacobian columns are the paper's s_i (eq. 7, 9): for a point p on link i and hinge j at or below
link i, the linear column is a_j x (p - anchor_j) and the angular one a_j (a_j the hinge's world
axis). Velocity-product terms (Psi_const of eq. 8, 10) are the exact time derivative
(d/dt J) qdot, taken as a forward-mode derivative of q -> J(q) qdot along qdot: the same numbers as
eq. 10's sum of cross products, with no bookkeeping of spatial transforms.

Shapes: L = 7 links, n = 12 joints. Units: m, rad, kg.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from slidebal.model import LINKS
from slidebal.params import JOINTS
from slidebal.qp.unrolled import einsum, matmul

N_LINKS = len(LINKS)
JOINT_LINK = tuple(LINKS.index(j.body) for j in JOINTS)  # (n,) the link each joint moves


class Chain(NamedTuple):
    """The controller model as arrays (a pytree: mass and inertia can be traced per instance)."""

    body_pos: jax.Array  # (L, 3) link origin in its parent's frame
    body_rot: jax.Array  # (L, 3, 3) link frame in its parent's frame (at q = 0)
    joint_axis: jax.Array  # (n, 3) hinge axis in its link's frame
    joint_pos: jax.Array  # (n, 3) hinge anchor in its link's frame
    com: jax.Array  # (L, 3) link COM in the link frame
    inertia: jax.Array  # (L, 3, 3) link inertia about its COM, link frame [kg m^2]
    mass: jax.Array  # (L,) [kg]
    pelvis: jax.Array  # (3,) pelvis point in the torso frame


def chain_from_model(m: mujoco.MjModel, dtype=jnp.float32) -> Chain:
    """Read the welded controller model (`slidebal.model.controller_model`) into arrays."""
    assert m.nbody == N_LINKS + 1 and m.nq == m.nv == 12, "expects the 12-DOF controller model"
    assert all(m.body_parentid[b] == b - 1 for b in range(2, m.nbody)), "expects a serial chain"
    assert tuple(int(b) - 1 for b in m.jnt_bodyid) == JOINT_LINK, "joint order differs from params.JOINTS"

    def rot(quat):  # (k, 4) -> (k, 3, 3)
        out = np.zeros((len(quat), 9))
        for k, qk in enumerate(quat):
            mujoco.mju_quat2Mat(out[k], qk)
        return out.reshape(-1, 3, 3)

    irot = rot(m.body_iquat[1:])
    inertia = irot @ (m.body_inertia[1:, :, None] * np.eye(3)) @ irot.transpose(0, 2, 1)
    pelvis = m.site_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pelvis")]
    to = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    return Chain(
        body_pos=to(m.body_pos[1:]), body_rot=to(rot(m.body_quat[1:])),
        joint_axis=to(m.jnt_axis), joint_pos=to(m.jnt_pos),
        com=to(m.body_ipos[1:]), inertia=to(inertia), mass=to(m.body_mass[1:]),
        pelvis=to(pelvis),
    )


def scale_inertia(chain: Chain, mass_error, inertia_error) -> Chain:
    """The controller's simplified model: link masses x mass_error, inertias x inertia_error."""
    return chain._replace(mass=chain.mass * mass_error, inertia=chain.inertia * inertia_error)


def _axis_angle(axis, angle):
    """(3,), () -> (3, 3) rotation about a unit axis (Rodrigues)."""
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]], dtype=axis.dtype)
    return jnp.eye(3, dtype=axis.dtype) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * matmul(k, k)


class Frames(NamedTuple):
    pos: jax.Array  # (L, 3) link origins
    rot: jax.Array  # (L, 3, 3) link orientations
    anchor: jax.Array  # (n, 3) hinge anchors
    axis: jax.Array  # (n, 3) hinge axes, world frame


def forward(chain: Chain, q) -> Frames:
    """Link frames and hinge axes at joint angles q (n,), as MuJoCo's mj_kinematics."""
    pos, rot = jnp.zeros(3, q.dtype), jnp.eye(3, dtype=q.dtype)
    link_pos, link_rot, anchors, axes = [], [], [None] * len(q), [None] * len(q)
    for i in range(N_LINKS):
        pos, rot = pos + matmul(rot, chain.body_pos[i]), matmul(rot, chain.body_rot[i])
        for j in (j for j, link in enumerate(JOINT_LINK) if link == i):
            axis, anchor = matmul(rot, chain.joint_axis[j]), pos + matmul(rot, chain.joint_pos[j])
            turn = _axis_angle(axis, q[j])
            rot, pos = matmul(turn, rot), anchor + matmul(turn, pos - anchor)
            anchors[j], axes[j] = anchor, axis
        link_pos.append(pos)
        link_rot.append(rot)
    return Frames(jnp.stack(link_pos), jnp.stack(link_rot), jnp.stack(anchors), jnp.stack(axes))


def link_coms(chain: Chain, f: Frames):
    """(L, 3) link COM positions, world."""
    return f.pos + einsum("lij,lj->li", f.rot, chain.com)


def _ancestry(dtype):
    """(L, n) 1 where joint j moves link i (j at or below i in the chain)."""
    link = np.asarray(JOINT_LINK)
    return jnp.asarray(link[None, :] <= np.arange(N_LINKS)[:, None], dtype)


def point_jacobian(frames: Frames, moves, point):
    """(3, n) linear Jacobian of a world point carried by a link; moves: (n,) 0/1 mask."""
    return jnp.cross(frames.axis, point[None, :] - frames.anchor).T * moves[None, :]


class Kinematics(NamedTuple):
    """Link-level kinematics at (q, qdot): everything the outputs, dynamics and FRI need."""

    rot: jax.Array  # (L, 3, 3) link orientations
    com: jax.Array  # (L, 3) link COM positions
    com_jac: jax.Array  # (L, 3, n) link COM linear Jacobians
    com_bias: jax.Array  # (L, 3) (d/dt com_jac) qdot: COM acceleration at qddot = 0
    ang_jac: jax.Array  # (L, 3, n) link angular Jacobians
    ang_bias: jax.Array  # (L, 3) (d/dt ang_jac) qdot
    pelvis: jax.Array  # (3,) pelvis point (midway between the hips)
    pelvis_jac: jax.Array  # (3, n)
    pelvis_bias: jax.Array  # (3,)
    swing_ankle: jax.Array  # (3,) swing foot origin
    swing_jac: jax.Array  # (3, n)
    swing_bias: jax.Array  # (3,)
    qdot: jax.Array  # (n,)


def _positions_and_jacobians(chain: Chain, q):
    f = forward(chain, q)
    moves = _ancestry(q.dtype)  # (L, n)
    com = link_coms(chain, f)
    com_jac = jax.vmap(lambda mv, p: point_jacobian(f, mv, p))(moves, com)  # (L, 3, n)
    ang_jac = f.axis.T[None, :, :] * moves[:, None, :]  # (L, 3, n)
    torso, swing = LINKS.index("torso"), LINKS.index("swing_foot")
    pelvis = f.pos[torso] + matmul(f.rot[torso], chain.pelvis)
    pelvis_jac = point_jacobian(f, moves[torso], pelvis)
    swing_jac = point_jacobian(f, moves[swing], f.pos[swing])
    return (f.rot, com, pelvis, f.pos[swing]), (com_jac, ang_jac, pelvis_jac, swing_jac)


def kinematics(chain: Chain, q, qdot) -> Kinematics:
    """Positions, Jacobians and velocity-product accelerations (Psi_const) of the chain."""

    def velocities(q_):  # J(q_) qdot for every Jacobian
        _, jacs = _positions_and_jacobians(chain, q_)
        return jax.tree.map(lambda J: matmul(J, qdot), jacs)

    (rot, com, pelvis, swing), jacs = _positions_and_jacobians(chain, q)
    _, biases = jax.jvp(velocities, (q,), (qdot,))
    com_jac, ang_jac, pelvis_jac, swing_jac = jacs
    com_bias, ang_bias, pelvis_bias, swing_bias = biases
    return Kinematics(rot, com, com_jac, com_bias, ang_jac, ang_bias,
                      pelvis, pelvis_jac, pelvis_bias, swing, swing_jac, swing_bias, qdot)
