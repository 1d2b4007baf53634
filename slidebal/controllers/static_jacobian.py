"""The static-Jacobian (virtual model) baseline (paper section II.E, DESIGN.md section 6).

Same outputs and setpoints as the sliding controller. Each output gets a virtual spring-damper,
F = Kp (y_set - y) - Kd ydot (forces [N] on the COM, pelvis and swing ankle; torques [N m] on the
torso and swing foot in roll-pitch-yaw coordinates), mapped to joint torques by the transposed
output Jacobian, plus the static gravity load:

    tau = Psi^T F + g(q)

a rigid-body, static calculation: no inertia, no velocity terms. The stance ankle torques are then
clipped so that the static centre of pressure, at (-tau_pitch, tau_roll) / (M g) from the ankle,
stays in the support polygon, and every torque to its limit.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from slidebal.dynamics import GRAVITY, Dynamics
from slidebal.outputs import Outputs
from slidebal.qp.unrolled import matmul

STANCE_ANKLE_ROLL, STANCE_ANKLE_PITCH = 0, 1  # joint indices (slidebal.params.JOINTS)


class StaticGains(NamedTuple):
    kp: jax.Array  # (12,) [N/m | N m/rad] virtual stiffness per output
    kd: jax.Array  # (12,) [N s/m | N m s/rad] virtual damping per output


def torques(out: Outputs, dyn: Dynamics, mass, y_set, g: StaticGains, polygon, torque_limit):
    """(n,) [N m] joint torques. polygon: (4,) x_min, x_max, y_min, y_max [m] around the ankle."""
    force = g.kp * (y_set - out.y) - g.kd * out.ydot
    tau = matmul(out.Psi.T, force) + dyn.gravity
    weight = jnp.sum(mass) * GRAVITY
    roll = jnp.clip(tau[STANCE_ANKLE_ROLL], polygon[2] * weight, polygon[3] * weight)
    pitch = jnp.clip(tau[STANCE_ANKLE_PITCH], -polygon[1] * weight, -polygon[0] * weight)
    tau = tau.at[STANCE_ANKLE_ROLL].set(roll).at[STANCE_ANKLE_PITCH].set(pitch)
    return jnp.clip(tau, -torque_limit, torque_limit)
