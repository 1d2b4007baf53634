"""The 12 controlled outputs y = h(q) and their acceleration map yddot = Psi qddot + Psi_const.

Paper eq. 3-14. The outputs (paper section II.B, in this order):

    COM x, COM y, body z, body roll, body pitch, body yaw,
    swing foot x, y, z, swing foot roll, pitch, yaw

"Body" is the torso (HAT); body z is the pelvis point between the hips; the swing foot point is
the swing ankle. COM rows are eq. 14 (mass-weighted link COM accelerations); orientation rows
convert the link angular acceleration (eq. 8) into roll-pitch-yaw second derivatives with eq. 12.
Works on `Kinematics` from either backend (JAX forward kinematics or MuJoCo's C API).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from slidebal import euler
from slidebal.kinematics import Kinematics
from slidebal.model import LINKS
from slidebal.qp.unrolled import einsum, matmul

NAMES = ("com_x", "com_y", "body_z", "body_roll", "body_pitch", "body_yaw",
         "swing_x", "swing_y", "swing_z", "swing_roll", "swing_pitch", "swing_yaw")
COM_X, COM_Y = 0, 1
TORSO, SWING_FOOT = LINKS.index("torso"), LINKS.index("swing_foot")


class Outputs(NamedTuple):
    y: jax.Array  # (12,) [m | rad]
    ydot: jax.Array  # (12,)
    Psi: jax.Array  # (12, n) eq. 9
    Psi_const: jax.Array  # (12,) eq. 10: yddot at qddot = 0


def _orientation_rows(kin: Kinematics, link: int):
    """Euler angles, rates and their acceleration map for one link (eq. 11-13)."""
    e = euler.angles(kin.rot[link])
    omega = matmul(kin.ang_jac[link], kin.qdot)
    M, m = euler.accel_map(e, omega)
    return e, matmul(M, omega), matmul(M, kin.ang_jac[link]), matmul(M, kin.ang_bias[link]) + m


def outputs(kin: Kinematics, mass) -> Outputs:
    """mass: (L,) link masses [kg]."""
    w = mass / jnp.sum(mass)
    com = matmul(w, kin.com)  # (3,) eq. 14
    com_jac = einsum("l,lij->ij", w, kin.com_jac)
    com_bias = matmul(w, kin.com_bias)
    body = _orientation_rows(kin, TORSO)
    foot = _orientation_rows(kin, SWING_FOOT)
    y = jnp.concatenate([com[:2], kin.pelvis[2:], body[0], kin.swing_ankle, foot[0]])
    Psi = jnp.concatenate([com_jac[:2], kin.pelvis_jac[2:], body[2], kin.swing_jac, foot[2]])
    Psi_const = jnp.concatenate([com_bias[:2], kin.pelvis_bias[2:], body[3], kin.swing_bias, foot[3]])
    ydot = matmul(Psi, kin.qdot)
    return Outputs(y, ydot, Psi, Psi_const)


def whole_com(kin: Kinematics, mass):
    """(3,) whole-body COM [m]."""
    return matmul(mass / jnp.sum(mass), kin.com)
