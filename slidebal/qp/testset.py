"""A varied set of small standard QPs (up to a few hundred variables and about a thousand
inequalities) for checking that `solve_qp`'s default options are robust beyond the controller
shape. Each problem is built from a seed in NumPy float64; the families follow common QP
benchmarks (Maros-Meszaros-like structure without its files): portfolio optimization, box-
constrained least squares, lasso, support vector machines, LPs with a tiny or zero P, model
predictive control, problems mixing equalities, inequalities and bounds, degenerate data and
badly scaled data.
"""

import numpy as np

from slidebal.qp.random_qp import random_qp
from slidebal.qp.types import QP


def portfolio(rng, n=120, factors=10, gamma=1.0) -> QP:
    """Long-only mean-variance portfolio: factor-model covariance, budget, position cap."""
    F = rng.standard_normal((n, factors)) * 0.3
    P = 2 * gamma * (F @ F.T + np.diag(rng.uniform(0.01, 0.1, n)))
    return QP(P, -rng.uniform(0.0, 0.2, n), A=np.ones((1, n)), b=np.ones(1),
              lb=np.zeros(n), ub=np.full(n, 0.05))


def box_least_squares(rng, n=100, rows=150) -> QP:
    """min |M x - y|^2 over -1 <= x <= 1 with y out of reach, so many bounds are active."""
    M = rng.standard_normal((rows, n))
    y = M @ (2 * rng.standard_normal(n))
    return QP(2 * M.T @ M, -2 * M.T @ y, lb=-np.ones(n), ub=np.ones(n))


def lasso(rng, features=60, rows=40, weight=0.5) -> QP:
    """min |M x - y|^2 + weight 1^T u over -u <= x <= u: variables (x, u), singular P."""
    M = rng.standard_normal((rows, features))
    y = M @ (rng.standard_normal(features) * (rng.uniform(size=features) < 0.2)) + 0.1 * rng.standard_normal(rows)
    k = features
    P = np.zeros((2 * k, 2 * k))
    P[:k, :k] = 2 * M.T @ M
    q = np.concatenate([-2 * M.T @ y, weight * np.ones(k)])
    eye = np.eye(k)
    return QP(P, q, G=np.block([[eye, -eye], [-eye, -eye]]), h=np.zeros(2 * k))


def svm(rng, features=10, points=100, C=1.0) -> QP:
    """Soft-margin SVM: min 1/2 |w|^2 + C 1^T t s.t. l_i (w^T a_i + c) >= 1 - t_i, t >= 0;
    variables (w, c, t): P is zero on c and t."""
    labels = np.where(rng.uniform(size=points) < 0.5, -1.0, 1.0)
    a = rng.standard_normal((points, features)) + 0.7 * labels[:, None]
    n = features + 1 + points
    P = np.zeros((n, n))
    P[:features, :features] = np.eye(features)
    q = np.concatenate([np.zeros(features + 1), C * np.ones(points)])
    G = np.hstack([-labels[:, None] * a, -labels[:, None], -np.eye(points)])
    lb = np.concatenate([np.full(features + 1, -np.inf), np.zeros(points)])
    return QP(P, q, G=G, h=-np.ones(points), lb=lb)


def lp(rng, n=60, m=120, tiny=0.0) -> QP:
    """A feasible, bounded LP (P = tiny I): random rows around a feasible point, box bounds."""
    qp = random_qp(rng, n, m)
    return qp._replace(P=tiny * np.eye(n), q=rng.standard_normal(n))


def mpc(rng, horizon=30) -> QP:
    """Condensed MPC of a double integrator: inputs over the horizon, |u| <= 1, position and
    velocity limits as dense rows of G (the controller's shape, larger)."""
    dt = 0.1
    Ad, Bd = np.array([[1.0, dt], [0.0, 1.0]]), np.array([0.5 * dt**2, dt])
    x0 = np.array([rng.uniform(-5, 5), rng.uniform(-1, 1)])
    # states x_k = Ad^k x0 + sum_j Ad^(k-1-j) Bd u_j, k = 1..horizon
    powers = [np.linalg.matrix_power(Ad, k) for k in range(horizon + 1)]
    S = np.zeros((2 * horizon, horizon))
    for k in range(1, horizon + 1):
        for j in range(k):
            S[2 * (k - 1):2 * k, j] = powers[k - 1 - j] @ Bd
    free = np.concatenate([powers[k] @ x0 for k in range(1, horizon + 1)])
    Q = np.kron(np.eye(horizon), np.diag([10.0, 1.0]))
    P = S.T @ Q @ S + 0.1 * np.eye(horizon)
    q = S.T @ Q @ free
    limits = np.tile([6.0, 1.5], horizon)
    G = np.vstack([S, -S])
    h = np.concatenate([limits - free, limits + free])
    return QP(P, q, G=G, h=h, lb=-np.ones(horizon), ub=np.ones(horizon))


def mixed(rng, n=80, m=200, p=20) -> QP:
    """Equalities, inequalities and bounds together."""
    return random_qp(rng, n, m, p)


def large(rng, n=200, m=1000) -> QP:
    """The largest of the set: 200 variables, 1000 inequality rows, bounds."""
    return random_qp(rng, n, m)


def degenerate(rng, n=40, m=60) -> QP:
    """Rank-deficient P, every inequality duplicated, a duplicated equality row."""
    qp = random_qp(rng, n, m, p=3, rank=5, eps=0.0)
    return qp._replace(G=np.vstack([qp.G, qp.G]), h=np.concatenate([qp.h, qp.h]),
                       A=np.vstack([qp.A, qp.A[:1]]), b=np.concatenate([qp.b, qp.b[:1]]))


def badly_scaled(rng, n=50, m=100, p=5) -> QP:
    """A mixed problem with variables and rows rescaled by factors in [1e-3, 1e3]."""
    P, q, G, h, A, b, lb, ub = random_qp(rng, n, m, p)
    cols = 10.0 ** rng.uniform(-3, 3, n)  # x_original = cols * x_new
    rows_G, rows_A = 10.0 ** rng.uniform(-3, 3, m), 10.0 ** rng.uniform(-3, 3, p)
    return QP(cols[:, None] * P * cols, cols * q, rows_G[:, None] * G * cols, rows_G * h,
              rows_A[:, None] * A * cols, rows_A * b, lb / cols, ub / cols)


FAMILIES = {
    "portfolio": portfolio, "box_least_squares": box_least_squares, "lasso": lasso, "svm": svm,
    "lp": lp, "lp_tiny_P": lambda rng: lp(rng, tiny=1e-6), "mpc": mpc, "mixed": mixed,
    "large": large, "degenerate": degenerate, "badly_scaled": badly_scaled,
}


def problems(seed: int = 0) -> dict[str, QP]:
    """One problem of every family, named by family."""
    return {name: make(np.random.default_rng([seed, i])) for i, (name, make) in enumerate(FAMILIES.items())}
