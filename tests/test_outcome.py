"""The success label (quiet standing, held) and the outcome classifier, on synthetic episodes: every
outcome is reachable, and no episode that breaks a condition of the label is labelled a success."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal import kinematics, model, posture
from slidebal.params import BipedParams
from slidebal.sim import cell, episode, rollout_cpu
from slidebal.simulator import Settings

pytestmark = pytest.mark.usefixtures("x64")

TOL = episode.Tolerances.of(Settings())
DT, STEPS = 0.05, 30  # a 1.5 s synthetic episode, one update every 50 ms
update = jax.jit(episode.update, static_argnums=(8,))


@pytest.fixture(scope="module")
def base():
    """(context of the default cell, an observation standing at its setpoint, the setpoint outputs)."""
    context = rollout_cpu.episode_functions(BipedParams()).context
    ctx = jax.tree.map(lambda x: x[0], context(cell.defaults(1)))
    chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
    y = posture.setpoint(chain, posture.nominal(chain))
    stand = episode.Observation(com=jnp.asarray(ctx.y_set[:3]), pelvis_z=ctx.pelvis_z0, foot_tilt_cos=1.0,
                                ankle_z=float(ctx.chain.body_pos[0, 2]), ankle_xy=jnp.zeros(2),
                                foot_heading=jnp.array([1.0, 0.0]), swing_min_z=0.1, cop=jnp.zeros(2), leg_gap=0.05)
    return ctx, stand, y


def _episode(base, change=lambda k, obs, y, qdot, slack: (obs, y, qdot, slack)):
    """Metrics of STEPS updates standing still, each step's (obs, y, qdot, slack) passed through change."""
    ctx, stand, y0 = base
    tally = episode.start_tally(ctx, stand)
    for k in range(STEPS):
        obs, y, qdot, slack = change(k, stand, y0, jnp.zeros(12), jnp.zeros(12))
        info = episode.StepInfo(fri=jnp.zeros(2), fz=jnp.asarray(700.0), yddot_des=jnp.zeros(12), ycont=jnp.zeros(12),
                                slack=slack, tau=jnp.zeros(12), qp_unsolved=jnp.array(False), y=y)
        tally = update(tally, ctx, obs, info, ctx.q0, qdot, (k + 1) * DT, DT, TOL)
    return {k: np.asarray(v) for k, v in episode.metrics(tally, TOL, DT).items()}


LATE = STEPS - 3  # a step inside the quiet window (the last 0.5 s = 10 steps)
EARLY = 5  # a step before it


def _at(step, **obs):
    return lambda k, o, y, qdot, slack: (o._replace(**obs) if k == step else o, y, qdot, slack)


CASES = {  # outcome -> a change that should give it
    "recovered": lambda k, o, y, qdot, slack: (o._replace(com=o.com.at[0].add(0.1)) if k == EARLY else o, y, qdot, slack),
    "fell:foot_rolled": _at(LATE, foot_tilt_cos=0.9),
    "unsettled": lambda k, o, y, qdot, slack: (o, y, qdot.at[5].set(0.3) if k == LATE else qdot, slack),
    "posture": lambda k, o, y, qdot, slack: (o, y.at[3].add(0.1) if k == LATE else y, qdot, slack),
    "legs_collided": _at(EARLY, leg_gap=-0.006),
    "foot_slipped": lambda k, o, y, qdot, slack: (o._replace(ankle_xy=jnp.array([0.0, 0.011])) if k >= EARLY else o, y,
                                                  qdot, slack),
}


@pytest.mark.parametrize("expected", CASES)
def test_each_outcome_is_reachable(base, expected):
    metrics = _episode(base, CASES[expected])
    assert episode.outcome_name(metrics["outcome"], metrics["fall_cause"]) == expected
    assert bool(metrics["success"]) == (expected == "recovered")


def test_the_first_outcome_that_applies_is_given():
    """A fall with the legs overlapping is 'fell'; legs overlapping and a slipped foot: legs_collided."""
    assert tuple(episode.OUTCOMES) == ("recovered", "fell", "unsettled", "posture", "legs_collided", "foot_slipped")


def test_no_success_breaks_a_condition(base):
    """40 random synthetic episodes, each breaking a random subset of the label's conditions at
    random steps by random amounts (some within tolerance): success exactly when an independent
    reading of the same episode finds every condition kept."""
    rng = np.random.default_rng(1)
    window_start = STEPS * DT - TOL.quiet_window
    labels = []
    for _ in range(40):
        events = []  # (step, kind, amount)
        for kind in ("com", "joint", "slack", "roll", "swing", "legs", "slip", "turn"):
            if rng.random() < 0.3:
                events.append((int(rng.integers(0, STEPS)), kind, float(rng.uniform(0.5, 1.5))))

        def change(k, o, y, qdot, slack):
            for step, kind, a in events:
                if kind in ("slip", "turn") and k >= step:  # the foot stays where it went
                    o = o._replace(ankle_xy=jnp.array([a * TOL.slip_tolerance, 0.0])) if kind == "slip" else \
                        o._replace(foot_heading=jnp.array([np.cos(a * TOL.turn_tolerance), np.sin(a * TOL.turn_tolerance)]))
                if k != step:
                    continue
                if kind == "com":
                    o = o._replace(com=o.com.at[1].add(a * TOL.com_tolerance))
                elif kind == "joint":
                    qdot = qdot.at[7].set(-a * TOL.joint_speed_tolerance)
                elif kind == "slack":
                    slack = slack.at[0].set(a * TOL.slack_tolerance)
                elif kind == "roll":
                    y = y.at[4].add(a * TOL.posture_tolerance)
                elif kind == "swing":
                    y = y.at[7].add(a * TOL.swing_tolerance)
                elif kind == "legs":
                    o = o._replace(leg_gap=jnp.asarray(-a * TOL.penetration_tolerance))
            return o, y, qdot, slack

        metrics = _episode(base, change)
        kept = True
        for step, kind, a in events:
            t = (step + 1) * DT
            if kind in ("legs", "slip", "turn"):
                kept &= a < 1  # over the whole episode
            elif kind == "com":  # the COM jumps away and back: an error and a speed at that step, a speed at the next
                kept &= (t <= window_start or a < 1) and (t + DT <= window_start or a * TOL.com_tolerance / DT < TOL.velocity_tolerance)
            else:
                kept &= t <= window_start or a < 1
        labels.append(bool(kept))
        assert bool(metrics["success"]) == kept, (events, episode.OUTCOMES[int(metrics["outcome"])])
    assert 5 < sum(labels) < 35  # both labels occur
