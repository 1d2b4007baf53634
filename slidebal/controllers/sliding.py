"""The sliding controller (paper section II.B-D), one control step, pure JAX.

    yddot_des = Kp (y_set - y) + Kd (ydot_set - ydot)            PD law in the linearized outputs
    qddot     = argmin of the QP (eq. 15-16)                       optimal control with constraints
    tau       = H qddot + C qdot + g                               inverse dynamics (eq. 1)
    tau_plant = tau + alpha (- D qtilde_dot - k sat(s / phi))      sliding term (eq. 17-18)
    s         = qtilde_dot + lambda qtilde,  qtilde = q - q_nom    (eq. 19-20)

q_nom integrates qddot_des. The paper writes one symbol, lambda, for both the damping of
qtilde_dot in eq. 18 [N m s/rad] and the sliding-surface slope of eq. 20 [1/s]; they have different
units, so here they are two parameters, `damping` and `slope`. phi -> 0 is the paper's sgn(s); a
boundary layer phi > 0 avoids chattering. alpha in [0, 1] scales the correction back where it would
break the QP's constraints (the FRI in the polygon, torque and joint limits): the paper applies
it raw, which here rolled the stance foot within 0.1 s in the forward and combined cases.

The step is split around the QP solve (`prepare` -> solve -> `finish`) so the jax backend can use
the batched JAX solver and the cpu backend Clarabel, with the same arithmetic around them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from slidebal.controllers import qp_problem
from slidebal.controllers.qp_problem import Limits, Problem, Weights
from slidebal.dynamics import Dynamics
from slidebal.kinematics import Kinematics
from slidebal.outputs import Outputs
from slidebal.qp import unrolled
from slidebal.qp.types import QP


class SlidingGains(NamedTuple):
    """Per-instance parameters (all traced)."""

    kp: jax.Array  # (12,) [1/s^2]
    kd: jax.Array  # (12,) [1/s]
    weights: Weights
    limits: Limits
    on: jax.Array  # () 1.0: sliding term on, 0.0: nominal feedback linearization only
    k: jax.Array  # (n,) [N m] switching gain of eq. 18
    slope: jax.Array  # (n,) [1/s] lambda of eq. 20
    damping: jax.Array  # (n,) [N m s/rad] lambda of eq. 18
    phi: jax.Array  # () [rad/s] boundary layer width


class SlidingState(NamedTuple):
    q_nom: jax.Array  # (n,) [rad] nominal joint angles (integrated qddot_des)
    qdot_nom: jax.Array  # (n,) [rad/s]


def initial_state(q0) -> SlidingState:
    return SlidingState(q_nom=q0, qdot_nom=jnp.zeros_like(q0))


def pd(out: Outputs, y_set, kp, kd):
    """(12,) desired output accelerations; setpoint velocities are zero (paper section III)."""
    return kp * (y_set - out.y) - kd * out.ydot


def prepare(kin: Kinematics, dyn: Dynamics, out: Outputs, mass, q, y_set, g: SlidingGains):
    """The step's Problem and its condensed QP (over qddot)."""
    pr = Problem(kin=kin, dyn=dyn, out=out, mass=mass, q=q, yddot_des=pd(out, y_set, g.kp, g.kd))
    return pr, qp_problem.condensed(pr, g.limits, g.weights)


class Command(NamedTuple):
    tau_plant: jax.Array  # (n,) [N m] what the plant gets (clipped to the torque limits)
    tau: jax.Array  # (n,) [N m] inverse-dynamics torque
    ycont: jax.Array  # (12,) the controller's output accelerations (eq. 15)
    slack: jax.Array  # (12,) yddot_des - ycont


def finish(pr: Problem, qp: QP, qddot, state: SlidingState, q, qdot, g: SlidingGains, dt) -> tuple[Command, SlidingState]:
    """Torques for the plant from the QP's solution qddot (n,); qp is the step's condensed QP (its
    constraints bound the sliding correction)."""
    tau = unrolled.matmul(pr.dyn.H, qddot) + pr.dyn.bias
    q_err, qdot_err = q - state.q_nom, qdot - state.qdot_nom
    s = qdot_err + g.slope * q_err
    sat = jnp.clip(s / jnp.maximum(g.phi, 1e-9), -1.0, 1.0)
    tau_fb = g.on * (-g.damping * qdot_err - g.k * sat)
    # The correction adds H^-1 tau_fb to the model's accelerations; scale it back (alpha <= 1) where
    # it would push the model's FRI out of the polygon or a torque past its limit, so the QP's
    # constraints hold for what the plant gets. (Applied raw, it rolled the foot within 0.1 s.)
    tau_fb = tau_fb * qp_problem.feasible_fraction(qp.G, qp.h, qp.lb, qp.ub, qddot, unrolled.solve_spd(pr.dyn.H, tau_fb))
    qdot_nom = state.qdot_nom + dt * qddot
    next_state = SlidingState(q_nom=state.q_nom + dt * qdot_nom, qdot_nom=qdot_nom)
    ycont = unrolled.matmul(pr.out.Psi, qddot) + pr.out.Psi_const
    tau_plant = jnp.clip(tau + tau_fb, -g.limits.torque, g.limits.torque)
    return Command(tau_plant, tau, ycont, pr.yddot_des - ycont), next_state
