"""Dense batched QP solver: an infeasible-start primal-dual interior-point method with
Mehrotra's predictor-corrector, in pure JAX.

Why this method. The hot use is one small QP (n ~ 12, ~50 inequality rows) per instance per
control step for thousands of instances on a GPU. An interior-point method takes a nearly
problem-independent number of iterations (about 8-15 here), each a fixed-shape dense linear
algebra step, so a batch stays in lockstep and nothing depends on the data's active set (an
active-set method would branch per instance; a first-order method such as ADMM needs hundreds
of iterations for 1e-6 accuracy). Mehrotra's predictor-corrector reuses one Cholesky factor
for two solves and roughly halves the iteration count of a plain path-following method.

Each iteration (see kkt.py): row weights W = z / s, one Cholesky of the n x n reduced matrix
P + G^T W G + diag(bound weights) (bounds are diagonal terms, never dense rows), equalities
through the Schur complement, a predictor and a corrector solve, one common step length for
primal and dual (the QP couples them through P). The problem is equilibrated first
(scaling.py) so tolerances are relative and the defaults work across scales.

Termination, tested on each iterate (relative to the problem's scale):
- SOLVED: primal residual, dual residual and complementarity s^T z all below tol;
- PRIMAL_INFEASIBLE: the multipliers, or their last Newton direction, approach a Farkas
  certificate, d^T z + b^T y < 0 and |C^T z + A^T y| <= tol_inf * |d^T z + b^T y| (on
  infeasible data the multipliers diverge, then stall, while the direction keeps pointing at
  the certificate);
- DUAL_INFEASIBLE: x, or its last direction, approaches a direction of unbounded descent,
  q^T x < 0 and |P x|, (C x)_+, |A x| <= tol_inf * |q^T x|;
- NUMERICAL_ERROR: a step produced a non-finite value (the last finite iterate is kept);
- MAX_ITER otherwise after max_iter iterations.
The loop is a lax.while_loop on "some member still running": under jax.vmap it runs until the
whole batch has stopped, and JAX's batching of while_loop freezes the members that stopped.

Elastic mode relaxes G x <= h to G x <= h + t, t >= 0, and adds penalty * sum(t) (an exact
penalty: for a penalty above the largest multiplier the solution is the unrelaxed one). t and
its multiplier w are eliminated row by row, so the reduced matrix keeps its size: the row
weight becomes 1 / (s / z + t / w).
"""

from functools import partial
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp

from slidebal.qp import kkt
from slidebal.qp.scaling import Scaling, equilibrate
from slidebal.qp.types import QP, Solution, Status

_RUNNING = -1
_STEP_TO_BOUNDARY = 0.99


class Iterate(NamedTuple):
    x: jnp.ndarray  # (n,)
    s: jnp.ndarray  # (M,) slacks of C x <= d (1 on absent rows)
    z: jnp.ndarray  # (M,) multipliers (0 on absent rows)
    y: jnp.ndarray  # (p,)
    t: Optional[jnp.ndarray]  # (m,) elastic relaxation of the G rows, None unless elastic
    w: Optional[jnp.ndarray]  # (m,) multipliers of t >= 0


class Residuals(NamedTuple):
    dual: jnp.ndarray  # (n,) P x + q + C^T z + A^T y
    primal: jnp.ndarray  # (M,) C x + s - d - [t; 0] on present rows
    equality: jnp.ndarray  # (p,) A x - b
    elastic: Optional[jnp.ndarray]  # (m,) z_G + w - penalty


class Problem(NamedTuple):
    """The scaled problem with the stacked inequalities C x <= d of kkt.py."""

    P: jnp.ndarray  # (n, n)
    q: jnp.ndarray  # (n,)
    G: jnp.ndarray  # (m, n)
    d: jnp.ndarray  # (M,) [h; -lb; ub], 0 on absent rows
    present: jnp.ndarray  # (M,) 1.0 where the row exists (finite bound), else 0.0
    A: jnp.ndarray  # (p, n)
    b: jnp.ndarray  # (p,)
    penalty: Optional[jnp.ndarray]  # (m,) elastic penalty per scaled row, None unless elastic


class Options(NamedTuple):
    tol: float
    tol_inf: float
    regularization: float  # delta
    ruiz_passes: int
    scale_cost: bool


def resolve_options(dtype, tol=None, tol_inf=None, regularization=None, ruiz_passes=None,
                    scale_cost=None) -> Options:
    """The solvers' options with None replaced by the default of `dtype`: float64 tol 1e-8,
    tol_inf 1e-8, regularization 1e-9; float32 tol 1e-5, tol_inf 1e-4 (the certificates of
    infeasibility stall near 1e-5), regularization 1e-5; both 3 Ruiz passes and cost scaling
    (scaling.py; a problem already in sensible units may solve better without, see
    episode.QP_OPTIONS)."""
    wide = jnp.finfo(dtype).bits == 64
    defaults = Options(1e-8, 1e-8, 1e-9, 3, True) if wide else Options(1e-5, 1e-4, 1e-5, 3, True)
    given = Options(tol, tol_inf, regularization, ruiz_passes, scale_cost)
    return Options(*(d if g is None else g for g, d in zip(given, defaults)))


