"""Independent checks of a QP solution in NumPy float64: the relative violation of each KKT
condition and the objective. Used by the tests; handy for validating any `Solution`."""

import numpy as np

from slidebal.qp.types import QP


def objective(qp: QP, x) -> float:
    """1/2 x^T P x + q^T x."""
    x = np.asarray(x, float)
    return float(0.5 * x @ np.asarray(qp.P, float) @ x + np.asarray(qp.q, float) @ x)


def kkt_errors(qp: QP, sol) -> dict[str, float]:
    """Violations of stationarity, primal feasibility (G, A, bounds), dual feasibility (z >= 0)
    and complementarity, each divided by 1 + the largest term of its condition."""
    P, q, G, h, A, b, lb, ub = [None if a is None else np.asarray(a, float) for a in qp]
    n = q.shape[0]
    G, h = (np.zeros((0, n)), np.zeros(0)) if G is None else (G, h)
    A, b = (np.zeros((0, n)), np.zeros(0)) if A is None else (A, b)
    lb = np.full(n, -np.inf) if lb is None else lb
    ub = np.full(n, np.inf) if ub is None else ub
    x, z, y, z_box = [np.asarray(v, float) for v in (sol.x, sol.z, sol.y, sol.z_box)]
    largest = lambda v: np.max(np.abs(v[np.isfinite(v)]), initial=0.0)  # noqa: E731

    terms = [P @ x, q, G.T @ z, A.T @ y, z_box]
    dual_scale = 1.0 + max(largest(t) for t in terms)
    primal_scale = 1.0 + max(largest(v) for v in (h, b, lb, ub, x))
    slacks = np.concatenate([h - G @ x, x - lb, ub - x])  # (m + 2n,) >= 0, inf where absent
    z_lower, z_upper = np.maximum(-z_box, 0.0), np.maximum(z_box, 0.0)
    multipliers = np.concatenate([z, z_lower, z_upper])
    present = np.isfinite(slacks)
    return {
        "stationarity": largest(sum(terms)) / dual_scale,
        "primal": max(np.max(-slacks[present], initial=0.0), largest(A @ x - b)) / primal_scale,
        "dual": max(np.max(-z, initial=0.0), 0.0) / dual_scale,
        "complementarity": largest(multipliers[present] * slacks[present]) / (dual_scale * primal_scale),
        "absent_multipliers": largest(multipliers[~present]),
    }
