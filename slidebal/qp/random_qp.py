"""Random convex QPs that are feasible by construction, for the benchmark and the tests.

Construction: P = L L^T / n + eps I (or of a given rank), a point x_feas, h = G x_feas + margin with
margin > 0, b = A x_feas, bounds x_feas -/+ a positive width. q is large enough that the
unconstrained minimizer lies outside the feasible set, so constraints are active at the solution.
"""

import numpy as np

from slidebal.qp.types import QP


def random_qp(rng: np.random.Generator, n: int, m: int, p: int = 0, *, batch: tuple = (),
              rank: int | None = None, bounds: bool = True, eps: float = 1e-2) -> QP:
    """A feasible convex QP with leading axes `batch`: P (*batch, n, n), G (*batch, m, n), ...;
    `rank` < n makes P singular (eps must then be 0), bounds=False leaves lb, ub None."""
    rank = n if rank is None else rank
    L = rng.standard_normal((*batch, n, rank))
    P = L @ np.swapaxes(L, -1, -2) / n + eps * np.eye(n)
    q = 3.0 * rng.standard_normal((*batch, n))
    x_feas = rng.standard_normal((*batch, n))
    G = rng.standard_normal((*batch, m, n))
    h = np.einsum("...ij,...j->...i", G, x_feas) + rng.uniform(0.1, 1.0, (*batch, m))
    A = rng.standard_normal((*batch, p, n)) if p else None
    b = np.einsum("...ij,...j->...i", A, x_feas) if p else None
    width = rng.uniform(0.5, 1.5, (*batch, 2, n)) if bounds else None
    lb, ub = (x_feas - width[..., 0, :], x_feas + width[..., 1, :]) if bounds else (None, None)
    return QP(P, q, G, h, A, b, lb, ub)


def controller_qps(rng: np.random.Generator, batch: int, dtype="float64") -> QP:
    """`batch` QPs of the condensed controller shape the QP benchmark is specified on: n = 12, 29
    rows of G, 24 bounds, no equalities (the controller's QP has since grown friction and swing-sole
    rows, 48 rows of G: qp_problem.py; `bench --problems episode` solves those)."""
    qp = random_qp(rng, n=12, m=29, batch=(batch,))
    return QP(*[None if a is None else a.astype(dtype) for a in qp])
