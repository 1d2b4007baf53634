"""Episode metrics of the stance foot: slip and yaw against an independent reading of the plant's
free joint, and the centre of pressure measured in the foot's own frame."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal import plant
from slidebal.params import BipedParams
from slidebal.sim import cell, episode, rollout_cpu
from slidebal.simulator import Settings

pytestmark = pytest.mark.usefixtures("x64")


def _yaw(quat):  # [rad] heading of a (w, x, y, z) quaternion about the world z axis
    w, x, y, z = quat
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def test_foot_slip_and_yaw_equal_the_free_joints_excursion():
    """The lateral case's first 0.3 s on the cpu backend, sampled every plant step: the largest
    travel of the free joint from its initial position and the largest change of its quaternion's
    heading are the metrics, and the foot does move (soft contact), so the check has content."""
    c = cell.scalars(dict(dx=0.0, dy=0.07))
    settings = Settings(duration=0.3, trace_every=1)
    p = dataclasses.replace(BipedParams(), timestep=settings.sim_dt)
    metrics, trace = rollout_cpu.episode_cpu(c, settings, p, keep_trace=True)
    context = rollout_cpu.episode_functions(p).context
    ctx = jax.tree.map(lambda x: x[0], context({k: np.asarray([v]) for k, v in c.items()}))
    start = np.asarray(plant.initial_qpos(ctx.q0, p, ctx.cop0))
    slip = np.linalg.norm(trace.qpos[:, :2] - start[:2], axis=1).max()
    yaw = np.abs(np.angle(np.exp(1j * (np.array([_yaw(q) for q in trace.qpos[:, 3:7]]) - _yaw(start[3:7]))))).max()
    assert not metrics["fell"] and slip > 5e-4 and yaw > 1e-3
    assert metrics["max_foot_slip"] == pytest.approx(slip, rel=1e-9, abs=1e-12)
    assert metrics["max_foot_yaw"] == pytest.approx(yaw, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("controller", [0.0, 1.0])
def test_model_ground_force_is_the_least_the_trace_holds(controller):
    """min_model_fz is the least of the model's vertical ground force over the live steps of the
    combined case (cpu, 0.12 s, every step traced); for the sliding controller (0) it is the QP's
    floor F_z >= support_load * weight or above; the static one (1) falls at 0.09 s (its foot lifts), and from the
    fall on the metric no longer follows the trace."""
    c = cell.scalars(dict(dx=0.2, dy=0.06, controller=controller))
    settings = Settings(duration=0.12, trace_every=1)
    p = dataclasses.replace(BipedParams(), timestep=settings.sim_dt)
    metrics, trace = rollout_cpu.episode_cpu(c, settings, p, keep_trace=True)
    live = trace.t <= (metrics["fall_time"] if metrics["fell"] else np.inf) + 1e-9
    assert metrics["min_model_fz"] == pytest.approx(trace.fz[live].min(), rel=1e-12)
    assert metrics["qp_unsolved"] == 0  # Clarabel solved every step's QP
    if controller == 0.0:
        assert not metrics["fell"]
        assert metrics["min_model_fz"] >= c["support_load"] * p.mass * cell.GRAVITY * (1 - 1e-6)
    else:
        assert metrics["fell"] and trace.fz[live].size < trace.fz.size


def test_centre_of_pressure_is_read_in_the_foot_frame():
    """A point given in the sole's frame comes back unchanged wherever the foot has slid or turned."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        yaw, ankle, local = rng.uniform(-np.pi, np.pi), rng.normal(size=2), rng.normal(size=2) * 0.1
        heading = 0.9 * np.array([np.cos(yaw), np.sin(yaw)])  # a tilted sole: shorter horizontal part
        rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        obs = episode.Observation(com=jnp.zeros(3), pelvis_z=0.0, foot_tilt_cos=1.0, ankle_z=0.0,
                                  ankle_xy=jnp.asarray(ankle), foot_heading=jnp.asarray(heading), swing_min_z=1.0,
                                  cop=jnp.zeros(2), leg_gap=0.1)
        np.testing.assert_allclose(episode._in_foot_frame(jnp.asarray(ankle + rotation @ local), obs), local,
                                   atol=1e-12)


@pytest.fixture(scope="module")
def standing():
    """(context of the default cell, an observation of the biped standing at its setpoint)."""
    context = rollout_cpu.episode_functions(BipedParams()).context
    with jax.enable_x64(True):
        ctx = jax.tree.map(lambda x: x[0], context(cell.defaults(1)))
    stand = episode.Observation(com=jnp.asarray(ctx.y_set[:3]), pelvis_z=ctx.pelvis_z0, foot_tilt_cos=1.0,
                                ankle_z=float(ctx.chain.body_pos[0, 2]), ankle_xy=jnp.zeros(2),
                                foot_heading=jnp.array([1.0, 0.0]), swing_min_z=0.1, cop=jnp.zeros(2), leg_gap=0.1)
    return ctx, stand


TOL = episode.Tolerances.of(Settings())


def _info(qp_unsolved=False, slack=jnp.zeros(12), y=None):
    """A step's info; y None: the outputs at the default cell's setpoint."""
    y = episode.posture.setpoint(*_nominal()) if y is None else y
    return episode.StepInfo(fri=jnp.zeros(2), fz=jnp.asarray(700.0), yddot_des=jnp.zeros(12), ycont=jnp.zeros(12),
                            slack=slack, tau=jnp.zeros(12), qp_unsolved=jnp.array(qp_unsolved), y=jnp.asarray(y))


