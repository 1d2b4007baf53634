"""The cpu backend's QP solvers (sim/cpu_qp.py): DAQP, the fast one, agrees with Clarabel, the
reference, on the sliding controller's condensed QPs at states near those the paper's three cases
reach (sim/qp_stress.py), within cpu_qp.AGREEMENT; and an episode run on either ends alike."""

import json

import numpy as np
import pytest

from slidebal.qp.bench import EPISODE_CASES
from slidebal.qp.reference import solve_reference
from slidebal.qp.types import QP, Status
from slidebal.sim import cell, cpu_qp, qp_stress, rollout_cpu
from slidebal.simulator import Settings

STATES = 600
SECONDS = 0.1  # [s] of each case


@pytest.fixture(scope="module")
def qps():
    cells = [cell.scalars(dict(dx=dx, dy=dy)) for dx, dy in EPISODE_CASES]
    reached = qp_stress.episode_states(cells, Settings(duration=SECONDS))
    return qp_stress.qps(cells, qp_stress.perturbed(reached, STATES, np.random.default_rng(1)))


def test_daqp_agrees_with_clarabel_on_perturbed_episode_states(qps):
    tol = cpu_qp.AGREEMENT
    both = 0
    for i in range(STATES):
        qp = QP(*(None if a is None else a[i] for a in qps))
        ref = solve_reference(qp.P, qp.q, qp.G, qp.h, lb=qp.lb, ub=qp.ub)
        x, solved = cpu_qp.solve(qp, "daqp")
        if ref.status != Status.SOLVED:
            continue
        assert solved, f"state {i}: Clarabel solved it, DAQP did not"
        both += 1
        cost = lambda v: 0.5 * v @ qp.P @ v + qp.q @ v  # noqa: E731
        scale = max(1.0, np.max(np.abs(ref.x)))
        assert np.max(np.abs(x - ref.x)) <= tol["x_rel"] * scale, f"state {i}"
        assert cost(x) <= cost(ref.x) + tol["cost_rel"] * max(1.0, abs(cost(ref.x))), f"state {i}"
        assert np.max(qp.G @ x - qp.h) <= tol["row_abs"] and np.all(qp.lb - tol["row_abs"] <= x), f"state {i}"
        assert np.all(x <= qp.ub + tol["row_abs"]), f"state {i}"
    assert both >= 0.9 * STATES  # the comparison covers nearly every state (Clarabel solves ~all)


def test_an_infeasible_qp_is_reported_unsolved_by_either_solver():
    """x <= -1 and x >= 1: neither solver may call it solved (the episode then asks the elastic mode)."""
    qp = QP(P=np.eye(1), q=np.zeros(1), G=np.array([[1.0], [-1.0]]), h=np.array([-1.0, -1.0]),
            lb=np.full(1, -10.0), ub=np.full(1, 10.0))
    for solver in cpu_qp.SOLVERS:
        assert not cpu_qp.solve(qp, solver)[1], solver


def test_an_episode_on_daqp_follows_the_one_on_clarabel():
    """The lateral case's first 0.3 s: same outcome, COM paths within 1e-4 m (the solvers' answers
    differ by up to AGREEMENT's x_rel in the QP's flat directions, which the feedback damps)."""
    c = cell.scalars(dict(dx=0.0, dy=0.07))
    (ref_metrics, ref), (metrics, trace) = (rollout_cpu.episode_cpu(c, Settings(duration=0.3, cpu_qp_solver=s),
                                                                    keep_trace=True) for s in cpu_qp.SOLVERS)
    assert metrics["outcome"] == ref_metrics["outcome"]
    assert np.max(np.abs(trace.com - ref.com)) < 1e-4


def test_bench_cpu_records_each_solvers_control_steps(tmp_path):
    """`slidebal bench cpu`: a JSON line per solver, its control steps those of LOCKSTEP episodes."""
    from slidebal.cli import main

    record = tmp_path / "cpu.jsonl"
    assert main(["bench", "cpu", "--duration", "0.02", "--episodes", "0", "--json", str(record)]) == 0
    lines = [json.loads(line) for line in record.read_text().splitlines()]
    assert [line["solver"] for line in lines] == list(cpu_qp.SOLVERS)
    for line in lines:
        assert line["part"] == "cpu" and line["measure"] == "steps" and line["lanes"] == rollout_cpu.LOCKSTEP
        assert line["control_steps"] == rollout_cpu.LOCKSTEP * Settings(duration=0.02).control_steps
        assert line["rate"] > 0 and line["cpu_rate"] > 0 and line["fell_fraction"] == 0.0
