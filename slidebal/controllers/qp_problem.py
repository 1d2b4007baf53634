"""The sliding controller's QP (paper eq. 15-16), in its full and its condensed form.

Full form (paper section II.C), variables in this order:

    slack (12) | ycont (12) | qddot (n) | link COM accelerations (6 x 3) | link wdot (6 x 3) | tau (n)

equalities: slack + ycont = yddot_des (eq. 15); ycont = Psi qddot + Psi_const (eq. 8, 12); link
COM and angular accelerations = J qddot + Jdot qdot (eq. 8); tau = H qddot + C qdot + g (eq. 1).
Inequalities: torque bounds on tau, joint-angle limits as bounds on qddot, the FRI inside the
(shrunk) support polygon and F_z >= fz_min (eq. 16), and beyond the paper: friction on the stance
foot (the horizontal force inside the pyramid inscribed in the friction cone and the vertical
moment |M_z| <= mu r F_z, so that the welded-foot model's foot neither slides nor turns), the swing
sole above the floor (each corner's height predicted over the look-ahead stays above a clearance,
so that the QP cannot lower the swing foot onto the floor to use the leg as a counterweight), and
the legs apart (each swing/stance capsule pair's gap predicted over the look-ahead stays above a
clearance). Each family beyond the paper can be switched off (always-true rows, same shapes).
Cost: 1/2 sum w_s slack^2 + 1/2 sum w_tau tau^2 + 1/2 eps |qddot|^2.

(The paper lists only wdot_x, wdot_y; with world-frame link inertias that are not diagonal the
FRI needs all three components, so all three are variables here.)

Every variable other than qddot is an affine function of qddot, so the condensed form has qddot
alone: n variables, 2n torque rows + 5 FRI rows + 6 friction rows + 4 swing-sole rows + 9 leg rows
and n two-sided bounds. The controller solves the condensed form; a test shows with Clarabel that both give the same qddot
and torques.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from slidebal import fri, legs
from slidebal.dynamics import Dynamics
from slidebal.kinematics import Kinematics
from slidebal.model import LINKS
from slidebal.outputs import NAMES, Outputs
from slidebal.qp.types import QP
from slidebal.qp.unrolled import einsum, matmul

SWING_FOOT = LINKS.index("swing_foot")
SWING_Z = NAMES.index("swing_z")  # the swing ankle's height among the outputs


class Limits(NamedTuple):
    """Hard constraints of the QP."""

    torque: jax.Array  # (n,) [N m] symmetric torque bounds
    q_min: jax.Array  # (n,) [rad]
    q_max: jax.Array  # (n,) [rad]
    polygon: jax.Array  # (4,) [m] x_min, x_max, y_min, y_max of the FRI region (already shrunk)
    horizon: jax.Array  # () [s] joint limits are kept over this look-ahead
    fz_min: jax.Array  # () [N] least vertical ground force
    friction: jax.Array  # () friction coefficient mu of the foot's rows; <= 0 switches them off
    grip_radius: jax.Array  # () [m] r of |M_z| <= mu r F_z, the foot's torsional friction arm
    swing_spheres: jax.Array  # (4, 3) [m] the swing foot's corner contact sphere centres, foot frame
    swing_floor: jax.Array  # () [m] least height of those centres over the look-ahead; -inf: no such rows
    leg_ends: jax.Array  # (6, 2, 3) [m] the leg capsules' ends in their links' COM frames (legs.capsules)
    leg_radius: jax.Array  # (6,) [m]
    leg_gap: jax.Array  # () [m] least gap of each swing/stance capsule pair over the look-ahead; -inf: no such rows


class Weights(NamedTuple):
    slack: jax.Array  # (12,) cost of each output's acceleration slack
    torque: jax.Array  # (n,) cost of each joint torque
    regularization: jax.Array  # () cost of |qddot|^2, keeps the condensed P positive definite


class Problem(NamedTuple):
    """What both forms are built from: one control step's quantities."""

    kin: Kinematics
    dyn: Dynamics
    out: Outputs
    mass: jax.Array  # (L,) controller model link masses
    q: jax.Array  # (n,) joint angles
    yddot_des: jax.Array  # (12,) PD law output


