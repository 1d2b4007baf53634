"""`solve_qp`: the public entry to the interior-point solver (ipm.py), with dtype handling,
per-dtype default tolerances and batching over leading axes.

Batching: an argument with more dimensions than its core shape (P, G, A: 2; q, h, b, lb, ub and
the warm start: 1) carries the leading batch axes, given by q; arguments without them are shared
by the whole batch. `solve_qp` maps over those axes with jax.vmap, so `solve_qp(P, q, G, h)`
with P (B, n, n), q (B, n), G (m, n), h (B, m) solves B problems with one G. Calling
`jax.vmap(solve_qp)` yourself works just as well.
"""

import jax
import jax.numpy as jnp

from slidebal.qp.ipm import _solve_one, resolve_options
from slidebal.qp.scaling import standard_form
from slidebal.qp.types import Solution

_CORE_NDIM = {"P": 2, "q": 1, "G": 2, "h": 1, "A": 2, "b": 1, "lb": 1, "ub": 1, "x0": 1, "z0": 1}


def _dtype(arrays):
    dtype = jnp.result_type(*[a for a in arrays if a is not None])
    return dtype if jnp.issubdtype(dtype, jnp.floating) else jnp.result_type(float)


def solve_qp(P, q, G=None, h=None, A=None, b=None, lb=None, ub=None, *,
             max_iter=100, tol=None, tol_inf=None, regularization=None,
             elastic=False, penalty=1e4, warm_start=None, ruiz_passes=None, scale_cost=None) -> Solution:
    """Solve min 1/2 x^T P x + q^T x s.t. G x <= h, A x = b, lb <= x <= ub (types.py).

    Options:
      max_iter: iteration cap (each iteration: one Cholesky, two solves).
      tol: relative tolerance on residuals and complementarity; default 1e-8 (float64), 1e-5 (float32).
      tol_inf: tolerance of the infeasibility certificates; default 1e-8 (float64), 1e-4 (float32).
      regularization: delta of kkt.py and ipm.py; default 1e-9 (float64), 1e-5 (float32).
      elastic: relax G x <= h to G x <= h + t, t >= 0, at cost penalty * sum(t), so every problem
        with a bounded objective has a solution; `Solution.elastic_slack` reports max t.
      warm_start: (x0, z0) of shapes (n,), (m,), or None for the built-in starting point.
      ruiz_passes: column equilibration passes (scaling.py); default 3.
      scale_cost: scale P and q for O(1) multipliers (scaling.py); default on.
    The dtype follows the inputs. Jit-able (with the options static) and vmap-able.
    """
    names = ("P", "q", "G", "h", "A", "b", "lb", "ub", "x0", "z0")
    x0, z0 = (None, None) if warm_start is None else warm_start
    values = (P, q, G, h, A, b, lb, ub, x0, z0)
    dtype = _dtype(values)
    opt = resolve_options(dtype, tol, tol_inf, regularization, ruiz_passes, scale_cost)
    values = [None if v is None else jnp.asarray(v, dtype) for v in values]
    options = [jnp.asarray(o, dtype) for o in (opt.tol, opt.tol_inf, opt.regularization, penalty)]

    def solve_one(P, q, G, h, A, b, lb, ub, x0, z0):
        qp = standard_form(P, q, G, h, A, b, lb, ub, dtype)
        return _solve_one(qp, x0, z0, jnp.asarray(max_iter), *options,
                          elastic=elastic, ruiz_passes=opt.ruiz_passes, scale_cost=opt.scale_cost)

    batch_ndim = values[1].ndim - 1
    batched = [v is not None and v.ndim > _CORE_NDIM[name] for name, v in zip(names, values)]
    for _ in range(batch_ndim):
        solve_one = jax.vmap(solve_one, in_axes=[0 if flag else None for flag in batched])
    return solve_one(*values)
