"""The sliding controller's QP (full vs condensed, with Clarabel) and the controllers' torques."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import slidebal  # noqa: F401
from slidebal import capi, fri, kinematics, legs, model, outputs, plant
from slidebal.controllers import qp_problem, sliding, static_jacobian
from slidebal.params import BipedParams
from slidebal.qp import QP, solve_qp, solve_reference
from slidebal.qp.types import Status
from slidebal.sim import cell, episode, rollout_cpu
from slidebal.simulator import Settings


def _controller_problem(c, perturb=None):
    """(ctx, problem, qp) of the controller of one cell's columns `c` at the cell's start
    posture, moved by perturb(q0) -> (q, qdot) where given, else at rest (float64)."""
    p = BipedParams()
    with jax.enable_x64(True):
        fn = rollout_cpu.episode_functions(p)
        cm = model.controller_model(p)
        ctx = jax.tree.map(lambda x: x[0], fn.context(c))
        q0 = np.asarray(ctx.q0)
        q, qdot = perturb(q0) if perturb else (q0, np.zeros(12))
        kin, dyn = capi.evaluate(cm, mujoco.MjData(cm), q, qdot)
        return (ctx, *fn.prepare(ctx, kin, dyn, q))


LEG_ROWS = slice(-len(model.LEG_PAIRS), None)  # the condensed QP's last rows: the legs', after the swing sole's four
SWING_ROWS = slice(-4 - len(model.LEG_PAIRS), -len(model.LEG_PAIRS))


@pytest.fixture(scope="module")
def steps():
    """Controller problems at a few states of a disturbed stance (float64)."""
    rng = np.random.default_rng(0)
    out = []
    for dx, dy, mu in [(0.0, 0.0, 0.0), (0.1, 0.03, 0.3), (0.0, 0.07, 0.0), (0.2, -0.03, 0.05)]:
        c = cell.defaults(1)
        c["dx"][:], c["dy"][:], c["foot_friction"][:] = dx, dy, mu  # mu > 0: the foot's friction rows on
        out.append(_controller_problem(c, lambda q0: (q0 + rng.normal(0, 0.02, 12), rng.normal(0, 0.3, 12))))
    return out


@pytest.fixture(scope="module")
def rest():
    """(ctx, problem, qp) of the sliding controller at the nominal posture, at rest (float64)."""
    return _controller_problem(cell.defaults(1))


def _np(qp):
    return [None if a is None else np.asarray(a) for a in qp]


def _along_path(cm, d, q, qdot, qddot, read, e=1e-4):
    """(value, rate, acceleration) at t = 0 of read(d) along q + qdot t + qddot t^2 / 2 in the
    welded model, by central differences of MuJoCo's kinematics (read runs after mj_kinematics)."""
    def at(t):
        d.qpos[:] = q + qdot * t + 0.5 * qddot * t**2
        mujoco.mj_kinematics(cm, d)
        return read(d)

    before, now, after = at(-e), at(0.0), at(e)
    return now, (after - before) / (2 * e), (after - 2 * now + before) / e**2


def test_control_step_has_no_matrix_product_under_vmap(rest):
    """The jax backend's control step (kinematics, dynamics, outputs, FRI, the condensed QP, the
    sliding term and torques) has no dot_general under vmap: a batched dot is a GPU kernel of its own
    (qp.unrolled.matmul). The QP solve between prepare and finish is the QP tests' business."""
    ctx, _, _ = rest

    def step(ctx, q, qdot):
        kin, dyn = episode.quantities(ctx, q, qdot)
        pr, qp = episode.prepare(ctx, kin, dyn, q)
        return episode.finish(ctx, pr, qp, qp.q, True, sliding.initial_state(q), q, qdot, 0.002)

    batch = jax.tree.map(lambda x: np.stack([x, x]), (ctx, ctx.q0, np.zeros(12)))
    with jax.enable_x64(True):
        hlo = jax.jit(jax.vmap(step)).lower(*batch).as_text()
    assert "dot_general" not in hlo


