"""One control step and the episode metrics, shared by both backends (pure JAX, per instance).

A control step is split around the QP solve so that the jax backend can call the batched JAX
solver and the cpu backend Clarabel with the same arithmetic on either side:

    prepare(ctx, kin, dyn, q)                   -> Problem, condensed QP
    finish(ctx, problem, qp, x, solved, state, q, qdot) -> torques, controller state, step info

`finish` acts on the solver's x where it reports it solved, else on a defined fallback
(controllers/qp_fallback.py); the metric qp_unsolved counts the steps that took it.

Metrics are a running accumulator (`Tally`) updated from a per-step `Observation` of the plant.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from slidebal import dynamics, fri, kinematics, outputs, plant, posture
from slidebal.controllers import qp_fallback, sliding, static_jacobian
from slidebal.controllers.qp_problem import Problem
from slidebal.params import BipedParams
from slidebal.qp import unrolled
from slidebal.sim import cell

# The controller's QP solve: elastic, so an infeasible step still gets an answer; the L1 penalty
# [cost per N m or rad/s^2 of violation] is far above the constraints' multipliers, so it is exact
# whenever the hard problem is feasible; 30 iterations cap the batch's stragglers (mean 10.5, max
# 16 on an episode's QPs in float64). No equilibration: the QP is already in sensible units (qddot
# in rad/s^2, bounds of a few hundred), and the solver's scaling hurts it in float32: Ruiz shrinks
# columns to ~0.01, which inflates x and its bounds 100-fold, and the cost scale 1 / |q|_inf
# (q ~ 1e5) pushes P's weak directions under the regularization. With it, float32 solved 1 of 1345
# episode QPs, without it 1281 (float64: all, in fewer iterations; docs/benchmarks.md, "Float32
# and the controller's QPs").
QP_OPTIONS = dict(elastic=True, penalty=1e7, max_iter=30, ruiz_passes=0, scale_cost=False)

# The jax backend (rollout_jax.SOLVE_BATCH) solves each control step's QPs, the whole batch at
# once, with solve_qp_fixed (the batch-minor solver: ~4x solve_qp's rate on a GPU) for up to 20
# iterations, warm-started from the instance's previous solution (zeros at the first step). On the 543 QPs of 0.5 s cpu episodes
# of the paper's three cases (`slidebal bench qp --problems episode`), each warm-started from the
# solution of the one before, float64 solves 100 % in 20 iterations (99.8 % in 15 and 12; cold: 100,
# 100, 94.5 %), float32 95.0 % (93.6, 90.2 %; cold: 92.3, 86.7, 74.4 %). In the closed loop (cpu,
# 64 instances, 0.1 s) 0.1 % of the sliding controller's float64 steps stay unsolved (0.4 % with 15).
FIXED_QP_OPTIONS = {k: v for k, v in QP_OPTIONS.items() if k != "max_iter"} | dict(iterations=20)

# The regularization delta of the jax backend's QPs, by dtype. It caps each row's weight at
# 1 / delta, in the QP's own units; the solver's float32 default (1e-5, meant for equilibrated
# problems) kept the unscaled controller QP's active rows from converging. On 3,542 QPs of eight
# 1 s cpu episodes, each warm-started from the one before: float32 left 9.9 % unsolved with 1e-5,
# 5.3 % with 1e-6 and 2.9 % with 1e-7 (with fixed.PIVOT_FLOOR; 10.4 % without), float64 0.8 %
# with its default 1e-9.
QP_REGULARIZATION = {"float32": 1e-7, "float64": 1e-9}


def fixed_qp_options(dtype) -> dict:
    """FIXED_QP_OPTIONS with the QP_REGULARIZATION of `dtype`."""
    return FIXED_QP_OPTIONS | dict(regularization=QP_REGULARIZATION[jnp.dtype(dtype).name])

# Fall criteria.
TRUNK_DROP = 0.75  # fell when the pelvis is below this fraction of its nominal height
FOOT_TILT = 0.1  # [rad] stance foot rotated off the floor by more than this: it rolled
FOOT_LIFT = 0.01  # [m] stance ankle raised by more than this: the foot lifted
SWING_TOUCH = 0.002  # [m] swing sole closer to the floor than this: a step
# The metric slack_time: when the COM x/y acceleration slack last exceeded this (paper §III: it
# "goes to zero quickly").
SLACK_TOLERANCE = 0.01  # [m/s^2]
# The metric fall_cause: the sum of 2^k over the criteria k that tripped at the fall (0: no fall).
FALL_CAUSES = ("trunk_low", "foot_rolled", "foot_lifted", "swing_touched", "not_finite")
# What must hold over the quiet window at the episode's end (Tolerances), in Tally.restless_until's order.
QUIET = ("com_error", "com_speed", "joint_speed", "slack", "posture", "swing_foot")
# The metric outcome: an index into OUTCOMES, the first that applies of: fell; unsettled (one of
# QUIET's first four broke in the quiet window); posture (the body's roll or pitch, or the swing
# foot, off its setpoint in the window); legs_collided (a leg pair deeper than the penetration
# tolerance, ever); foot_slipped (the stance foot slid or turned past its tolerance, ever). Else recovered.
OUTCOMES = ("recovered", "fell", "unsettled", "posture", "legs_collided", "foot_slipped")


class Tolerances(NamedTuple):
    """What `success` (quiet standing, held) allows; static (Settings' fields of the same names)."""

    com_tolerance: float  # [m] horizontal COM error, over the quiet window
    velocity_tolerance: float  # [m/s] horizontal COM speed, over the window
    joint_speed_tolerance: float  # [rad/s] every hinge's speed, over the window
    slack_tolerance: float  # [m/s^2] the COM x/y acceleration slacks, over the window
    posture_tolerance: float  # [rad] body roll and pitch from their setpoints, over the window
    swing_tolerance: float  # [m] swing ankle from its setpoint, over the window
    quiet_window: float  # [s] the episode's last stretch in which all the above hold
    penetration_tolerance: float  # [m] deepest overlap of two leg capsules, over the whole episode
    slip_tolerance: float  # [m] stance ankle's horizontal travel, over the whole episode
    turn_tolerance: float  # [rad] stance foot's yaw, over the whole episode

    @staticmethod
    def of(settings) -> "Tolerances":
        return Tolerances(*(getattr(settings, name) for name in Tolerances._fields))


class Push(NamedTuple):
    """A horizontal push on the trunk at its COM (MuJoCo's xfrc_applied), unknown to the controller:
    force on the plant steps first <= k < end, step k running from t = k sim_dt, so its impulse is
    force (end - first) sim_dt."""

    force: jax.Array  # (3,) [N] world
    first: jax.Array  # () int32 the first plant step pushed: round(push_time / sim_dt)
    end: jax.Array  # () int32 the first after: first + round(push_duration / sim_dt)


def push_force(push: Push, step):
    """(3,) [N] the push during plant step `step`: push.force within its steps, else zero. Works on
    jax and NumPy arrays alike (the cpu backend calls it with NumPy's, per plant step)."""
    return push.force * ((push.first <= step) & (step < push.end))


class Context(NamedTuple):
    """Per-instance constants of an episode."""

    chain: kinematics.Chain  # controller model (with its mass/inertia error)
    y_set: jax.Array  # (12,) output setpoint
    q0: jax.Array  # (n,) initial joint angles
    cop0: jax.Array  # (2,) [m] where the floor's initial push is centred: the COM's ground projection
    lean_axes: jax.Array  # (n, 2) the lean's joint rates per ankle (roll, pitch) rate (posture.lean_axes)
    v0: jax.Array  # (2,) [m/s] initial horizontal COM velocity (plant.initial_qvel)
    push: Push  # the disturbance on the trunk during the episode
    sliding: sliding.SlidingGains
    static: static_jacobian.StaticGains
    use_static: jax.Array  # () bool
    com_world: jax.Array  # () bool: the COM setpoint is held in the world (com_setpoint "world")
    polygon: jax.Array  # (4,) [m] true support polygon around the stance ankle
    pelvis_z0: jax.Array  # () [m] nominal pelvis height


def context(cells, p: BipedParams, base: kinematics.Chain, dtype) -> Context:
    """Contexts for a batch: cells maps parameter names to (B,) arrays; returns leaves with a B axis."""
    cells = dict(cells)
    q_nom = posture.nominal(base, p)  # true model: the setpoint is a property of the plant
    y_set = posture.setpoint(base, q_nom)
    B = np.shape(cells["dx"])
    dx, dy = jnp.asarray(cells["dx"], dtype), jnp.asarray(cells["dy"], dtype)  # (B,) [m]
    upright = jnp.asarray(cells["lean"]) == cell.LEANS.index("upright")
    q0 = jax.vmap(lambda dx, dy, upright: posture.displaced(base, q_nom, dx, dy, upright))(dx, dy, upright)
    angle = jnp.deg2rad(jnp.asarray(cells["push_angle"], dtype))  # (B,) [rad]
    steps = lambda seconds: jnp.round(jnp.asarray(cells[seconds], dtype) / p.timestep).astype(jnp.int32)  # noqa: E731
    first = steps("push_time")
    bcast = lambda x: jnp.broadcast_to(x, B + jnp.shape(x))  # noqa: E731
    chains = jax.vmap(lambda me, ie: kinematics.scale_inertia(jax.tree.map(jnp.asarray, base), me, ie))(
        jnp.asarray(cells["mass_error"], dtype), jnp.asarray(cells["inertia_error"], dtype))
    kin0 = kinematics.kinematics(base, q_nom, jnp.zeros_like(q_nom))
    joint_inertia = jnp.diag(dynamics.dynamics(kin0, base.mass, base.inertia).H)
    return Context(
        chain=chains, y_set=bcast(y_set), q0=q0,
        cop0=jnp.stack([dx, dy], -1),
        lean_axes=jax.vmap(lambda upright: posture.lean_axes(q_nom, upright))(upright),
        v0=jnp.stack([jnp.asarray(cells["vx"], dtype), jnp.asarray(cells["vy"], dtype)], -1),
        push=Push(force=jnp.asarray(cells["push_force"], dtype)[..., None] * jnp.stack(
                      [jnp.cos(angle), jnp.sin(angle), jnp.zeros_like(angle)], -1),
                  first=first, end=first + steps("push_duration")),
        sliding=cell.sliding_gains(cells, p, dtype, joint_inertia), static=cell.static_gains(cells, dtype),
        use_static=jnp.asarray(cells["controller"]) == cell.CONTROLLERS.index("static"),
        com_world=jnp.asarray(cells["com_setpoint"]) == cell.COM_SETPOINTS.index("world"),
        polygon=bcast(jnp.asarray(p.support_polygon(), dtype)), pelvis_z0=bcast(kin0.pelvis[2]),
    )


def anchored(ctx: Context, qpos) -> Context:
    """ctx for one control step of the plant at qpos (19,). The welded model has its stance ankle at
    the origin and drops the foot's yaw (plant.controller_joints), so a world point w sits at
    Rz(-yaw) (w - ankle) in it. Where the cell holds the COM setpoint in the world, its x, y are
    read into the model so; where it is fixed to the foot (the paper's model), ctx is unchanged.
    A foot that slides or turns then moves the model's setpoint, not the world's."""
    ankle, (c, s) = plant.stance_pose(qpos)
    w = ctx.y_set[:2] - ankle
    in_model = jnp.stack([c * w[0] + s * w[1], c * w[1] - s * w[0]])
    return ctx._replace(y_set=ctx.y_set.at[:2].set(jnp.where(ctx.com_world, in_model, ctx.y_set[:2])))


def quantities(ctx: Context, q, qdot):
    """Controller kinematics and dynamics from the JAX chain (the jax backend)."""
    kin = kinematics.kinematics(ctx.chain, q, qdot)
    return kin, dynamics.dynamics(kin, ctx.chain.mass, ctx.chain.inertia)


def prepare(ctx: Context, kin, dyn, q):
    out = outputs.outputs(kin, ctx.chain.mass)
    return sliding.prepare(kin, dyn, out, ctx.chain.mass, q, ctx.y_set, ctx.sliding)


class StepInfo(NamedTuple):
    fri: jax.Array  # (2,) [m] FRI the controller's model predicts for its torques
    fz: jax.Array  # () [N] vertical ground force on the welded foot the model predicts (FRI undefined at <= 0)
    yddot_des: jax.Array  # (12,)
    ycont: jax.Array  # (12,) output accelerations: the QP's (sliding), the model's for the torques (static)
    slack: jax.Array  # (12,) zero for the static controller
    tau: jax.Array  # (n,) [N m] to the plant
    qp_unsolved: jax.Array  # () bool: the sliding controller's QP solve did not succeed; it took qp_fallback's
    y: jax.Array  # (12,) the outputs at the step's start (controller model)


def finish(ctx: Context, pr: Problem, qp, x, solved, state: sliding.SlidingState, q, qdot, dt):
    """x: (n,) the QP solver's answer, solved: () bool its verdict; the sliding controller acts on
    x, or where the solve did not succeed on the fallback of qp_fallback (finite in every case)."""
    qddot, fallback = qp_fallback.qddot(qp, x, solved)
    cmd, next_state = sliding.finish(pr, qp, qddot, state, q, qdot, ctx.sliding, dt)
    # The static controller's ankle clip keeps its static CoP in the sliding QP's shrunk polygon: the
    # same margin from the sole's edges for both controllers.
    tau_static = static_jacobian.torques(pr.out, pr.dyn, ctx.chain.mass, ctx.y_set, ctx.static,
                                         ctx.sliding.limits.polygon, ctx.sliding.limits.torque)
    tau = jnp.where(ctx.use_static, tau_static, cmd.tau_plant)
    tau_model = jnp.where(ctx.use_static, tau_static, cmd.tau)
    qddot_model = unrolled.solve_spd(pr.dyn.H, tau_model - pr.dyn.bias)  # the model's prediction
    fri_xy, fz = fri.point(fri.affine(pr.kin, ctx.chain.mass, pr.dyn.inertia), qddot_model)
    # The static controller's output accelerations are the model's for its torques (the sliding
    # controller's QP, solved in a mixed batch anyway, is not its).
    ycont = jnp.where(ctx.use_static, unrolled.matmul(pr.out.Psi, qddot_model) + pr.out.Psi_const, cmd.ycont)
    slack = jnp.where(ctx.use_static, 0.0, cmd.slack)
    return tau, next_state, StepInfo(fri_xy, fz, pr.yddot_des, ycont, slack, tau, ~ctx.use_static & fallback, pr.out.y)


class Observation(NamedTuple):
    """What the metrics need from the plant after a control step."""

    com: jax.Array  # (3,) [m] whole-body COM
    pelvis_z: jax.Array  # () [m]
    foot_tilt_cos: jax.Array  # () cos of the stance foot's tilt from flat
    ankle_z: jax.Array  # () [m] stance ankle height
    ankle_xy: jax.Array  # (2,) [m] stance ankle's horizontal position
    foot_heading: jax.Array  # (2,) horizontal part of the stance sole's forward axis (yaw)
    swing_min_z: jax.Array  # () [m] lowest point of the swing sole
    cop: jax.Array  # (2,) [m] centre of pressure of the floor's contact forces
    leg_gap: jax.Array  # () [m] least gap between a swing-leg and a stance-leg capsule (negative: overlap)


def sole_min_z(pos, rot, half):
    """Lowest z [m] of a box with centre pos (3,), rotation rot (3, 3), half sizes half (3,)."""
    return pos[2] - jnp.sum(jnp.abs(rot[2]) * half)


class Tally(NamedTuple):
    """Running episode metrics."""

    fell: jax.Array  # () bool
    fall_time: jax.Array  # () [s], nan until a fall
    fall_cause: jax.Array  # () int32 bits of FALL_CAUSES at the fall, 0 until one
    restless_until: jax.Array  # (len(QUIET),) [s] last time each of QUIET broke its tolerance (com_error first)
    time: jax.Array  # () [s] of the last update
    min_leg_distance: jax.Array  # () [m] least leg gap (Observation.leg_gap)
    slack_until: jax.Array  # () [s] last time the COM acceleration slack exceeded SLACK_TOLERANCE
    min_fri_margin: jax.Array  # () [m]
    min_model_fz: jax.Array  # () [N]
    qp_unsolved: jax.Array  # () int32 control steps that took the QP fallback (StepInfo.qp_unsolved)
    min_cop_margin: jax.Array  # () [m]
    slack_integral: jax.Array  # () integral of |slack|^2 dt [(m/s^2)^2 s]
    torque_integral: jax.Array  # () integral of |tau|^2 dt [N^2 m^2 s]
    max_joint_use: jax.Array  # () max |q - mid| / half range
    max_foot_slip: jax.Array  # () [m] largest horizontal travel of the stance ankle from its start
    max_foot_yaw: jax.Array  # () [rad] largest |yaw| of the stance foot from its start
    ankle0: jax.Array  # (2,) [m] the stance ankle's start
    heading0: jax.Array  # (2,) the stance sole's start heading
    com: jax.Array  # (3,) last COM [m]
    com_speed: jax.Array  # () [m/s] last horizontal COM speed
    com_error: jax.Array  # () [m] last horizontal COM error


def start_tally(ctx: Context, obs0: Observation) -> Tally:
    """The accumulator before the first step, from the plant's initial observation."""
    dtype = ctx.y_set.dtype
    com0 = obs0.com.astype(dtype)
    z, inf = jnp.zeros((), dtype), jnp.full((), jnp.inf, dtype)
    return Tally(fell=jnp.array(False), fall_time=jnp.full((), jnp.nan, dtype), fall_cause=jnp.zeros((), jnp.int32),
                 restless_until=jnp.zeros(len(QUIET), dtype), time=z,
                 min_leg_distance=jnp.asarray(obs0.leg_gap, dtype), slack_until=z,
                 min_fri_margin=inf, min_model_fz=inf, qp_unsolved=jnp.zeros((), jnp.int32), min_cop_margin=inf,
                 slack_integral=z, torque_integral=z, max_joint_use=z,
                 max_foot_slip=z, max_foot_yaw=z, ankle0=obs0.ankle_xy.astype(dtype),
                 heading0=obs0.foot_heading.astype(dtype), com=com0, com_speed=z,
                 com_error=_com_error(ctx, obs0._replace(com=com0)))


def _in_foot_frame(point, obs: Observation):
    """(2,) [m] a floor point in the stance foot's horizontal frame: origin at the ankle, x along
    the sole's heading (the support polygon's frame, wherever the foot has slid or turned)."""
    u = obs.foot_heading / jnp.linalg.norm(obs.foot_heading)
    r = point - obs.ankle_xy
    return jnp.stack([u[0] * r[0] + u[1] * r[1], u[0] * r[1] - u[1] * r[0]])


def _com_error(ctx: Context, obs: Observation):
    """() [m] the horizontal COM error in the setpoint's own frame: the world's (com_setpoint
    "world"), or the stance foot's (the paper's welded model, "foot"), wherever the foot has slid
    or turned, as the controller sees it."""
    com = jnp.where(ctx.com_world, obs.com[:2], _in_foot_frame(obs.com[:2], obs))
    return jnp.linalg.norm(com - ctx.y_set[:2])


def _yaw_between(u, v):
    """() [rad] signed angle from the 2-vector u to v."""
    return jnp.arctan2(u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1])