def _pad_to_rows(v_G, n):  # (m, ...) -> (M, ...) zeros on the bound rows (fixed.py's batch axis trailing)
    return jnp.concatenate([v_G, jnp.zeros((2 * n,) + v_G.shape[1:], v_G.dtype)])


def _residuals(pr: Problem, it: Iterate) -> Residuals:
    m, n = pr.G.shape
    primal = kkt.stack_apply(pr.G, it.x) + it.s - pr.d
    if it.t is not None:
        primal = primal - _pad_to_rows(it.t, n)
    return Residuals(
        dual=pr.P @ it.x + pr.q + kkt.stack_transpose(pr.G, it.z) + it.y @ pr.A,
        primal=pr.present * primal,
        equality=pr.A @ it.x - pr.b,
        elastic=None if it.t is None else it.z[:m] + it.w - pr.penalty,
    )


def _weights(pr: Problem, it: Iterate, delta):
    """(W, e) of (M,): row weights W = z e with e = 1 / (s + delta z + z t / w) (t = 0 without
    elastic); the regularization delta caps W at 1 / delta."""
    n = pr.q.shape[0]
    denominator = it.s + delta * it.z
    if it.t is not None:
        denominator = denominator + it.z * _pad_to_rows(it.t / it.w, n)
    e = pr.present / denominator
    return it.z * e, e


def _direction(pr, it, res, f, W, e, r_c, r_ct) -> Iterate:
    """Newton direction for complementarity targets s z + (z ds + s dz) = s z + r_c (M,) and,
    in elastic mode, t w + (w dt + t dw) = t w + r_ct (m,)."""
    m, n = pr.G.shape
    Wr = W * res.primal + e * r_c  # (M,) the eliminated rows' right-hand side, times W
    if it.t is not None:
        Wr = Wr - W * _pad_to_rows((r_ct + it.t * res.elastic) / it.w, n)
    dx, dy = kkt.solve(f, -res.dual - kkt.stack_transpose(pr.G, Wr), -res.equality)
    C_dx = kkt.stack_apply(pr.G, dx)  # (M,)
    dz = W * C_dx + Wr
    ds = -res.primal - C_dx
    if it.t is None:
        return Iterate(dx, pr.present * ds, dz, dy, None, None)
    dt = (r_ct + it.t * res.elastic + it.t * dz[:m]) / it.w
    dw = -res.elastic - dz[:m]
    return Iterate(dx, pr.present * (ds + _pad_to_rows(dt, n)), dz, dy, dt, dw)


def _positive_pairs(it: Iterate):  # the (slack, multiplier) pairs kept strictly positive
    pairs = [(it.s, it.z)]
    if it.t is not None:
        pairs.append((it.t, it.w))
    return pairs


def _step_ratio(v, dv):
    """Elementwise: the largest a with v + a dv >= 0 (inf where dv >= 0)."""
    negative = dv < 0
    return jnp.where(negative, -v / jnp.where(negative, dv, -1.0), jnp.inf)


def _max_step(it: Iterate, d: Iterate):
    """Largest alpha in [0, 1] keeping every slack and multiplier of it + alpha d nonnegative."""
    ratios = [jnp.min(_step_ratio(v, dv), initial=jnp.inf)
              for pair, dpair in zip(_positive_pairs(it), _positive_pairs(d))
              for v, dv in zip(pair, dpair)]
    return jnp.minimum(1.0, jnp.min(jnp.stack(ratios)))


def _complementarity(it: Iterate):  # () sum of s z (+ t w)
    return sum(jnp.vdot(u, v) for u, v in _positive_pairs(it))


def _pair_count(pr: Problem):
    return jnp.maximum(jnp.sum(pr.present) + (0 if pr.penalty is None else pr.penalty.shape[0]), 1.0)


def _axpy(alpha, d: Iterate, it: Iterate) -> Iterate:
    return jax.tree.map(lambda v, dv: v + alpha * dv, it, d)


