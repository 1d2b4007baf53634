"""solve_reference (Clarabel through qpsolvers): statuses, multipliers' sign convention, absent
and infinite blocks."""

import numpy as np
import pytest

from slidebal.qp import QP, Status, solve_reference
from slidebal.qp.checks import kkt_errors
from slidebal.qp.random_qp import random_qp


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("p, bounds", [(0, True), (3, True), (2, False)])
def test_random_feasible_qps_satisfy_kkt(seed, p, bounds):
    qp = random_qp(np.random.default_rng(seed), 10, 15, p, bounds=bounds)
    solution = solve_reference(*qp)
    assert solution.status == Status.SOLVED and solution.converged
    assert max(kkt_errors(qp, solution).values()) <= 1e-7
    assert solution.z.shape == (15,) and solution.y.shape == (p,) and solution.z_box.shape == (10,)


def test_bound_multipliers_follow_qpsolvers_sign_convention():
    # min 1/2 |x - c|^2 over 0 <= x <= 1 with c = (-1, 2): x = (0, 1), z_box = (-1, +1)
    qp = QP(np.eye(2), np.array([1.0, -2.0]), lb=np.zeros(2), ub=np.ones(2))
    solution = solve_reference(*qp)
    np.testing.assert_allclose(solution.x, [0.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(solution.z_box, [-1.0, 1.0], atol=1e-6)


def test_infinite_bounds_and_rows_are_dropped():
    qp = QP(np.eye(3), np.array([1.0, -2.0, 0.5]), G=np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0]]),
            h=np.array([1.0, np.inf]), lb=np.array([-np.inf, 0.0, -np.inf]), ub=np.array([np.inf, 0.5, np.inf]))
    solution = solve_reference(*qp)
    assert solution.status == Status.SOLVED and np.all(np.isfinite(solution.x))
    assert solution.z[1] == 0.0 and max(kkt_errors(qp, solution).values()) <= 1e-7


def test_infeasible_and_unbounded_statuses():
    infeasible = QP(np.eye(2), np.zeros(2), G=np.array([[1.0, 0.0], [-1.0, 0.0]]), h=np.array([-1.0, -1.0]))
    unbounded = QP(np.zeros((2, 2)), np.array([-1.0, 0.0]), G=np.array([[0.0, 1.0]]), h=np.ones(1))
    for qp, status in [(infeasible, Status.PRIMAL_INFEASIBLE), (unbounded, Status.DUAL_INFEASIBLE)]:
        solution = solve_reference(*qp)
        assert solution.status == status and not solution.converged
        assert np.all(np.isfinite(solution.x))