def update(tally: Tally, ctx: Context, obs: Observation, info: StepInfo, q, qdot, t, dt, tol: Tolerances) -> Tally:
    """The tally after a control step ending at time t [s]; q, qdot (n,): the joints at its start."""
    lim = ctx.sliding.limits
    causes = jnp.stack([obs.pelvis_z < TRUNK_DROP * ctx.pelvis_z0, obs.foot_tilt_cos < jnp.cos(FOOT_TILT),
                        obs.ankle_z > ctx.chain.body_pos[0, 2] + FOOT_LIFT, obs.swing_min_z < SWING_TOUCH,
                        ~jnp.all(jnp.isfinite(obs.com))])  # (5,) bool, in FALL_CAUSES order
    fell_now = jnp.any(causes)
    live = ~tally.fell
    error = _com_error(ctx, obs)
    speed = jnp.linalg.norm(obs.com[:2] - tally.com[:2]) / dt
    off = info.y - ctx.y_set
    restless = jnp.stack([error > tol.com_tolerance, speed > tol.velocity_tolerance,
                          jnp.max(jnp.abs(qdot)) > tol.joint_speed_tolerance,
                          jnp.max(jnp.abs(info.slack[:2])) > tol.slack_tolerance,
                          jnp.max(jnp.abs(off[3:5])) > tol.posture_tolerance,
                          jnp.linalg.norm(off[6:9]) > tol.swing_tolerance])  # (len(QUIET),) bool
    mid, half = 0.5 * (lim.q_max + lim.q_min), 0.5 * (lim.q_max - lim.q_min)
    keep = lambda new, old: jnp.where(live, new, old)  # noqa: E731  freeze after a fall
    return Tally(
        fell=tally.fell | fell_now,
        fall_time=jnp.where(live & fell_now, t, tally.fall_time),
        fall_cause=jnp.where(live & fell_now, jnp.sum(causes * 2 ** jnp.arange(len(FALL_CAUSES)), dtype=jnp.int32),
                             tally.fall_cause),
        restless_until=keep(jnp.where(restless, t, tally.restless_until), tally.restless_until),
        time=jnp.asarray(t, tally.time.dtype),
        min_leg_distance=keep(jnp.minimum(tally.min_leg_distance, obs.leg_gap), tally.min_leg_distance),
        slack_until=keep(jnp.where(jnp.max(jnp.abs(info.slack[:2])) > SLACK_TOLERANCE, t, tally.slack_until),
                         tally.slack_until),
        min_fri_margin=keep(jnp.minimum(tally.min_fri_margin, fri.margin(info.fri, ctx.polygon)), tally.min_fri_margin),
        min_model_fz=keep(jnp.minimum(tally.min_model_fz, info.fz), tally.min_model_fz),
        qp_unsolved=tally.qp_unsolved + (live & info.qp_unsolved).astype(jnp.int32),
        min_cop_margin=keep(jnp.minimum(tally.min_cop_margin, fri.margin(_in_foot_frame(obs.cop, obs), ctx.polygon)),
                            tally.min_cop_margin),
        slack_integral=keep(tally.slack_integral + dt * jnp.sum(info.slack[:2] ** 2), tally.slack_integral),
        torque_integral=keep(tally.torque_integral + dt * jnp.sum(info.tau**2), tally.torque_integral),
        max_joint_use=keep(jnp.maximum(tally.max_joint_use, jnp.max(jnp.abs(q - mid) / half)), tally.max_joint_use),
        max_foot_slip=keep(jnp.maximum(tally.max_foot_slip, jnp.linalg.norm(obs.ankle_xy - tally.ankle0)),
                           tally.max_foot_slip),
        max_foot_yaw=keep(jnp.maximum(tally.max_foot_yaw, jnp.abs(_yaw_between(tally.heading0, obs.foot_heading))),
                          tally.max_foot_yaw),
        ankle0=tally.ankle0, heading0=tally.heading0,
        com=obs.com, com_speed=keep(speed, tally.com_speed), com_error=keep(error, tally.com_error),
    )


