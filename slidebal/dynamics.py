"""Inverse dynamics of the controller model (paper eq. 1): H(q) qddot + C(q, qdot) qdot + g(q) = tau.

Built from the link-level kinematics by the principle of virtual work, link by link:

    H    = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i Jw_i
    C qdot + g = sum_i Jv_i^T m_i (Jv_dot_i qdot - g_vec) + Jw_i^T (I_i Jw_dot_i qdot + w_i x I_i w_i)

with I_i the link inertia about its COM in world axes and g_vec = (0, 0, -9.81) m/s^2. This equals
MuJoCo's mj_fullM and mj_rne (checked in the tests) and uses the controller's (possibly scaled)
masses and inertias.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from slidebal.kinematics import Kinematics
from slidebal.qp.unrolled import einsum

GRAVITY = 9.81  # [m/s^2], the models' default


class Dynamics(NamedTuple):
    H: jax.Array  # (n, n) joint-space inertia
    bias: jax.Array  # (n,) C(q, qdot) qdot + g(q) [N m]
    gravity: jax.Array  # (n,) g(q) [N m], the static load
    inertia: jax.Array  # (L, 3, 3) link inertias about their COMs, world axes


def world_inertia(kin: Kinematics, inertia_local):
    return einsum("lij,ljk,lmk->lim", kin.rot, inertia_local, kin.rot)


def gravity_torque(kin: Kinematics, mass):
    """(n,) joint torques that hold the chain still against gravity: sum_i Jv_i^T m_i g ez."""
    return GRAVITY * einsum("l,ln->n", mass, kin.com_jac[:, 2, :])


def dynamics(kin: Kinematics, mass, inertia_local) -> Dynamics:
    """mass: (L,) [kg]; inertia_local: (L, 3, 3) about the link COMs in link axes."""
    inertia = world_inertia(kin, inertia_local)
    omega = einsum("lin,n->li", kin.ang_jac, kin.qdot)
    H = (einsum("l,lin,lim->nm", mass, kin.com_jac, kin.com_jac)
         + einsum("lin,lij,ljm->nm", kin.ang_jac, inertia, kin.ang_jac))
    spin = einsum("lij,lj->li", inertia, kin.ang_bias) + jnp.cross(omega, einsum("lij,lj->li", inertia, omega))
    gravity = gravity_torque(kin, mass)
    bias = (einsum("l,lin,li->n", mass, kin.com_jac, kin.com_bias)
            + einsum("lin,li->n", kin.ang_jac, spin) + gravity)
    return Dynamics(H, bias, gravity, inertia)