def _joint_bounds(pr: Problem, lim: Limits):
    """qddot bounds keeping q + qdot T + qddot T^2 / 2 inside [q_min, q_max] (T = horizon)."""
    T = lim.horizon
    reach = pr.q + pr.kin.qdot * T
    return 2.0 * (lim.q_min - reach) / T**2, 2.0 * (lim.q_max - reach) / T**2


def _fri_rows(aff_rows, aff_const, lim: Limits):
    """Rows (k, m) and rhs (k,) of  rows @ v <= rhs  for the FRI, F_z and friction constraints.

    aff_rows @ v + aff_const = [F_z FRI_x, F_z FRI_y, F_z] (and, if friction is on, [F_x, F_y]).
    """
    x0, x1, y0, y1 = lim.polygon[0], lim.polygon[1], lim.polygon[2], lim.polygon[3]
    nx, ny, fz = aff_rows[0], aff_rows[1], aff_rows[2]
    cx, cy, cz = aff_const[0], aff_const[1], aff_const[2]
    rows = jnp.stack([nx - x1 * fz, x0 * fz - nx, ny - y1 * fz, y0 * fz - ny, -fz])
    rhs = jnp.stack([x1 * cz - cx, cx - x0 * cz, y1 * cz - cy, cy - y0 * cz, cz - lim.fz_min])
    return rows, rhs


def _friction_rows(w_rows, w_const, fz_rows, fz_const, lim: Limits):
    """|F_x|, |F_y| <= mu F_z / sqrt(2) (the pyramid inside the friction cone |F_xy| <= mu F_z) and
    |M_z| <= mu r F_z as 6 rows, from [F_x, F_y, M_z] = w_rows @ v +
    w_const (3, m), (3,); mu <= 0 gives always-true rows (kept for a fixed shape)."""
    mu = lim.friction
    cap = jnp.stack([mu / jnp.sqrt(2.0), mu / jnp.sqrt(2.0), mu * lim.grip_radius])  # (3,) [-, -, m] bound of each / F_z
    rows = jnp.concatenate([w_rows - cap[:, None] * fz_rows, -w_rows - cap[:, None] * fz_rows])
    rhs = jnp.concatenate([cap * fz_const - w_const, cap * fz_const + w_const])
    return jnp.where(mu > 0, rows, 0.0), jnp.where(mu > 0, rhs, 1.0)


def _swing_floor_rows(ankle_rows, ankle_const, wdot_rows, wdot_const, pr: Problem, lim: Limits):
    """Rows (4, m) and rhs (4,) of  rows @ v <= rhs  keeping each swing contact sphere's centre above
    lim.swing_floor over the look-ahead T: z + zdot T + zddot T^2 / 2 >= floor (as _joint_bounds).

    ankle_rows @ v + ankle_const = the swing ankle's z acceleration ((m,), ()), wdot_rows @ v +
    wdot_const = the swing foot's angular acceleration about x and y ((2, m), (2,)); a centre at
    offset d from the ankle accelerates by  ankle + (wdot x d)_z + (omega x (omega x d))_z."""
    kin = pr.kin
    d = matmul(lim.swing_spheres, kin.rot[SWING_FOOT].T)  # (4, 3) [m] ankle -> centre, world axes
    omega = matmul(kin.ang_jac[SWING_FOOT], kin.qdot)  # (3,) [rad/s]
    z = kin.swing_ankle[2] + d[:, 2]  # (4,) [m]
    zdot = matmul(kin.swing_jac[2], kin.qdot) + jnp.cross(omega, d)[:, 2]  # (4,) [m/s]
    rows = ankle_rows[None, :] + d[:, 1:2] * wdot_rows[0][None, :] - d[:, 0:1] * wdot_rows[1][None, :]
    const = ankle_const + d[:, 1] * wdot_const[0] - d[:, 0] * wdot_const[1] + jnp.cross(omega, jnp.cross(omega, d))[:, 2]
    T = lim.horizon
    on = jnp.isfinite(lim.swing_floor)
    rhs = const + 2.0 * (z + zdot * T - jnp.where(on, lim.swing_floor, 0.0)) / T**2
    return jnp.where(on, -rows, 0.0), jnp.where(on, rhs, 1.0)