def _nominal():
    from slidebal import kinematics, model, posture

    base = kinematics.chain_from_model(model.controller_model(), jnp.float64)
    return base, posture.nominal(base)


@pytest.mark.slow  # episode.update op by op for each fall cause: 22 s of CPU
def test_fall_cause_names_the_criteria_that_tripped_first(standing):
    """From a standing observation, each fall criterion alone sets its own bit of fall_cause; the
    cause of the first fall stays when the next step trips another criterion; no fall leaves 0."""
    ctx, stand = standing
    ankle_z = float(ctx.chain.body_pos[0, 2])
    falls = dict(trunk_low=dict(pelvis_z=0.5 * ctx.pelvis_z0), foot_rolled=dict(foot_tilt_cos=0.9),
                 foot_lifted=dict(ankle_z=ankle_z + 0.02), swing_touched=dict(swing_min_z=0.0),
                 not_finite=dict(com=jnp.full(3, jnp.nan)))
    assert tuple(falls) == episode.FALL_CAUSES
    step = lambda tally, obs: episode.update(tally, ctx, obs, _info(), ctx.q0, jnp.zeros(12), 0.1, 0.002, TOL)  # noqa: E731
    tally = step(episode.start_tally(ctx, stand), stand)
    assert not tally.fell and int(tally.fall_cause) == 0
    for k, change in enumerate(falls.values()):
        fallen = step(tally, stand._replace(**change))
        assert fallen.fell and int(fallen.fall_cause) == 2**k
        later = step(fallen, stand._replace(swing_min_z=0.0, pelvis_z=0.0))
        assert int(later.fall_cause) == 2**k
        assert episode.fall_cause_names(fallen.fall_cause) == episode.FALL_CAUSES[k]
    assert episode.fall_cause_names(10) == "foot_rolled+swing_touched" and episode.fall_cause_names(0) == ""


def test_qp_unsolved_counts_the_live_steps_on_unsolved_qps(standing):
    """Three steps on unsolved QPs and one solved count 3; the step that falls counts, later ones not."""
    ctx, stand = standing
    step = lambda tally, unsolved, obs=stand: episode.update(  # noqa: E731
        tally, ctx, obs, _info(unsolved), ctx.q0, jnp.zeros(12), 0.1, 0.002, TOL)
    tally = episode.start_tally(ctx, stand)
    for unsolved in (True, False, True, True):
        tally = step(tally, unsolved)
    assert int(tally.qp_unsolved) == 3
    fallen = step(tally, True, stand._replace(pelvis_z=0.0))
    assert fallen.fell and int(fallen.qp_unsolved) == 4 and int(step(fallen, True).qp_unsolved) == 4


def test_slack_time_is_when_the_com_slack_last_exceeded_the_tolerance(standing):
    """COM slacks (x or y) above SLACK_TOLERANCE at 0.1 and 0.3 s, below it at 0.2 and 0.4 s, and a
    large slack of another output (body height) at 0.5 s: slack_time is 0.3 s; a fall makes it NaN."""
    ctx, stand = standing
    tol = episode.SLACK_TOLERANCE
    slacks = {0.1: {0: 2 * tol}, 0.2: {1: 0.5 * tol}, 0.3: {1: -1.5 * tol}, 0.4: {0: -0.9 * tol}, 0.5: {2: 10.0}}
    tally = episode.start_tally(ctx, stand)
    for t, entries in slacks.items():
        slack = jnp.zeros(12).at[jnp.array(list(entries))].set(jnp.array(list(entries.values())))
        tally = episode.update(tally, ctx, stand, _info(slack=slack), ctx.q0, jnp.zeros(12), t, 0.002, TOL)
    assert float(episode.metrics(tally, TOL, 0.002)["slack_time"]) == pytest.approx(0.3)
    fallen = episode.update(tally, ctx, stand._replace(pelvis_z=0.0), _info(), ctx.q0, jnp.zeros(12), 0.6, 0.002, TOL)
    assert np.isnan(float(episode.metrics(fallen, TOL, 0.002)["slack_time"]))


def test_com_error_is_read_in_the_setpoints_frame(standing):
    """The foot has slid by (1, 2) cm and turned by 0.1 rad, and the COM stands at the setpoint as
    the foot carries it: a cell whose setpoint is fixed to the foot ("foot") sees no error and
    succeeds; one that holds it in the world ("world") sees the 2.2 cm slide as a COM error
    (unsettled; the tally starts on the moved foot, so the slide is not a slip)."""
    ctx, stand = standing
    yaw, ankle = 0.1, jnp.array([0.01, 0.02])
    rotation = jnp.array([[jnp.cos(yaw), -jnp.sin(yaw)], [jnp.sin(yaw), jnp.cos(yaw)]])
    carried = ankle + rotation @ ctx.y_set[:2]
    moved = stand._replace(com=stand.com.at[:2].set(carried), ankle_xy=ankle,
                           foot_heading=jnp.array([jnp.cos(yaw), jnp.sin(yaw)]))
    for setpoint, expected in (("foot", 0.0), ("world", float(jnp.linalg.norm(carried - ctx.y_set[:2])))):
        here = ctx._replace(com_world=jnp.asarray(setpoint == "world"))
        tally = episode.update(episode.start_tally(here, moved), here, moved, _info(), ctx.q0, jnp.zeros(12), 0.1, 0.002, TOL)
        metrics = episode.metrics(tally, TOL, 0.002)
        assert float(metrics["final_com_error"]) == pytest.approx(expected, abs=1e-9)
        assert episode.OUTCOMES[int(metrics["outcome"])] == ("recovered" if expected < 0.02 else "unsettled")
    assert expected > 0.02
