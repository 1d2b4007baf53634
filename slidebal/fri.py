"""The foot rotation indicator (paper eq. 16) and the stance foot's support polygon.

FRI_x = (sum_i m_i x_i (zdd_i + g) - sum_i m_i z_i xdd_i - sum_i Hdot_y,i + m_f x_f g) / F_z
FRI_y = (sum_i m_i y_i (zdd_i + g) - sum_i m_i z_i ydd_i + sum_i Hdot_x,i + m_f y_f g) / F_z
F_z   =  sum_i m_i (zdd_i + g) + m_f g

The sums run over the links above the stance foot (eq. 16's i = 2..7), positions measured from
the floor. Two choices, both to make the FRI the point where the ground reaction force acts:
- the stance foot's own weight acts at its COM (the m_f terms; the paper leaves it out), because
  the foot is static by assumption and the floor carries its weight too;
- Hdot_i = I_i wdot_i + w_i x I_i w_i, the exact rate of angular momentum about the link COM
  (the paper keeps I_i wdot_i only; the gyroscopic term is known at a state, so the FRI stays
  affine in qddot).

With link accelerations affine in qddot, F_z * FRI and F_z are affine in qddot: the QP's FRI
constraint x_min F_z <= F_z FRI_x <= x_max F_z is linear, valid while F_z > 0 (the foot cannot pull
on the floor), which the QP also enforces.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from slidebal.dynamics import GRAVITY
from slidebal.kinematics import Kinematics
from slidebal.qp.unrolled import einsum, matmul


class Affine(NamedTuple):
    """[F_z FRI_x, F_z FRI_y, F_z] = rows @ qddot + const."""

    rows: jax.Array  # (3, n) [N m / (rad/s^2)], [N / (rad/s^2)]
    const: jax.Array  # (3,) [N m], [N]


def _angular_momentum_rate(kin: Kinematics, inertia):
    """Hdot_i = I_i wdot_i + w_i x I_i w_i of the links above the stance foot, affine in qddot:
    rows (L-1, 3, n), const (L-1, 3) [N m]."""
    I = inertia[1:]
    omega = einsum("lin,n->li", kin.ang_jac[1:], kin.qdot)
    rows = einsum("lij,ljn->lin", I, kin.ang_jac[1:])
    const = einsum("lij,lj->li", I, kin.ang_bias[1:]) + jnp.cross(omega, einsum("lij,lj->li", I, omega))
    return rows, const


def affine(kin: Kinematics, mass, inertia) -> Affine:
    """mass: (L,) [kg]; inertia: (L, 3, 3) about link COMs, world axes. Link 0 is the stance foot."""
    m, p = mass[1:], kin.com[1:]  # (L-1,), (L-1, 3) links above the stance foot
    acc_jac, acc0 = kin.com_jac[1:], kin.com_bias[1:]  # (L-1, 3, n), (L-1, 3)
    hdot_jac, hdot0 = _angular_momentum_rate(kin, inertia)
    foot_weight = mass[0] * GRAVITY

    def moment_rows(k, sign):  # horizontal axis k (0 = x, 1 = y); sign of the Hdot term
        other = 1 - k  # Hdot_y enters FRI_x, Hdot_x enters FRI_y
        rows = (einsum("l,l,ln->n", m, p[:, k], acc_jac[:, 2])
                - einsum("l,l,ln->n", m, p[:, 2], acc_jac[:, k])
                + sign * hdot_jac[:, other].sum(0))
        const = (jnp.sum(m * p[:, k] * (acc0[:, 2] + GRAVITY)) - jnp.sum(m * p[:, 2] * acc0[:, k])
                 + sign * hdot0[:, other].sum() + foot_weight * kin.com[0, k])
        return rows, const

    nx, nx0 = moment_rows(0, -1.0)
    ny, ny0 = moment_rows(1, +1.0)
    fz = einsum("l,ln->n", m, acc_jac[:, 2])
    fz0 = jnp.sum(m * (acc0[:, 2] + GRAVITY)) + foot_weight
    return Affine(jnp.stack([nx, ny, fz]), jnp.stack([nx0, ny0, fz0]))


def yaw_moment(kin: Kinematics, mass, inertia):
    """The floor's vertical moment on a static stance foot about the vertical through the foot's COM.

    M_z = sum_i m_i ((x_i - x_f) ydd_i - (y_i - y_f) xdd_i) + Hdot_z,i over the links above the foot
    (gravity is vertical and has no vertical moment). Affine in qddot: rows (n,) [N m / (rad/s^2)],
    const () [N m]. mass, inertia as in `affine`.
    """
    m, r = mass[1:], kin.com[1:, :2] - kin.com[0, :2]  # (L-1,), (L-1, 2) [m] from the foot's COM
    acc_jac, acc0 = kin.com_jac[1:, :2], kin.com_bias[1:, :2]  # (L-1, 2, n), (L-1, 2)
    hdot_jac, hdot0 = _angular_momentum_rate(kin, inertia)
    lever = jnp.stack([-r[:, 1], r[:, 0]], -1)  # (L-1, 2): M_z = sum m lever . a_xy
    rows = einsum("l,lk,lkn->n", m, lever, acc_jac) + hdot_jac[:, 2].sum(0)
    const = einsum("l,lk,lk->", m, lever, acc0) + hdot0[:, 2].sum()
    return rows, const


def point(aff: Affine, qddot):
    """(2,) [m] the FRI at joint accelerations qddot; and F_z [N]."""
    v = matmul(aff.rows, qddot) + aff.const
    return v[:2] / v[2], v[2]


def margin(xy, polygon):
    """Signed distance [m] of a point inside the axis-aligned polygon (x0, x1, y0, y1): > 0 inside."""
    x0, x1, y0, y1 = polygon
    return jnp.min(jnp.stack([xy[0] - x0, x1 - xy[0], xy[1] - y0, y1 - xy[1]]))


def cop_from_wrench(force, torque, origin):
    """(2,) [m] centre of pressure on the floor z = 0 of a contact wrench.

    force: (3,) [N] net contact force; torque: (3,) [N m] its moment about `origin` (3,) [m].
    """
    return jnp.stack([
        origin[0] - (torque[1] + origin[2] * force[0]) / force[2],
        origin[1] + (torque[0] - origin[2] * force[1]) / force[2],
    ])