def _leg_rows(pr: Problem, lim: Limits):
    """Rows (9, n) and rhs (9,) of  rows @ qddot <= rhs  keeping each swing/stance capsule pair's gap
    d above lim.leg_gap over the look-ahead T: d + ddot T + dddot T^2 / 2 >= gap (as _joint_bounds;
    the 2 / T of ddot is the rows' damping). At the pair's closest points a (stance link) and b
    (swing link), with n the unit vector from a to b, ddot = n . (v_b - v_a) and dddot = n . (acc_b -
    acc_a), the turn of n and the slide of the closest points left out (as in the collision-avoidance
    limits of QP inverse kinematics). A point at r from its link's COM moves at com_jac qdot +
    omega x r, so n . v = (n^T com_jac + (r x n)^T ang_jac) qdot."""
    kin = pr.kin
    links = jnp.asarray(legs.CAPSULE_LINKS)
    ends = kin.com[links][:, None, :] + einsum("kij,kej->kei", kin.rot[links], lim.leg_ends)  # (6, 2, 3) world
    omega = einsum("kin,n->ki", kin.ang_jac[links], kin.qdot)  # (6, 3)

    def side(k, point, n):  # n . J, n . v, n . bias of a point on capsule k's link
        r = point - kin.com[links[k]]
        row = matmul(n, kin.com_jac[links[k]]) + matmul(jnp.cross(r, n), kin.ang_jac[links[k]])
        bias = kin.com_bias[links[k]] + jnp.cross(kin.ang_bias[links[k]], r) + jnp.cross(omega[k], jnp.cross(omega[k], r))
        return row, jnp.sum(row * kin.qdot), jnp.sum(n * bias)

    def pair(i, j):
        a, b = legs.closest_points(ends[i, 0], ends[i, 1], ends[j, 0], ends[j, 1])
        span = jnp.linalg.norm(b - a)
        n = (b - a) / jnp.maximum(span, 1e-9)
        (ra, va, ca), (rb, vb, cb) = side(i, a, n), side(j, b, n)
        d = span - lim.leg_radius[i] - lim.leg_radius[j]
        return rb - ra, vb - va, cb - ca, d

    rows, ddot, const, d = (jnp.stack(x) for x in zip(*(pair(i, j) for i, j in legs.LEG_PAIRS)))
    T = lim.horizon
    on = jnp.isfinite(lim.leg_gap)
    rhs = const + 2.0 * (d + ddot * T - jnp.where(on, lim.leg_gap, 0.0)) / T**2
    return jnp.where(on, -rows, 0.0), jnp.where(on, rhs, 1.0)


def _horizontal_force(pr: Problem):
    """[F_x, F_y] of the floor on the stance foot, affine in qddot: sum_i m_i a_i (static foot)."""
    rows = einsum("l,lkn->kn", pr.mass[1:], pr.kin.com_jac[1:, :2])
    const = einsum("l,lk->k", pr.mass[1:], pr.kin.com_bias[1:, :2])
    return rows, const


