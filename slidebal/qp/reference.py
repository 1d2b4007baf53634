"""`solve_reference`: the same QP through qpsolvers' Clarabel interface, in NumPy, one problem at a
time, returned as a `Solution` so it compares field by field with `solve_qp`.

Clarabel is itself an interior-point solver (homogeneous embedding, sparse LDL), with its own
infeasibility certificates; infinite entries of h, lb and ub are dropped before the call since the
stacked cone form has no infinite right-hand sides.
"""

import warnings

import clarabel
import numpy as np
import qpsolvers

from slidebal.qp.types import Solution, Status

_STATUS = {
    clarabel.SolverStatus.Solved: Status.SOLVED,
    clarabel.SolverStatus.AlmostSolved: Status.SOLVED,
    clarabel.SolverStatus.MaxIterations: Status.MAX_ITER,
    clarabel.SolverStatus.MaxTime: Status.MAX_ITER,
    clarabel.SolverStatus.PrimalInfeasible: Status.PRIMAL_INFEASIBLE,
    clarabel.SolverStatus.AlmostPrimalInfeasible: Status.PRIMAL_INFEASIBLE,
    clarabel.SolverStatus.DualInfeasible: Status.DUAL_INFEASIBLE,
    clarabel.SolverStatus.AlmostDualInfeasible: Status.DUAL_INFEASIBLE,
}


def _finite_rows(G, h):
    keep = np.isfinite(h)
    return G[keep], h[keep], keep


def solve_reference(P, q, G=None, h=None, A=None, b=None, lb=None, ub=None, **clarabel_options) -> Solution:
    """Solve with Clarabel via qpsolvers.solve_problem; statuses mapped to types.Status."""
    P, q = np.asarray(P, float), np.asarray(q, float)
    n = q.shape[0]
    G = np.zeros((0, n)) if G is None else np.asarray(G, float)
    h = np.zeros(0) if h is None else np.asarray(h, float)
    A = np.zeros((0, n)) if A is None else np.asarray(A, float)
    b = np.zeros(0) if b is None else np.asarray(b, float)
    lb = np.full(n, -np.inf) if lb is None else np.asarray(lb, float)
    ub = np.full(n, np.inf) if ub is None else np.asarray(ub, float)
    # bounds go in as rows of G so that infinite ones can be dropped like infinite entries of h
    eye = np.eye(n)
    G_all = np.vstack([G, -eye, eye])
    G_kept, h_kept, kept = _finite_rows(G_all, np.concatenate([h, -lb, ub]))
    problem = qpsolvers.Problem(P, q, G_kept if len(h_kept) else None, h_kept if len(h_kept) else None,
                                A if len(b) else None, b if len(b) else None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers warns on every status but Solved
        result = qpsolvers.solve_problem(problem, solver="clarabel", **clarabel_options)
    status = _STATUS.get(result.extras.get("status"), Status.NUMERICAL_ERROR)
    x = np.nan_to_num(np.asarray(result.x, float)) if result.x is not None else np.zeros(n)
    z_all = np.zeros(len(kept))
    if result.z is not None and len(result.z):
        z_all[kept] = result.z
    m = G.shape[0]
    z, z_box = z_all[:m], z_all[m + n:] - z_all[m:m + n]
    y = np.asarray(result.y, float) if result.y is not None and len(b) else np.zeros(len(b))
    violations = np.concatenate([np.where(np.isfinite(h), G @ x - h, 0.0), np.abs(A @ x - b), lb - x, x - ub])
    stationarity = P @ x + q + G.T @ z + A.T @ y + z_box
    return Solution(
        x=x, z=z, y=y, z_box=z_box, iterations=np.int32(-1),  # qpsolvers does not report it
        primal_residual=np.max(np.maximum(violations, 0.0), initial=0.0),
        dual_residual=np.max(np.abs(stationarity), initial=0.0),
        converged=np.bool_(status == Status.SOLVED), status=np.int32(status),
        elastic_slack=np.float64(0.0),
    )