def test_full_and_condensed_qp_agree_with_clarabel(steps):
    with jax.enable_x64(True):
        for ctx, pr, qp in steps:
            full = qp_problem.full(pr, ctx.sliding.limits, ctx.sliding.weights)
            small = solve_reference(*_np(qp))
            big = solve_reference(*_np(full))
            assert small.status == Status.SOLVED and big.status == Status.SOLVED
            L = qp_problem.full_layout(12)
            np.testing.assert_allclose(big.x[L.qddot], small.x, atol=1e-5 * (1 + np.abs(small.x).max()))
            tau = np.asarray(pr.dyn.H) @ small.x + np.asarray(pr.dyn.bias)
            np.testing.assert_allclose(big.x[L.tau], tau, atol=1e-4 * (1 + np.abs(tau).max()))
            # The full form's slack and controller output obey eq. 15 and eq. 8.
            np.testing.assert_allclose(big.x[L.slack] + big.x[L.ycont], np.asarray(pr.yddot_des), atol=1e-6)


def test_foot_friction_rows_bound_the_welded_foots_reaction(steps):
    """With friction on, MuJoCo's reaction of the welded foot at the QP's qddot (cfrc_int) keeps
    |F_x|, |F_y| <= mu F_z and |M_z| <= mu r F_z (M_z about the vertical through the foot's COM)."""
    cm = model.controller_model(BipedParams())
    binding = 0
    with jax.enable_x64(True):
        for ctx, pr, qp in steps:
            mu, r = float(ctx.sliding.limits.friction), float(ctx.sliding.limits.grip_radius)
            if mu <= 0:
                continue
            qddot = solve_reference(*_np(qp)).x
            d = mujoco.MjData(cm)
            d.qpos[:], d.qvel[:], d.qacc[:] = np.asarray(pr.q), np.asarray(pr.kin.qdot), qddot
            mujoco.mj_inverse(cm, d)
            mujoco.mj_rnePostConstraint(cm, d)
            torque, force, origin = d.cfrc_int[1, :3], d.cfrc_int[1, 3:], d.subtree_com[1]
            lever = origin - np.asarray(pr.kin.com[0])
            mz = torque[2] + lever[0] * force[1] - lever[1] * force[0]
            use = np.array([abs(force[0]), abs(force[1]), abs(mz) / r]) / (mu * force[2])  # <= 1
            assert np.all(use <= 1 + 1e-6), use
            binding += np.any(use > 1 - 1e-6)
    assert binding  # the rows shape a solution, not just hold by chance


def test_jax_solver_matches_clarabel_on_controller_qps(steps):
    with jax.enable_x64(True):
        for _, _, qp in steps:
            ref = solve_reference(*_np(qp))
            sol = solve_qp(*qp)
            assert bool(sol.converged)
            obj = lambda x: 0.5 * x @ np.asarray(qp.P) @ x + np.asarray(qp.q) @ x  # noqa: E731
            assert abs(obj(np.asarray(sol.x)) - obj(ref.x)) <= 1e-6 * (1 + abs(obj(ref.x)))


@pytest.fixture(scope="module")
def episode_qps():
    """The condensed QPs of two cpu episodes (lateral and combined, 0.1 s each), as the controller
    built them, stacked: QP of (B, ...) float64 arrays."""
    cells = [cell.scalars(dict(dx=dx, dy=dy)) for dx, dy in [(0.0, 0.07), (0.2, 0.06)]]
    return rollout_cpu.recorded_qps(cells, Settings(duration=0.1))


@pytest.mark.slow  # two cpu episodes, solve_qp compiled in both dtypes and 100 Clarabel references: 15-29 s of CPU
@pytest.mark.parametrize("dtype, tol, solved_share", [("float64", 1e-6, 1.0), ("float32", 1e-4, 0.6)])
def test_controller_options_solve_the_episodes_qps(episode_qps, dtype, tol, solved_share):
    """With episode.QP_OPTIONS, the batched JAX solver in `dtype` (the data rounded to it) solves the
    QPs an episode really poses, and where it reports solved its objective is Clarabel's to `tol`
    (these QPs are worse conditioned than random ones: with the solver's default scaling float32
    solved almost none of them; with the controller's options 84 of the 93 QPs of the defaults of
    2026-12-17 morning, 87 of these 100 without the swing-sole rows, 83-84 with them; 67 with the
    leg rows and the weights shipped since 2026-12-22)."""
    with jax.enable_x64(True):
        qp = QP(*[None if a is None else a.astype(dtype) for a in episode_qps])
        sol = jax.tree.map(np.asarray, jax.jit(lambda qp: solve_qp(*qp, **episode.QP_OPTIONS))(qp))
    assert np.mean(sol.status == Status.SOLVED) >= solved_share, np.bincount(sol.status)
    for i in np.flatnonzero(sol.status == Status.SOLVED):
        member = [None if a is None else a[i] for a in episode_qps]
        ref = solve_reference(*member)
        obj = lambda x: 0.5 * x @ member[0] @ x + member[1] @ x  # noqa: E731
        assert abs(obj(sol.x[i].astype(np.float64)) - obj(ref.x)) <= tol * (1 + abs(obj(ref.x))), (i, dtype)