def condensed(pr: Problem, lim: Limits, w: Weights) -> QP:
    """The QP over qddot alone: n variables, 2n + 24 rows, n two-sided bounds."""
    n = pr.q.shape[0]
    Psi, H = pr.out.Psi, pr.dyn.H
    r = pr.yddot_des - pr.out.Psi_const  # slack = r - Psi qddot
    P = (matmul(Psi.T, w.slack[:, None] * Psi) + matmul(H.T, w.torque[:, None] * H)
         + w.regularization * jnp.eye(n, dtype=H.dtype))
    q = -matmul(Psi.T, w.slack * r) + matmul(H.T, w.torque * pr.dyn.bias)
    aff = fri.affine(pr.kin, pr.mass, pr.dyn.inertia)
    fri_rows, fri_rhs = _fri_rows(aff.rows, aff.const, lim)
    f_rows, f_const = _horizontal_force(pr)
    mz_rows, mz_const = fri.yaw_moment(pr.kin, pr.mass, pr.dyn.inertia)
    fr_rows, fr_rhs = _friction_rows(jnp.concatenate([f_rows, mz_rows[None]]), jnp.append(f_const, mz_const),
                                     aff.rows[2], aff.const[2], lim)
    sw_rows, sw_rhs = _swing_floor_rows(pr.kin.swing_jac[2], pr.kin.swing_bias[2], pr.kin.ang_jac[SWING_FOOT, :2],
                                        pr.kin.ang_bias[SWING_FOOT, :2], pr, lim)
    leg_rows, leg_rhs = _leg_rows(pr, lim)
    G = jnp.concatenate([H, -H, fri_rows, fr_rows, sw_rows, leg_rows])
    h = jnp.concatenate([lim.torque - pr.dyn.bias, lim.torque + pr.dyn.bias, fri_rhs, fr_rhs, sw_rhs, leg_rhs])
    lb, ub = _joint_bounds(pr, lim)
    return QP(P=0.5 * (P + P.T), q=q, G=G, h=h, lb=lb, ub=ub)


def feasible_fraction(G, h, lb, ub, x, dx):
    """() the largest alpha in [0, 1] with x + alpha dx inside G v <= h, lb <= v <= ub, given x
    inside (where x is outside a row already, no step along dx that worsens it)."""
    def ratio(room, rate):  # per row: how far along dx before the row binds
        return jnp.where(rate > 0, jnp.maximum(room, 0.0) / jnp.where(rate > 0, rate, 1.0), jnp.inf)

    alphas = jnp.concatenate([ratio(h - matmul(G, x), matmul(G, dx)), ratio(ub - x, dx), ratio(x - lb, -dx)])
    return jnp.clip(jnp.min(alphas), 0.0, 1.0)


class FullLayout(NamedTuple):
    """Column slices of the full QP's variables."""

    slack: slice
    ycont: slice
    qddot: slice
    acc: slice  # 6 links x 3, row-major
    wdot: slice  # 6 links x 3
    tau: slice


def full_layout(n: int, n_out: int = 12, n_links: int = 6) -> FullLayout:
    sizes = (n_out, n_out, n, 3 * n_links, 3 * n_links, n)
    edges = [0]
    for s in sizes:
        edges.append(edges[-1] + s)
    return FullLayout(*(slice(a, b) for a, b in zip(edges[:-1], edges[1:])))


