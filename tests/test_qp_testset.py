"""Robustness: solve_qp with its DEFAULT options (float64) on a varied set of standard QPs of up
to 200 variables and 1000 inequality rows (slidebal.qp.testset) must match Clarabel's objective to
1e-4 relative and reach residuals of 1e-5 relative to the data (one compilation per family)."""

import jax
import numpy as np
import pytest

from slidebal.qp import Status, solve_qp, solve_reference
from slidebal.qp.checks import kkt_errors, objective
from slidebal.qp.testset import problems

PROBLEMS = problems(seed=0)


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_default_options_solve_the_standard_set(x64, name):
    qp = PROBLEMS[name]
    reference = solve_reference(*qp)
    assert reference.status == Status.SOLVED
    solution = jax.tree.map(np.asarray, solve_qp(*qp))
    assert solution.status == Status.SOLVED, name
    f, f_ref = objective(qp, solution.x), objective(qp, reference.x)
    assert abs(f - f_ref) <= 1e-4 * max(1.0, abs(f_ref)), (f, f_ref)
    errors = kkt_errors(qp, solution)
    assert errors["primal"] <= 1e-5 and errors["stationarity"] <= 1e-5, errors
    assert max(errors.values()) <= 1e-5, errors