def test_qp_solution_keeps_fri_inside_the_shrunk_polygon(steps):
    with jax.enable_x64(True):
        for ctx, pr, qp in steps:
            x = solve_reference(*_np(qp)).x
            point, fz = fri.point(fri.affine(pr.kin, ctx.chain.mass, pr.dyn.inertia), x)
            x0, x1, y0, y1 = np.asarray(ctx.sliding.limits.polygon)
            assert float(fz) >= float(ctx.sliding.limits.fz_min) - 1e-6
            assert x0 - 1e-6 <= point[0] <= x1 + 1e-6 and y0 - 1e-6 <= point[1] <= y1 + 1e-6
            tau = np.asarray(pr.dyn.H) @ x + np.asarray(pr.dyn.bias)
            assert np.all(np.abs(tau) <= np.asarray(ctx.sliding.limits.torque) + 1e-6)


def test_swing_floor_rows_predict_the_swing_spheres_height_over_the_look_ahead(steps):
    """The last four rows of the condensed QP read, for any qddot, the height each swing contact
    sphere's centre reaches at the look-ahead T along q + qdot t + qddot t^2 / 2 (to second order),
    checked against MuJoCo's geom positions on that path by central differences in t."""
    cm = model.controller_model(BipedParams())
    d = mujoco.MjData(cm)
    spheres = [mujoco.mj_name2id(cm, mujoco.mjtObj.mjOBJ_GEOM, f"swing_foot_contact{i}") for i in range(4)]
    rng = np.random.default_rng(1)
    with jax.enable_x64(True):
        for ctx, pr, qp in steps:
            lim = ctx.sliding.limits
            T, floor = float(lim.horizon), float(lim.swing_floor)
            qddot = rng.normal(0, 3.0, 12)
            z, zdot, zddot = _along_path(cm, d, np.asarray(pr.q), np.asarray(pr.kin.qdot), qddot,
                                         lambda d: d.geom_xpos[spheres, 2].copy())  # (4,) [m] sphere centres' z
            G, h = np.asarray(qp.G)[SWING_ROWS], np.asarray(qp.h)[SWING_ROWS]
            predicted = floor + (h - G @ qddot) * T**2 / 2  # row @ qddot <= h  <=>  predicted >= floor
            np.testing.assert_allclose(predicted, z + zdot * T + zddot * T**2 / 2, atol=2e-6)
    assert floor == cell.scalars()["swing_clearance"] + BipedParams().contact_radius


def test_swing_floor_rows_are_off_for_a_negative_clearance(steps):
    """swing_clearance < 0 gives always-true rows (0 @ qddot <= 1), >= 0 the clearance plus the
    spheres' radius as the centres' least height."""
    c = cell.defaults(2)
    c["swing_clearance"][:] = [0.02, -1.0]
    with jax.enable_x64(True):
        g = cell.sliding_gains(c, BipedParams(), np.float64, np.ones(12))
        floor = np.asarray(g.limits.swing_floor)
        ctx, pr, _ = steps[1]
        off = qp_problem.condensed(pr, ctx.sliding.limits._replace(swing_floor=floor[1]), ctx.sliding.weights)
    np.testing.assert_allclose(floor, [0.02 + BipedParams().contact_radius, -np.inf])
    np.testing.assert_array_equal(np.asarray(off.G)[SWING_ROWS], 0.0)
    np.testing.assert_array_equal(np.asarray(off.h)[SWING_ROWS], 1.0)


def _leg_gaps(cm, ids):
    return lambda d: np.array([mujoco.mj_geomDistance(cm, d, ids[a], ids[b], 10.0, None) for a, b in model.LEG_PAIRS])