def full(pr: Problem, lim: Limits, w: Weights) -> QP:
    """The paper's QP with every variable of section II.C (for the reference test)."""
    n, n_out, n_links = pr.q.shape[0], pr.out.y.shape[0], pr.mass.shape[0] - 1
    L = full_layout(n, n_out, n_links)
    nv = L.tau.stop
    dtype = pr.dyn.H.dtype
    eye = lambda k: jnp.eye(k, dtype=dtype)  # noqa: E731

    def block(rows, **cols):  # one equality block: sum_k cols[k] @ x[layout.k] = rhs
        A = jnp.zeros((rows, nv), dtype)
        for name, mat in cols.items():
            A = A.at[:, getattr(L, name)].set(mat)
        return A

    acc_jac = pr.kin.com_jac[1:].reshape(-1, n)  # (18, n)
    w_jac = pr.kin.ang_jac[1:].reshape(-1, n)
    A = jnp.concatenate([
        block(n_out, slack=eye(n_out), ycont=eye(n_out)),  # eq. 15
        block(n_out, ycont=eye(n_out), qddot=-pr.out.Psi),  # eq. 8, 12
        block(3 * n_links, acc=eye(3 * n_links), qddot=-acc_jac),  # link COM accelerations
        block(3 * n_links, wdot=eye(3 * n_links), qddot=-w_jac),  # link angular accelerations
        block(n, tau=eye(n), qddot=-pr.dyn.H),  # eq. 1
    ])
    b = jnp.concatenate([pr.yddot_des, pr.out.Psi_const, pr.kin.com_bias[1:].reshape(-1),
                         pr.kin.ang_bias[1:].reshape(-1), pr.dyn.bias])
    # FRI (eq. 16) in the link accelerations: the same affine map, written in acc and wdot.
    fri_rows_acc, fri_const = _fri_in_link_accelerations(pr)
    rows, rhs = _fri_rows(fri_rows_acc[:3], fri_const[:3], lim)
    f_rows = jnp.zeros((2, nv), dtype).at[:, L.acc].set(
        jnp.kron(pr.mass[1:][None, :], jnp.eye(3, dtype=dtype)[:2]))
    fr_rows, fr_rhs = _friction_rows(jnp.concatenate([f_rows, fri_rows_acc[3:]]),
                                     jnp.append(jnp.zeros(2, dtype), fri_const[3]), fri_rows_acc[2], fri_const[2], lim)
    # Swing sole above the floor, in ycont's swing z and the swing foot's wdot (the last link's).
    select = lambda cols: jnp.eye(nv, dtype=dtype)[cols]  # noqa: E731  rows picking variables
    swing_wdot = L.wdot.start + 3 * (SWING_FOOT - 1) + jnp.arange(2)  # the links after the stance foot
    sw_rows, sw_rhs = _swing_floor_rows(select(L.ycont.start + SWING_Z), jnp.zeros((), dtype), select(swing_wdot),
                                        jnp.zeros(2, dtype), pr, lim)
    leg_rows, leg_rhs = _leg_rows(pr, lim)
    G = jnp.concatenate([rows, fr_rows, sw_rows, jnp.zeros((leg_rows.shape[0], nv), dtype).at[:, L.qddot].set(leg_rows)])
    P = jnp.zeros(nv, dtype).at[L.slack].set(w.slack).at[L.tau].set(w.torque).at[L.qddot].set(w.regularization)
    big = jnp.full(nv, jnp.inf, dtype)
    qlo, qhi = _joint_bounds(pr, lim)
    lb = (-big).at[L.qddot].set(qlo).at[L.tau].set(-lim.torque)
    ub = big.at[L.qddot].set(qhi).at[L.tau].set(lim.torque)
    h = jnp.concatenate([rhs, fr_rhs, sw_rhs, leg_rhs])
    return QP(P=jnp.diag(P), q=jnp.zeros(nv, dtype), G=G, h=h, A=A, b=b, lb=lb, ub=ub)


def _fri_in_link_accelerations(pr: Problem):
    """[F_z FRI_x, F_z FRI_y, F_z, M_z] = rows @ x + const with x the full QP's variables (eq. 16)."""
    n = pr.q.shape[0]
    L = full_layout(n, pr.out.y.shape[0], pr.mass.shape[0] - 1)
    dtype = pr.dyn.H.dtype

    def value(acc, wdot):  # eq. 16's affine part and M_z's, with the link accelerations as the unknowns
        kin = pr.kin._replace(com_bias=jnp.concatenate([pr.kin.com_bias[:1], acc.reshape(-1, 3)]),
                                ang_bias=jnp.concatenate([pr.kin.ang_bias[:1], wdot.reshape(-1, 3)]))
        return jnp.append(fri.affine(kin, pr.mass, pr.dyn.inertia).const, fri.yaw_moment(kin, pr.mass, pr.dyn.inertia)[1])

    acc0 = jnp.zeros(L.acc.stop - L.acc.start, dtype)
    w0 = jnp.zeros(L.wdot.stop - L.wdot.start, dtype)
    const = value(acc0, w0)
    d_acc, d_w = jax.jacfwd(value, argnums=(0, 1))(acc0, w0)
    rows = jnp.zeros((4, L.tau.stop), dtype).at[:, L.acc].set(d_acc).at[:, L.wdot].set(d_w)
    return rows, const
