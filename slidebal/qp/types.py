"""The data of a dense QP and of its solution, as pytrees of arrays.

The problem, in qpsolvers' names and argument order::

    minimize    1/2 x^T P x + q^T x
    subject to  G x <= h,   A x = b,   lb <= x <= ub

Any block may be None (absent). Shapes: P (n, n), q (n,), G (m, n), h (m,), A (p, n), b (p,),
lb and ub (n,); entries of h, lb, ub may be infinite (that row or bound is then absent). Every
array may carry the same leading batch axes.
"""

import enum
from typing import NamedTuple, Optional

import jax


class Status(enum.IntEnum):
    """How a solve ended; stored in ``Solution.status`` as an integer array."""

    SOLVED = 0
    MAX_ITER = 1
    PRIMAL_INFEASIBLE = 2
    DUAL_INFEASIBLE = 3
    NUMERICAL_ERROR = 4


class QP(NamedTuple):
    """A dense QP; ``solve_qp(*qp)`` and ``solve_reference(*qp)`` solve it."""

    P: jax.Array  # (n, n) symmetric positive semidefinite
    q: jax.Array  # (n,)
    G: Optional[jax.Array] = None  # (m, n)
    h: Optional[jax.Array] = None  # (m,)
    A: Optional[jax.Array] = None  # (p, n)
    b: Optional[jax.Array] = None  # (p,)
    lb: Optional[jax.Array] = None  # (n,)
    ub: Optional[jax.Array] = None  # (n,)


class Solution(NamedTuple):
    """A solution with the multipliers of qpsolvers' sign convention.

    Stationarity reads ``P x + q + G^T z + A^T y + z_box = 0`` with ``z >= 0`` and ``z_box`` the
    upper-bound multiplier minus the lower-bound one. Absent blocks give empty ``z`` or ``y``;
    ``z_box`` is zero without bounds. ``x`` is finite whatever the status.
    """

    x: jax.Array  # (n,) primal solution
    z: jax.Array  # (m,) multipliers of G x <= h
    y: jax.Array  # (p,) multipliers of A x = b
    z_box: jax.Array  # (n,) multipliers of lb <= x <= ub
    iterations: jax.Array  # () int
    primal_residual: jax.Array  # () max violation of G x <= h (+ elastic slack), A x = b, bounds
    dual_residual: jax.Array  # () max |P x + q + G^T z + A^T y + z_box|
    converged: jax.Array  # () bool, status == SOLVED
    status: jax.Array  # () int, a Status
    elastic_slack: jax.Array  # () largest relaxation t_i of G x <= h + t (0 unless elastic)