@pytest.mark.parametrize("moving", [False, True])
def test_leg_rows_predict_each_pairs_gap_over_the_look_ahead(steps, moving):
    """The last nine rows of the condensed QP read the gap of each swing/stance capsule pair at the
    look-ahead T along q + qdot t + qddot t^2 / 2, against MuJoCo's geom distances on that path
    (central differences in t). At rest (qdot = 0) to second order; moving, the rows leave out the
    terms of the pair's normal turning, which depend on qdot alone, so the part that qddot drives
    (the difference of two qddot's predictions) is checked."""
    cm = model.controller_model(BipedParams())
    d = mujoco.MjData(cm)
    gaps = _leg_gaps(cm, legs.geom_ids(cm))
    rng = np.random.default_rng(2)
    with jax.enable_x64(True):
        for ctx, pr, _ in steps:
            qdot = np.asarray(pr.kin.qdot) if moving else np.zeros(12)
            here = pr._replace(kin=kinematics.kinematics(ctx.chain, pr.q, jnp.asarray(qdot)))
            G, h = (np.asarray(a) for a in qp_problem._leg_rows(here, ctx.sliding.limits))
            T, gap = float(ctx.sliding.limits.horizon), float(ctx.sliding.limits.leg_gap)
            predicted, exact = [], []
            for qddot in rng.normal(0, 3.0, (2, 12)):
                z, zdot, zddot = _along_path(cm, d, np.asarray(pr.q), qdot, qddot, gaps)
                predicted.append(gap + (h - G @ qddot) * T**2 / 2)  # row @ qddot <= h  <=>  predicted >= gap
                exact.append(z + zdot * T + zddot * T**2 / 2)
            if moving:
                np.testing.assert_allclose(predicted[1] - predicted[0], exact[1] - exact[0], atol=2e-6)
            else:
                np.testing.assert_allclose(predicted, exact, atol=2e-6)
    assert gap == cell.scalars()["leg_clearance"]


def test_leg_rows_are_the_qps_last_and_off_for_a_negative_clearance(steps):
    ctx, pr, qp = steps[1]
    with jax.enable_x64(True):
        rows, _ = qp_problem._leg_rows(pr, ctx.sliding.limits)
        off = qp_problem.condensed(pr, ctx.sliding.limits._replace(leg_gap=-jnp.inf), ctx.sliding.weights)
    np.testing.assert_allclose(np.asarray(qp.G)[LEG_ROWS], rows, rtol=1e-12, atol=1e-12)  # jit vs eager
    np.testing.assert_array_equal(np.asarray(off.G)[LEG_ROWS], 0.0)
    np.testing.assert_array_equal(np.asarray(off.h)[LEG_ROWS], 1.0)


def test_polygon_margin_is_per_cell():
    """Each cell's polygon_margin shrinks its QP polygon on all four sides (m)."""
    c = cell.defaults(3)
    c["polygon_margin"][:] = [0.0, 0.01, 0.03]
    with jax.enable_x64(True):
        g = cell.sliding_gains(c, BipedParams(), np.float64, np.ones(12))
    x0, x1, y0, y1 = BipedParams().support_polygon()
    want = np.array([[x0 + m, x1 - m, y0 + m, y1 - m] for m in c["polygon_margin"]])
    np.testing.assert_allclose(np.asarray(g.limits.polygon), want, atol=1e-7)


def test_output_group_gains_and_support_load_are_per_cell():
    """body_kp, swing_kp, slack_weight_swing land on their outputs' rows (critically damped), the
    other rows keep their values; support_load is the QP's least F_z as a fraction of body weight."""
    p = BipedParams()
    first, second = (cell.scalars(dict(body_kp=body, swing_kp=swing, slack_weight_swing=weight, support_load=load))
                     for body, swing, weight, load in [(30.0, 60.0, 1.0, 0.0), (100.0, 10.0, 50.0, 0.8)])
    c = {k: np.asarray([first[k], second[k]]) for k in first}
    with jax.enable_x64(True):
        g = cell.sliding_gains(c, p, np.float64, np.ones(12))
    kp, kd, w = (np.asarray(a) for a in (g.kp, g.kd, g.weights.slack))
    np.testing.assert_allclose(kp[:, 3:6], [[30.0] * 3, [100.0] * 3])
    np.testing.assert_allclose(kp[:, 6:9], [[60.0] * 3, [10.0] * 3])
    np.testing.assert_allclose(kp[0], kp[1][[0, 1, 2]].tolist() + kp[0][3:].tolist())  # COM and height shared
    np.testing.assert_allclose(kd[:, 2:], 2.0 * np.sqrt(kp[:, 2:]))
    np.testing.assert_allclose(kd[:, :2], np.stack([c["com_kd"], c["com_kd_y"]], -1))
    np.testing.assert_allclose(w[:, 6:], [[1.0] * 6, [50.0] * 6])
    np.testing.assert_allclose(w[:, :6], w[[1, 0], :6])
    np.testing.assert_allclose(np.asarray(g.limits.fz_min), [0.0, 0.8 * p.mass * cell.GRAVITY])



