"""The cpu backend's solve of a control step's condensed QP, on the host in NumPy (Settings.cpu_qp_solver).

    "clarabel"  Clarabel (interior point, slidebal.qp.reference): the reference, the default
    "daqp"      DAQP (dense dual active set, through qpsolvers): on the controller's 12-variable QP
                about 20x faster than Clarabel; its solutions agree with Clarabel's on the controller's
                QPs at perturbed episode states (tests/test_cpu_qp.py, AGREEMENT)

A solve either solver does not report solved (the step's hard constraints infeasible, say) is
answered by the JAX solver's elastic mode with the controller's options (episode.QP_OPTIONS), as
before either; the controller acts on the answer through qp_fallback where that too fails.
"""

from __future__ import annotations

import warnings

import numpy as np
import qpsolvers

from slidebal.qp.reference import solve_reference
from slidebal.qp.types import QP, Status

SOLVERS = ("clarabel", "daqp")

# How closely DAQP's answer x must match Clarabel's xc on every QP of tests/test_cpu_qp.py, where both
# report solved: |x - xc|_inf <= x_rel max(1, |xc|_inf) (the cost is flat along some directions of
# qddot, where Clarabel's interior point stops a little inside, measured 2.6e-3 at worst); the
# cost no higher than Clarabel's by cost_rel max(1, |cost|) (DAQP's is lower or equal: it solves the
# active set exactly); each row of G x <= h and the box kept within row_abs [N m, rad/s^2].
AGREEMENT = dict(x_rel=1e-2, cost_rel=1e-9, row_abs=1e-8)


def _daqp(P, q, G, h, lb, ub):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers warns on every status but solved
        solution = qpsolvers.solve_problem(qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub), solver="daqp")
    return (solution.x, True) if solution.found else (np.zeros_like(q), False)


def solve(qp: QP, solver: str) -> tuple[np.ndarray, bool]:
    """(x (n,), solved) of the condensed QP qp (NumPy arrays, no equalities) by `solver` of SOLVERS."""
    if solver == "daqp":
        return _daqp(qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub)
    solution = solve_reference(qp.P, qp.q, qp.G, qp.h, lb=qp.lb, ub=qp.ub)
    return solution.x, solution.status == Status.SOLVED
