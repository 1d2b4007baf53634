"""Standard form and equilibration of a dense QP, and the way back to the caller's units.

Standard form fills absent blocks so one code path serves every problem: G (0, n), A (0, n),
lb = -inf, ub = +inf. Equilibration makes the interior-point iterates scale-free:

- columns: a few Ruiz passes on the KKT matrix [[P, G^T, A^T], [G, 0, 0], [A, 0, 0]] give a
  diagonal D (x = D x_s) that brings every column's largest entry towards 1;
- rows: each row of G and A divided by its largest entry (R_G, R_A);
- cost: P and q multiplied by c = 1 / max(1, mean |diag P_s|, |q_s|_inf) so multipliers are O(1)
  (optional: c = 1 without it).

Scaled data: P_s = c D P D, q_s = c D q, G_s = R_G G D, h_s = R_G h, A_s = R_A A D, b_s = R_A b,
lb_s = lb / D, ub_s = ub / D. Unscaling: x = D x_s, z = R_G z_s / c, y = R_A y_s / c,
z_box = z_box_s / (c D).
"""

from typing import NamedTuple

import jax.numpy as jnp

from slidebal.qp.types import QP


class Scaling(NamedTuple):
    cols: jnp.ndarray  # (n,) D
    rows_G: jnp.ndarray  # (m,) R_G
    rows_A: jnp.ndarray  # (p,) R_A
    cost: jnp.ndarray  # () c


def standard_form(P, q, G, h, A, b, lb, ub, dtype) -> QP:
    """All eight blocks as arrays of `dtype`, absent ones filled with empty or infinite data."""
    n = q.shape[-1]
    as_array = lambda a, fill_shape, fill: (  # noqa: E731
        jnp.full(fill_shape, fill, dtype) if a is None else jnp.asarray(a, dtype))
    return QP(
        P=as_array(P, (n, n), 0.0), q=jnp.asarray(q, dtype),
        G=as_array(G, (0, n), 0.0), h=as_array(h, (0,), 0.0),
        A=as_array(A, (0, n), 0.0), b=as_array(b, (0,), 0.0),
        lb=as_array(lb, (n,), -jnp.inf), ub=as_array(ub, (n,), jnp.inf),
    )


def _inverse_sqrt_norm(column_max):  # (k,) -> (k,) 1/sqrt(max), 1 where a column is all zero
    return jnp.where(column_max > 0, 1.0 / jnp.sqrt(jnp.where(column_max > 0, column_max, 1.0)), 1.0)


def _row_max(M):  # (k, n) -> (k,) largest |entry| of each row, 1 for zero rows
    largest = jnp.max(jnp.abs(M), axis=1, initial=0.0)
    return jnp.where(largest > 0, largest, 1.0)


def equilibrate(qp: QP, ruiz_passes: int, scale_cost: bool = True) -> tuple[QP, Scaling]:
    """The scaled problem (module docstring) and the scaling that undoes it."""
    P, q, G, h, A, b, lb, ub = qp
    cols = jnp.ones_like(q)
    for _ in range(ruiz_passes):  # static, a handful: every pass is O(n^2 + (m + p) n)
        P_s, G_s, A_s = cols[:, None] * P * cols, G * cols, A * cols
        G_s, A_s = G_s / _row_max(G_s)[:, None], A_s / _row_max(A_s)[:, None]
        column_max = jnp.maximum(jnp.max(jnp.abs(P_s), axis=0),
                                 jnp.max(jnp.abs(jnp.concatenate([G_s, A_s])), axis=0, initial=0.0))
        cols = cols * _inverse_sqrt_norm(column_max)
    rows_G, rows_A = 1.0 / _row_max(G * cols), 1.0 / _row_max(A * cols)
    P_s, q_s = cols[:, None] * P * cols, cols * q
    cost = (1.0 / jnp.maximum(1.0, jnp.maximum(jnp.mean(jnp.abs(jnp.diag(P_s))), jnp.max(jnp.abs(q_s))))
            if scale_cost else jnp.ones((), P_s.dtype))
    scaled = QP(P=cost * P_s, q=cost * q_s,
                G=rows_G[:, None] * G * cols, h=rows_G * h,
                A=rows_A[:, None] * A * cols, b=rows_A * b,
                lb=lb / cols, ub=ub / cols)
    return scaled, Scaling(cols, rows_G, rows_A, cost)
