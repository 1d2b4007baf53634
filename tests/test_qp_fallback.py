"""The sliding controller's fallback for a QP solve that did not succeed (controllers/qp_fallback.py),
and its record per episode (the metric qp_unsolved)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal.controllers import qp_fallback
from slidebal.qp.types import QP
from slidebal.sim import cell, rollout_cpu
from slidebal.simulator import Settings

pytestmark = pytest.mark.usefixtures("x64")

LB, UB = -np.arange(1.0, 4.0), np.arange(1.0, 4.0) + 0.5  # (3,) a box around 0
X = np.array([-5.0, 0.5, 9.0])  # outside the box in its first and last entries


def _box(lb=LB, ub=UB):
    n = len(lb)
    return QP(P=jnp.eye(n), q=jnp.zeros(n), lb=jnp.asarray(lb), ub=jnp.asarray(ub))


def test_a_solved_finite_answer_is_acted_on_as_it_is():
    qddot, fallback = qp_fallback.qddot(_box(), jnp.asarray(X), jnp.array(True))
    assert not fallback and np.array_equal(qddot, X)


def test_an_unsolved_answer_is_held_in_the_box():
    qddot, fallback = qp_fallback.qddot(_box(), jnp.asarray(X), jnp.array(False))
    assert fallback and np.array_equal(qddot, [-1.0, 0.5, 3.5])


@pytest.mark.parametrize("solved", [True, False])
def test_a_non_finite_answer_falls_back_to_rest_in_the_box(solved):
    """A NaN or infinite x, whatever the solver's verdict: zero held in the box (here a box that
    excludes zero in its first entry), and it counts as a fallback."""
    lb = LB.copy()
    lb[0] = 0.25
    for bad in (np.nan, np.inf):
        qddot, fallback = qp_fallback.qddot(_box(lb), jnp.asarray(X).at[1].set(bad), jnp.array(solved))
        assert fallback and np.array_equal(qddot, [0.25, 0.0, 0.0])


def test_a_non_finite_box_falls_back_to_zeros():
    qddot, fallback = qp_fallback.qddot(_box(LB * np.nan), jnp.full(3, np.nan), jnp.array(False))
    assert fallback and np.array_equal(qddot, np.zeros(3))


def test_it_maps_over_a_batch():
    """Under vmap each member takes its own branch."""
    xs = jnp.stack([jnp.asarray(X), jnp.asarray(X), jnp.full(3, jnp.nan)])
    qp = jax.tree.map(lambda a: jnp.stack([a] * 3), _box())
    qddot, fallback = jax.jit(jax.vmap(qp_fallback.qddot))(qp, xs, jnp.array([True, False, True]))
    assert fallback.tolist() == [False, True, True]
    np.testing.assert_array_equal(qddot, [X, [-1.0, 0.5, 3.5], [0.0, 0.0, 0.0]])


def test_an_episode_counts_its_fallbacks_and_its_torques_stay_finite(monkeypatch):
    """A cpu episode whose QP solves fail on every third control step, with a NaN answer: qp_unsolved
    is the count of those steps (the episode does not fall in 0.04 s), and every torque the plant
    got is finite."""
    calls = []
    solve = rollout_cpu._solve

    def failing(qp, solver, elastic):
        calls.append(len(calls) % 3 == 0)
        return (np.full(len(qp.q), np.nan), False) if calls[-1] else solve(qp, solver, elastic)

    monkeypatch.setattr(rollout_cpu, "_solve", failing)
    metrics, trace = rollout_cpu.episode_cpu(cell.scalars(dict(dx=0.1, dy=0.03)), Settings(duration=0.04, trace_every=1),
                                             keep_trace=True)
    assert len(calls) == 20 and not metrics["fell"]
    assert metrics["qp_unsolved"] == sum(calls) == 7
    assert np.all(np.isfinite(trace.tau)) and np.all(np.isfinite(trace.qpos))