def _mehrotra_step(pr: Problem, it: Iterate, res: Residuals, delta):
    """(next iterate, the Newton direction taken)."""
    W, e = _weights(pr, it, delta)
    f = kkt.factor(pr.P, pr.G, pr.A, W, delta, delta)
    mu = _complementarity(it) / _pair_count(pr)
    tw = None if it.t is None else it.t * it.w
    affine = _direction(pr, it, res, f, W, e, -it.s * it.z, None if tw is None else -tw)
    alpha = _max_step(it, affine)
    mu_affine = _complementarity(_axpy(alpha, affine, it)) / _pair_count(pr)
    sigma_mu = jnp.clip(mu_affine / mu, 0.0, 1.0) ** 3 * mu
    corrected = _direction(
        pr, it, res, f, W, e,
        pr.present * (sigma_mu - it.s * it.z - affine.s * affine.z),
        None if tw is None else sigma_mu - tw - affine.t * affine.w)
    alpha = jnp.minimum(1.0, _STEP_TO_BOUNDARY * _max_step(it, corrected))
    return _axpy(alpha, corrected, it), corrected


def _shift_positive(v, present):
    """Mehrotra-style start: v unchanged if all present entries are > 0, else v + 1 - min(v)."""
    lowest = jnp.min(jnp.where(present > 0, v, jnp.inf), initial=jnp.inf)
    return jnp.where(lowest > 0, v, v + 1.0 - lowest)


def _initial_iterate(pr: Problem, delta, elastic, warm_x, warm_z) -> Iterate:
    """The minimizer of 1/2 x^T P x + q^T x + 1/2 |C x - d|^2 over A x = b, with s = d - C x and
    z = -s, both shifted positive (CVXOPT's start); a warm start replaces x and z_G. Elastic rows
    start centred with no residual in z + w = penalty."""
    m, n = pr.G.shape
    f = kkt.factor(pr.P, pr.G, pr.A, pr.present, delta, delta)
    x, y = kkt.solve(f, -pr.q + kkt.stack_transpose(pr.G, pr.present * pr.d), pr.b)
    x = x if warm_x is None else warm_x
    s = pr.d - kkt.stack_apply(pr.G, x)
    z = -s if warm_z is None else jnp.concatenate([warm_z, -s[m:]])
    absent = 1.0 - pr.present
    s = pr.present * _shift_positive(s, pr.present) + absent
    z = pr.present * _shift_positive(z, pr.present)
    if not elastic:
        return Iterate(x, s, z, y, None, None)
    # on G rows: z <= penalty / 2, w = penalty - z (no elastic dual residual), t w = mean s z
    z = z.at[:m].set(jnp.minimum(z[:m], 0.5 * pr.penalty))
    w = pr.penalty - z[:m]
    t = jnp.vdot(s, z) / _pair_count(pr) / w
    return Iterate(x, s, z, y, t, w)


def _inf_norm(v):
    return jnp.max(jnp.abs(v), initial=0.0)


def _farkas(pr: Problem, z, y, tol_inf):
    """Whether (z >= 0, y) certifies C x <= d, A x = b infeasible: d^T z + b^T y < 0 and
    |C^T z + A^T y| <= tol_inf |d^T z + b^T y|."""
    certificate = jnp.vdot(pr.d, z) + jnp.vdot(pr.b, y)
    return (certificate < 0) & (_inf_norm(kkt.stack_transpose(pr.G, z) + y @ pr.A) <= -tol_inf * certificate)


def _unbounded(pr: Problem, x, tol_inf):
    """Whether x is a direction of unbounded descent: q^T x < 0 and P x, (C x)_+ (present rows),
    A x all below tol_inf |q^T x|."""
    descent = jnp.vdot(pr.q, x)
    violation = jnp.maximum(jnp.max(jnp.maximum(pr.present * kkt.stack_apply(pr.G, x), 0.0), initial=0.0),
                            jnp.maximum(_inf_norm(pr.P @ x), _inf_norm(pr.A @ x)))
    return (descent < 0) & (violation <= -tol_inf * descent)