def fall_cause_names(code: int) -> str:
    """'foot_rolled+swing_touched' for fall_cause 10; '' for 0."""
    return "+".join(name for k, name in enumerate(FALL_CAUSES) if int(code) >> k & 1)


def outcome(tally: Tally, tol: Tolerances):
    """() int32 index into OUTCOMES (see there)."""
    quiet = tally.restless_until <= jnp.maximum(tally.time - tol.quiet_window, 0.0)  # (len(QUIET),) bool
    broke = jnp.stack([tally.fell, ~jnp.all(quiet[:4]), ~jnp.all(quiet[4:]),
                       tally.min_leg_distance < -tol.penetration_tolerance,
                       (tally.max_foot_slip >= tol.slip_tolerance) | (tally.max_foot_yaw >= tol.turn_tolerance)])
    return jnp.where(jnp.any(broke), 1 + jnp.argmax(broke), 0).astype(jnp.int32)


def outcome_name(code: int, fall_cause: int) -> str:
    """'recovered', 'fell:trunk_low+foot_rolled', 'posture', ... for the metrics outcome and fall_cause."""
    name = OUTCOMES[int(code)]
    return f"{name}:{fall_cause_names(fall_cause)}" if name == "fell" else name


def metrics(tally: Tally, tol: Tolerances, dt) -> dict:
    code = outcome(tally, tol)
    success = code == OUTCOMES.index("recovered")
    return dict(
        success=success, outcome=code, fell=tally.fell, fall_time=tally.fall_time, fall_cause=tally.fall_cause,
        settle_time=jnp.where(success, tally.restless_until[QUIET.index("com_error")] + dt, jnp.nan),
        slack_time=jnp.where(tally.fell, jnp.nan, tally.slack_until),
        min_fri_margin=tally.min_fri_margin, min_model_fz=tally.min_model_fz,
        qp_unsolved=tally.qp_unsolved, min_cop_margin=tally.min_cop_margin,
        slack_integral=tally.slack_integral, torque_integral=tally.torque_integral,
        max_joint_use=tally.max_joint_use, max_foot_slip=tally.max_foot_slip, max_foot_yaw=tally.max_foot_yaw,
        min_leg_distance=tally.min_leg_distance, final_com_error=tally.com_error,
    )


METRICS = ("success", "outcome", "fell", "fall_time", "fall_cause", "settle_time", "slack_time", "min_fri_margin",
           "min_model_fz", "qp_unsolved", "min_cop_margin", "slack_integral", "torque_integral", "max_joint_use",
           "max_foot_slip", "max_foot_yaw", "min_leg_distance", "final_com_error")