def test_per_axis_gains_land_on_their_rows_and_follow_their_group_unless_set():
    """com_kp_y / com_kd_y are the COM y row's gains, slack_weight_roll, _pitch, _yaw the body rows'
    weights and body_kp_roll, _pitch, _yaw their stiffnesses; a cell that does not set them takes
    com_kp, com_kd, slack_weight_body and body_kp where those are set, else its own default."""
    default = {p.name: p.default for p in cell.PARAMETERS}
    plain = cell.scalars()
    own = ["com_kp", "com_kp_y", "com_kd", "com_kd_y"] + [f"{group}_{axis}" for group in ("slack_weight", "body_kp")
                                                          for axis in ("roll", "pitch", "yaw")]
    assert [plain[k] for k in own] == [default[k] for k in own]
    led = cell.scalars(dict(com_kp=20.0, com_kd=9.0, slack_weight_body=100.0, body_kp=50.0))
    assert (led["com_kp_y"], led["com_kd_y"]) == (20.0, 9.0)
    assert [led[f"slack_weight_{axis}"] for axis in ("roll", "pitch", "yaw")] == [100.0] * 3
    assert [led[f"body_kp_{axis}"] for axis in ("roll", "pitch", "yaw")] == [50.0] * 3
    split = cell.scalars(dict(com_kp=20.0, com_kp_y=60.0, slack_weight_body=100.0, slack_weight_roll=3.0,
                              body_kp_pitch=16.0))
    c = {k: np.asarray([led[k], split[k]]) for k in led}
    with jax.enable_x64(True):
        g = cell.sliding_gains(c, BipedParams(), np.float64, np.ones(12))
    kp, kd, w = (np.asarray(a) for a in (g.kp, g.kd, g.weights.slack))
    np.testing.assert_allclose(kp[:, :2], [[20.0, 20.0], [20.0, 60.0]])
    # the second cell set neither COM damping: each axis takes its own default
    np.testing.assert_allclose(kd[:, :2], [[9.0, 9.0], [default["com_kd"], default["com_kd_y"]]], rtol=1e-6)
    np.testing.assert_allclose(w[:, 3:6], [[100.0] * 3, [3.0, 100.0, 100.0]])
    np.testing.assert_allclose(kp[:, 3:6], [[50.0] * 3, [default["body_kp_roll"], 16.0, default["body_kp_yaw"]]],
                               rtol=1e-6)  # roll, yaw: their defaults
    np.testing.assert_allclose(kd[:, 3:6], 2.0 * np.sqrt(kp[:, 3:6]))  # critically damped per axis