def _classify(pr: Problem, it: Iterate, res: Residuals, step: Iterate, tol, tol_inf):
    """The Status of an iterate, _RUNNING if none applies yet (module docstring). The
    certificates are tested on the iterate and on the last Newton direction `step`, which
    points at them once the iterates stall on infeasible data."""
    Px, Cx = pr.P @ it.x, pr.present * kkt.stack_apply(pr.G, it.x)
    Ax, CTz, ATy = pr.A @ it.x, kkt.stack_transpose(pr.G, it.z), it.y @ pr.A
    objective = 0.5 * jnp.vdot(it.x, Px) + jnp.vdot(pr.q, it.x)
    primal_scale = 1.0 + jnp.max(jnp.stack([_inf_norm(pr.d), _inf_norm(Cx), _inf_norm(pr.b), _inf_norm(Ax)]))
    dual_scale = 1.0 + jnp.max(jnp.stack([_inf_norm(pr.q), _inf_norm(Px), _inf_norm(CTz), _inf_norm(ATy)]))
    dual_residual = _inf_norm(res.dual)
    if it.t is not None:
        objective = objective + jnp.vdot(pr.penalty, it.t)
        dual_residual = jnp.maximum(dual_residual, _inf_norm(res.elastic) / (1.0 + _inf_norm(pr.penalty)))
    solved = ((jnp.maximum(_inf_norm(res.primal), _inf_norm(res.equality)) <= tol * primal_scale)
              & (dual_residual <= tol * dual_scale)
              & (_complementarity(it) <= tol * (1.0 + jnp.abs(objective))))
    primal_infeasible = (it.t is None) & (_farkas(pr, it.z, it.y, tol_inf)
                                          | _farkas(pr, jnp.maximum(step.z, 0.0), step.y, tol_inf))
    dual_infeasible = _unbounded(pr, it.x, tol_inf) | _unbounded(pr, step.x, tol_inf)
    return jnp.select([solved, primal_infeasible, dual_infeasible],
                      [Status.SOLVED, Status.PRIMAL_INFEASIBLE, Status.DUAL_INFEASIBLE], _RUNNING)


def _all_finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(tree)]))


def _interior_point(pr: Problem, it: Iterate, max_iter, tol, tol_inf, delta):
    """Iterate from `it` until a status applies: (last iterate, its residuals, iterations, status)."""

    def keep_going(carry):
        _, _, k, status = carry
        return (status == _RUNNING) & (k < max_iter)

    def iteration(carry):
        it, res, k, _ = carry
        new, step = _mehrotra_step(pr, it, res, delta)
        new_res = _residuals(pr, new)
        finite = _all_finite((new, new_res, step))
        it, res = jax.tree.map(lambda a, b: jnp.where(finite, a, b), (new, new_res), (it, res))
        status = jnp.where(finite, _classify(pr, it, res, step, tol, tol_inf), Status.NUMERICAL_ERROR)
        return it, res, k + 1, status

    res = _residuals(pr, it)
    no_step = jax.tree.map(jnp.zeros_like, it)
    carry = (it, res, jnp.zeros((), jnp.int32), _classify(pr, it, res, no_step, tol, tol_inf))
    it, res, k, status = jax.lax.while_loop(keep_going, iteration, carry)
    return it, res, k, jnp.where(status == _RUNNING, Status.MAX_ITER, status).astype(jnp.int32)


def _unscale(qp: QP, scaled: Iterate, sc: Scaling, k, status) -> Solution:
    """The Solution in the caller's units, with residuals measured on the caller's problem."""
    m, n = qp.G.shape
    x = sc.cols * scaled.x
    z_all = scaled.z / sc.cost
    z = sc.rows_G * z_all[:m]
    z_box = (z_all[m + n:] - z_all[m:m + n]) / sc.cols
    y = sc.rows_A * scaled.y / sc.cost
    t = jnp.zeros(m, x.dtype) if scaled.t is None else scaled.t / sc.rows_G
    G_excess = jnp.where(jnp.isfinite(qp.h), qp.G @ x - qp.h - t, 0.0)
    violations = jnp.concatenate([G_excess, jnp.abs(qp.A @ x - qp.b), qp.lb - x, x - qp.ub])
    stationarity = qp.P @ x + qp.q + z @ qp.G + y @ qp.A + z_box
    return Solution(
        x=x, z=z, y=y, z_box=z_box, iterations=k,
        primal_residual=jnp.max(jnp.maximum(violations, 0.0), initial=0.0),
        dual_residual=jnp.max(jnp.abs(stationarity)),
        converged=status == Status.SOLVED, status=status,
        elastic_slack=jnp.max(t, initial=0.0),
    )


@partial(jax.jit, static_argnames=("elastic", "ruiz_passes", "scale_cost"))
def _solve_one(qp: QP, warm_x, warm_z, max_iter, tol, tol_inf, delta, penalty, elastic, ruiz_passes, scale_cost):
    scaled, sc = equilibrate(qp, ruiz_passes, scale_cost)
    m, n = qp.G.shape
    d = jnp.concatenate([scaled.h, -scaled.lb, scaled.ub])  # (M,)
    present = jnp.isfinite(d)
    pr = Problem(
        P=scaled.P, q=scaled.q, G=scaled.G, d=jnp.where(present, d, 0.0),
        present=present.astype(d.dtype), A=scaled.A, b=scaled.b,
        penalty=(sc.cost * penalty / sc.rows_G) if elastic else None)
    start = _initial_iterate(pr, delta, elastic,
                             None if warm_x is None else warm_x / sc.cols,
                             None if warm_z is None else warm_z * sc.cost / sc.rows_G)
    it, _, k, status = _interior_point(pr, start, max_iter, tol, tol_inf, delta)
    return _unscale(qp, it, sc, k, status)
