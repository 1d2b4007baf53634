"""The stress test of the sliding controller's QP (sim/qp_stress.py): 10^4 states near those the
paper's three cases reach on the cpu backend, each posed as the controller's condensed QP and solved
cold by the controller's solvers. Every status is counted, no NaN leaves the solve, and an instance
whose QP is unsolved takes qp_fallback's answer."""

import numpy as np
import pytest

from slidebal.qp.bench import EPISODE_CASES
from slidebal.qp.types import Status
from slidebal.sim import cell, qp_stress
from slidebal.simulator import Settings

STATES = 10_000
SECONDS = 0.1  # [s] of each case: 50 control steps


@pytest.fixture(scope="module")
def cells():
    return [cell.scalars(dict(dx=dx, dy=dy)) for dx, dy in EPISODE_CASES]


@pytest.fixture(scope="module")
def reached(cells):
    return qp_stress.episode_states(cells, Settings(duration=SECONDS))


@pytest.fixture(scope="module")
def qps(cells, reached):
    return qp_stress.qps(cells, qp_stress.perturbed(reached, STATES, np.random.default_rng(0)))


def test_the_states_are_those_the_episodes_reached(reached):
    """One state per control step of each case (none falls in 0.1 s), each case's first the
    plant's start, at rest."""
    steps = Settings(duration=SECONDS).control_steps
    assert np.array_equal(reached.cell, np.repeat(np.arange(len(EPISODE_CASES)), steps))
    starts = np.flatnonzero(np.diff(reached.cell, prepend=-1))
    assert np.all(reached.qvel[starts] == 0) and np.all(np.abs(reached.qvel[starts + 1]).max(axis=1) > 0)


def test_perturbed_states_move_the_hinges_only():
    rng = np.random.default_rng(1)
    states = qp_stress.States(np.arange(2), rng.normal(size=(2, 19)), rng.normal(size=(2, 18)))
    drawn = qp_stress.perturbed(states, 500, np.random.default_rng(2), angle=0.1, speed=1.0)
    base_q, base_v = states.qpos[drawn.cell], states.qvel[drawn.cell]
    assert np.array_equal(drawn.qpos[:, :7], base_q[:, :7]) and np.array_equal(drawn.qvel[:, :6], base_v[:, :6])
    assert np.std(drawn.qpos[:, 7:] - base_q[:, 7:]) == pytest.approx(0.1, rel=0.05)
    assert np.std(drawn.qvel[:, 6:] - base_v[:, 6:]) == pytest.approx(1.0, rel=0.05)


@pytest.mark.slow  # 10^4 solves in float64 (35 s of CPU), the float32 solver's program (48 s)
@pytest.mark.parametrize("solver, dtype, count, solved_share", [("ipm", "float64", STATES, 0.99),
                                                                 ("fixed", "float32", 1000, 0.85)])
def test_no_nan_leaves_the_qp_and_unsolved_instances_take_the_fallback(qps, solver, dtype, count, solved_share):
    """solver: the cpu backend's where Clarabel fails (ipm, float64) and the jax backend's (fixed,
    here in float32, the data rounded to it: 89.6 % solved with its float32 options, against 26 %
    with the solver's float32 default regularization (1e-5) and no pivot floor), cold, with the controller's options; the jax backend's on the first 10^3
    (it is built for a GPU: on the CPU 7x slower a QP). Every status is one of Status and counted;
    the answers are finite; a solved one is the solver's own, an unsolved one its iterate held in
    the joint-limit box."""
    qp = type(qps)(*(None if a is None else a[:count].astype(dtype) for a in qps))
    out = qp_stress.solve(qp, solver)
    record = qp_stress.counts(out.status, out.qddot, out.fallback)
    print(solver, dtype, record)
    assert set(record["statuses"]) == {s.name for s in Status} and sum(record["statuses"].values()) == count
    assert record["nonfinite"] == 0 and np.all(np.isfinite(out.qddot))
    solved = out.status == Status.SOLVED
    assert np.array_equal(out.fallback, ~solved) and record["fallbacks"] == count - record["statuses"]["SOLVED"]
    assert np.mean(solved) >= solved_share, record
    np.testing.assert_array_equal(out.qddot[solved], out.x[solved])
    np.testing.assert_array_equal(out.qddot[~solved], np.clip(out.x[~solved], qp.lb[~solved], qp.ub[~solved]))
    assert np.all((qp.lb[~solved] <= out.qddot[~solved]) & (out.qddot[~solved] <= qp.ub[~solved]))
    if dtype == "float32":  # the fallback is exercised (5-15 % of float32 episode steps stay unsolved)
        assert np.any(~solved)