def test_controller_joint_rates_are_the_derivative_of_the_joints_it_reads():
    """plant.controller_joints on a tilted, turned, moving foot: its qdot is the time derivative of
    its q along the plant's motion (central differences of mj_integratePos), and the stance shank's
    turn it takes out is the yaw that stance_pose reports (the shank's heading frame)."""
    m = model.plant_model()
    rng = np.random.default_rng(3)
    qpos = np.r_[0.01, -0.02, 0.08, 1.0, 0.0, 0.0, 0.0, rng.normal(0, 0.2, 12)]
    tilt = np.zeros(4)
    mujoco.mju_axisAngle2Quat(tilt, np.array([0.3, -0.5, 4.0]) / np.linalg.norm([0.3, -0.5, 4.0]), 0.4)
    qpos[3:7] = tilt
    qvel = rng.normal(0, 0.5, 18)
    with jax.enable_x64(True):
        def moved(h):
            out = qpos.copy()
            mujoco.mj_integratePos(m, out, qvel, h)
            return np.asarray(plant.controller_joints(out, qvel)[0])
        h = 1e-6
        q, qdot = plant.controller_joints(qpos, qvel)
        np.testing.assert_allclose(np.asarray(qdot), (moved(h) - moved(-h)) / (2 * h), atol=1e-7)
        d = mujoco.MjData(m)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        _, (c, s) = plant.stance_pose(qpos)
        level = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        cm = model.controller_model()
        cd = mujoco.MjData(cm)
        cd.qpos[:] = np.asarray(q)
        mujoco.mj_kinematics(cm, cd)
        torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
        ctorso = mujoco.mj_name2id(cm, mujoco.mjtObj.mjOBJ_BODY, "torso")
        np.testing.assert_allclose(cd.xmat[ctorso].reshape(3, 3), level @ d.xmat[torso].reshape(3, 3), atol=1e-12)


@pytest.mark.parametrize("slide, yaw", [((0.0, 0.0), 0.0), ((0.008, -0.012), 0.11)])
def test_world_com_setpoint_reads_the_plants_com_error_through_the_measured_foot(slide, yaw):
    """com_setpoint "world": the COM error the welded model sees against its anchored setpoint is the
    plant's world COM error in the foot's heading (a foot slid by 8-12 mm and turned 6.3 deg, the
    near miss's, within 1 mm). "foot" (the paper's): the setpoint stays put in the model."""
    p = BipedParams()
    with jax.enable_x64(True):
        context = rollout_cpu.episode_functions(p).context
        foot, world = (cell.scalars(dict(dy=0.05, com_setpoint=cell.COM_SETPOINTS.index(name))) for name in ("foot", "world"))
        cells = {k: np.asarray([foot[k], world[k]]) for k in foot}
        foot_ctx, world_ctx = (jax.tree.map(lambda x, i=i: x[i], context(cells)) for i in (0, 1))
        m = model.plant_model(p)
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(plant.initial_qpos(foot_ctx.q0, p))
        d.qpos[:2] = slide
        d.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        mujoco.mj_forward(m, d)
        q, _ = plant.controller_joints(d.qpos, d.qvel)
        cm = model.controller_model(p)
        kin, _ = capi.evaluate(cm, mujoco.MjData(cm), np.asarray(q), np.zeros(12))
        model_com = np.asarray(outputs.outputs(kin, foot_ctx.chain.mass).y[:2])
        c, s = np.cos(yaw), np.sin(yaw)
        world_error = d.subtree_com[1, :2] - np.asarray(world_ctx.y_set[:2])
        np.testing.assert_allclose(model_com - np.asarray(episode.anchored(world_ctx, d.qpos).y_set[:2]),
                                   [[c, s], [-s, c]] @ world_error, atol=1e-3)
        np.testing.assert_array_equal(np.asarray(episode.anchored(foot_ctx, d.qpos).y_set), np.asarray(foot_ctx.y_set))
        np.testing.assert_array_equal(np.asarray(episode.anchored(world_ctx, d.qpos).y_set[2:]), np.asarray(world_ctx.y_set[2:]))


def test_static_controllers_output_accelerations_are_what_its_torques_do_in_the_model(steps):
    """The step's ycont for the static controller: MuJoCo's forward dynamics of the welded model
    under the torques it sends, read as COM acceleration by central differences of MuJoCo's COM
    along q + qdot t + qacc t^2 / 2 (the trace's "controlled" line; it used to be the unused
    sliding QP's)."""
    p = BipedParams()
    cm = model.controller_model(p)
    d = mujoco.MjData(cm)
    with jax.enable_x64(True):
        fn = rollout_cpu.episode_functions(p)
        for _, pr, qp in steps[:2]:
            c = cell.defaults(1)
            c["controller"][:] = cell.CONTROLLERS.index("static")
            ctx = jax.tree.map(lambda x: x[0], fn.context(c))
            q, qdot = np.asarray(pr.q), np.asarray(pr.kin.qdot)
            tau, _, info = fn.finish(ctx, pr, qp, np.zeros(12), True, sliding.initial_state(pr.q), pr.q, pr.kin.qdot, 0.002)
            d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, qdot, np.asarray(tau)
            mujoco.mj_forward(cm, d)

            def com(d):  # (2,) [m] the model's COM x, y
                mujoco.mj_comPos(cm, d)
                return d.subtree_com[1, :2].copy()

            _, _, com_acc = _along_path(cm, d, q, qdot, d.qacc.copy(), com)
            np.testing.assert_allclose(np.asarray(info.ycont[:2]), com_acc, atol=1e-3)
            np.testing.assert_array_equal(np.asarray(info.slack), 0.0)


def test_static_controller_ankle_clip_matches_the_static_cop():
    """The clip bounds put the static CoP, (-tau_pitch, tau_roll) / (M g), on the polygon edges."""
    p = BipedParams()
    poly = np.array(p.support_polygon())
    c = cell.defaults(1)
    c["dx"][:], c["dy"][:] = 0.3, 0.1  # far outside: the virtual springs ask for large ankle torques
    c["controller"][:] = 1
    ctx, pr, _ = _controller_problem(c)
    cm = model.controller_model(p)
    with jax.enable_x64(True):
        tau = static_jacobian.torques(pr.out, pr.dyn, ctx.chain.mass, ctx.y_set, ctx.static, ctx.polygon,
                                      ctx.sliding.limits.torque)
        weight = float(np.sum(cm.body_mass)) * 9.81
        cop = np.array([-tau[1], tau[0]]) / weight
        assert poly[0] - 1e-9 <= cop[0] <= poly[1] + 1e-9 and poly[2] - 1e-9 <= cop[1] <= poly[3] + 1e-9
        # Lean forward and left: the clip is active at the toe and the left edge (or the torque limit).
        limit = np.asarray(ctx.sliding.limits.torque)
        assert cop[0] == pytest.approx(min(poly[1], limit[1] / weight))
        assert cop[1] == pytest.approx(min(poly[3], limit[0] / weight))


def test_sliding_term_is_zero_on_the_nominal_trajectory_and_opposes_errors(rest):
    with jax.enable_x64(True):
        ctx, pr, qp = rest  # no constraint active: the correction passes unscaled
        x = solve_reference(*_np(qp)).x
        q = np.asarray(ctx.q0)
        state = episode.sliding.initial_state(q)
        on_track, _ = episode.sliding.finish(pr, qp, x, state, q, np.zeros(12), ctx.sliding, 0.002)
        limit = np.asarray(ctx.sliding.limits.torque)
        np.testing.assert_allclose(on_track.tau_plant, np.clip(on_track.tau, -limit, limit), atol=1e-9)
        ahead, _ = episode.sliding.finish(pr, qp, x, state, q + 0.01, np.zeros(12), ctx.sliding, 0.002)
        assert np.all(np.asarray(ahead.tau_plant - on_track.tau_plant) <= 1e-12)
        assert np.any(np.asarray(ahead.tau_plant - on_track.tau_plant) < -1e-6)


@pytest.mark.parametrize("error", [0.05, 0.3])
def test_sliding_correction_keeps_the_qp_constraints(steps, error):
    """With large tracking errors the correction is scaled back so the plant's torques still keep
    the model's FRI in the polygon and the torques within their limits."""
    with jax.enable_x64(True):
        for ctx, pr, qp in steps:
            x = solve_reference(*_np(qp)).x
            q = np.asarray(ctx.q0)
            state = episode.sliding.initial_state(q)
            sign = np.where(np.arange(12) % 2 == 0, 1.0, -1.0)
            cmd, _ = episode.sliding.finish(pr, qp, x, state, q + error * sign, -10 * error * sign, ctx.sliding, 0.002)
            tau = np.asarray(cmd.tau_plant)
            assert np.all(np.abs(tau) <= np.asarray(ctx.sliding.limits.torque) + 1e-6)
            qddot = np.linalg.solve(np.asarray(pr.dyn.H), tau - np.asarray(pr.dyn.bias))
            point, fz = fri.point(fri.affine(pr.kin, ctx.chain.mass, pr.dyn.inertia), qddot)
            x0, x1, y0, y1 = np.asarray(ctx.sliding.limits.polygon)
            assert x0 - 1e-6 <= point[0] <= x1 + 1e-6 and y0 - 1e-6 <= point[1] <= y1 + 1e-6
