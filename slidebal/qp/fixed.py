"""`solve_qp_fixed`: the interior-point method of ipm.py for batches of inequality- and
box-constrained QPs, written batch-minor with a fixed iteration count so that XLA fuses it.

Why a second solver. Under jax.vmap, ipm.py's iteration is XLA's batched small linear algebra
on (B, ...) arrays: a batched 12 x 12 Cholesky, batched triangular solves and 29 x 12 products,
each its own kernel reading and writing the whole batch, and a while_loop that runs until the
slowest member converges. Here the batch axis is the LAST axis of every array (P (n, n, B),
G (m, n, B), x (n, B), ...) and the small dimensions are unrolled at trace time: the Cholesky
of the reduced matrix and both substitutions are Python loops over (B,) slices, the products
with G and P are elementwise products summed over a small leading axis. Every traced op is
then elementwise (or a short reduction) over contiguous batch entries, which XLA fuses into a
few loop kernels per iteration with coalesced memory access. The loop runs a fixed budget of
iterations with no per-member exit test (no member's convergence decides the batch's work); it
only ends early once an iteration has moved no member, after which every further iteration
would compute the same directions from the same iterates again (below), so the shortcut is
exact; and in a large batch, once few members still move, it carries on with those alone
(_iterate). The status is decided once, at the end, by ipm.py's own tests.

Scope: G x <= h and lb <= x <= ub (entries may be infinite: that row is absent), no equality
rows; P positive semidefinite (the regularization delta of ipm.py keeps the reduced matrix
definite). The iteration is ipm.py's: the same equilibration, starting point, Mehrotra
predictor-corrector, regularization, elastic mode and termination tests, so both solvers
agree to rounding where both converge.

Members that are done stop moving, though the batch computes on: a member stays at its first
iterate that passes the SOLVED test (in float32, iterating past convergence lets the dual
residual creep above tol again: of 8192 random controller QPs, 1.4% solved at some iteration
up to 20 were no longer solved at 20), and at its last finite iterate when a
step is non-finite (the step from that iterate is the same every time, so it stays there; the
status is then NUMERICAL_ERROR). `Solution.iterations` counts the steps a member took, as
solve_qp's does. pallas.py runs the same scaling, start and iterations in two GPU kernels, through
_solve's `solve`.
"""

from functools import partial, reduce

import jax
import jax.numpy as jnp

from slidebal.qp import ipm, unrolled
from slidebal.qp.scaling import Scaling, equilibrate
from slidebal.qp.solver import _dtype
from slidebal.qp.types import QP, Solution, Status

# _iterate's second phase: at most B / COMPACT members, for batches where that is COMPACT_LEAST or more
# (B >= 16384). On an H100 it paid at B 65536 (float32: 5.45 M solves/s against 4.48 M in one phase)
# and not at the basin sweep's 3362 (float64: its run as fast in one phase, and its compilation
# 8 s shorter); docs/benchmarks.md of commit cd071cf, "One phase or two".
COMPACT, COMPACT_LEAST = 4, 4096

# A pivot of the reduced matrix at most PIVOT_FLOOR machine epsilons of its diagonal entry drops its
# direction (unrolled.cholesky's floor) instead of making the step NaN. Near convergence the rows'
# weights reach 1 / delta (1e7-1e9 on the controller's unscaled QPs, whose P spans 0.2-3e4), and in
# float32 the reduced matrix formed from them loses its smallest pivots to rounding: of 500 cold
# controller QPs at perturbed episode states, 22 ended NUMERICAL_ERROR at delta 1e-7 without the
# floor, 3 with it (those 3: a non-finite cold start).
PIVOT_FLOOR = 10.0


def cholesky(H):
    """unrolled.cholesky of a reduced matrix H (n, n, ...) with the PIVOT_FLOOR of its dtype."""
    return unrolled.cholesky(H, floor=PIVOT_FLOOR * jnp.finfo(H[0][0].dtype).eps)

# Throughout: B the batch size (last axis), n variables, m rows of G, M = m + 2n stacked rows
# C x <= d of kkt.py (C = [G; -I; I], d = [h; -lb; ub]). ipm.Problem, ipm.Iterate and
# ipm.Residuals hold the same fields as in ipm.py, each with a trailing batch axis.


def _matvec(P, x):  # (k, n, B), (n, B) -> (k, B)
    return jnp.sum(P * x[None], axis=1)


def _stack_apply(G, x):  # (m, n, B), (n, B) -> (M, B) C x
    return jnp.concatenate([_matvec(G, x), -x, x])


def _stack_transpose(G, v):  # (m, n, B), (M, B) -> (n, B) C^T v
    m, n = G.shape[:2]
    return jnp.sum(G * v[:m, None], axis=0) - v[m:m + n] + v[m + n:]


def _cho_solve(factor, g):
    """H^-1 g (n, B) from unrolled.cholesky's factor of H."""
    return jnp.stack(unrolled.substitute(factor, g))


def _factor(pr: ipm.Problem, W, delta):
    """Factor of the reduced matrix H = P + G^T W_G G + diag(W_lb + W_ub + delta) (kkt.py) for
    row weights W (M, B)."""
    m, n = pr.G.shape[:2]
    # G^T W_G G as one reduction over G's rows, with W_i applied first (applied last, XLA hoists
    # the loop-invariant G_i G_i^T, an (m, n, n, B) array, out of the loop and reads it, 12 times
    # G, every iteration). Summed one row at a time instead, G's rows are slices that XLA:GPU
    # made, at the benchmark's size (B = 262144, float32), 28 kernels of their own in each pass
    # of the 63 (this way: 33, compiled for an H100, slidebal.qp.deviceless). H is not kept whole
    # behind an optimization_barrier: that cut a B = 65536 iteration from 30 kernels and 36.0 KB a
    # problem to 27 and 29.7 KB, yet ran no faster (H200, float32: 5.70 M solves/s against 5.92 M)
    WG = W[:m, None] * pr.G  # (m, n, B)
    H = pr.P + jnp.eye(n, dtype=pr.P.dtype)[:, :, None] * (W[m:m + n] + W[m + n:] + delta)  # (n, n, B)
    H = H + jnp.sum(WG[:, :, None] * pr.G[:, None, :], axis=0)
    return cholesky(H)


def _residuals(pr: ipm.Problem, it: ipm.Iterate) -> ipm.Residuals:
    """ipm._residuals, batch-minor."""
    m, n = pr.G.shape[:2]
    primal = _stack_apply(pr.G, it.x) + it.s - pr.d
    if it.t is not None:
        primal = primal - ipm._pad_to_rows(it.t, n)
    return ipm.Residuals(
        dual=_matvec(pr.P, it.x) + pr.q + _stack_transpose(pr.G, it.z),
        primal=pr.present * primal,
        equality=pr.b,  # (0, B): no equalities
        elastic=None if it.t is None else it.z[:m] + it.w - pr.penalty,
    )


def _direction(pr, it, res, factor, W, e, r_c, r_ct) -> ipm.Iterate:
    """ipm._direction, batch-minor and without equalities."""
    m, n = pr.G.shape[:2]
    Wr = W * res.primal + e * r_c  # (M, B)
    if it.t is not None:
        Wr = Wr - W * ipm._pad_to_rows((r_ct + it.t * res.elastic) / it.w, n)
    dx = _cho_solve(factor, -res.dual - _stack_transpose(pr.G, Wr))
    C_dx = _stack_apply(pr.G, dx)  # (M, B)
    dz = W * C_dx + Wr
    ds = -res.primal - C_dx
    if it.t is None:
        return ipm.Iterate(dx, pr.present * ds, dz, it.y, None, None)
    dt = (r_ct + it.t * res.elastic + it.t * dz[:m]) / it.w
    dw = -res.elastic - dz[:m]
    return ipm.Iterate(dx, pr.present * (ds + ipm._pad_to_rows(dt, n)), dz, it.y, dt, dw)


def _max_step(it: ipm.Iterate, d: ipm.Iterate):
    """(B,) largest alpha in [0, 1] keeping every slack and multiplier of it + alpha d >= 0."""
    ratios = [jnp.min(ipm._step_ratio(v, dv), axis=0)
              for pair, dpair in zip(ipm._positive_pairs(it), ipm._positive_pairs(d))
              for v, dv in zip(pair, dpair)]
    return jnp.minimum(1.0, reduce(jnp.minimum, ratios))


def _complementarity(it: ipm.Iterate):  # (B,) sum of s z (+ t w)
    return sum(jnp.sum(u * v, axis=0) for u, v in ipm._positive_pairs(it))


def _mehrotra_step(pr: ipm.Problem, pairs, it: ipm.Iterate, res: ipm.Residuals, delta):
    """ipm._mehrotra_step, batch-minor: (next iterate, the direction taken); pairs (B,) is
    ipm._pair_count."""
    W, e = ipm._weights(pr, it, delta)  # elementwise: (W, e) of (M, B)
    factor = _factor(pr, W, delta)
    mu = _complementarity(it) / pairs
    tw = None if it.t is None else it.t * it.w
    affine = _direction(pr, it, res, factor, W, e, -it.s * it.z, None if tw is None else -tw)
    alpha = _max_step(it, affine)
    mu_affine = _complementarity(ipm._axpy(alpha, affine, it)) / pairs
    sigma_mu = jnp.clip(mu_affine / mu, 0.0, 1.0) ** 3 * mu
    corrected = _direction(
        pr, it, res, factor, W, e,
        pr.present * (sigma_mu - it.s * it.z - affine.s * affine.z),
        None if tw is None else sigma_mu - tw - affine.t * affine.w)
    alpha = jnp.minimum(1.0, ipm._STEP_TO_BOUNDARY * _max_step(it, corrected))
    return ipm._axpy(alpha, corrected, it), corrected


def _inf_norm(v):  # (k, B) -> (B,)
    return jnp.max(jnp.abs(v), axis=0)


def _solved(pr: ipm.Problem, it: ipm.Iterate, res: ipm.Residuals, tol):
    """(B,) the SOLVED test of ipm._classify, batch-minor and without equalities."""
    Px, Cx, CTz = _matvec(pr.P, it.x), pr.present * _stack_apply(pr.G, it.x), _stack_transpose(pr.G, it.z)
    objective = jnp.sum(it.x * (0.5 * Px + pr.q), axis=0)
    primal_scale = 1.0 + jnp.maximum(_inf_norm(pr.d), _inf_norm(Cx))
    dual_scale = 1.0 + jnp.maximum(jnp.maximum(_inf_norm(pr.q), _inf_norm(Px)), _inf_norm(CTz))
    dual_residual = _inf_norm(res.dual)
    if it.t is not None:
        objective = objective + jnp.sum(pr.penalty * it.t, axis=0)
        dual_residual = jnp.maximum(dual_residual, _inf_norm(res.elastic) / (1.0 + _inf_norm(pr.penalty)))
    return ((_inf_norm(res.primal) <= tol * primal_scale)
            & (dual_residual <= tol * dual_scale)
            & (_complementarity(it) <= tol * (1.0 + jnp.abs(objective))))


def _finite(tree):  # (B,) whether every entry of a member is finite
    return reduce(jnp.logical_and, [jnp.all(jnp.isfinite(leaf), axis=tuple(range(leaf.ndim - 1)))
                                    for leaf in jax.tree.leaves(tree)])


def _shift_positive(v, present):
    """ipm._shift_positive, batch-minor, on (M, B)."""
    lowest = jnp.min(jnp.where(present > 0, v, jnp.inf), axis=0)
    return jnp.where(lowest > 0, v, v + 1.0 - lowest)


def _initial_iterate(pr: ipm.Problem, pairs, delta, elastic, warm_x, warm_z) -> ipm.Iterate:
    """ipm._initial_iterate, batch-minor and without equalities."""
    m, n = pr.G.shape[:2]
    if warm_x is None:
        x = _cho_solve(_factor(pr, pr.present, delta), -pr.q + _stack_transpose(pr.G, pr.present * pr.d))
    else:
        x = warm_x
    s = pr.d - _stack_apply(pr.G, x)
    z = -s if warm_z is None else jnp.concatenate([warm_z, -s[m:]])
    s = pr.present * _shift_positive(s, pr.present) + (1.0 - pr.present)
    z = pr.present * _shift_positive(z, pr.present)
    if not elastic:
        return ipm.Iterate(x, s, z, pr.b, None, None)  # y = pr.b, (0, B)
    z = z.at[:m].set(jnp.minimum(z[:m], 0.5 * pr.penalty))
    w = pr.penalty - z[:m]
    t = jnp.sum(s * z, axis=0) / pairs / w
    return ipm.Iterate(x, s, z, pr.b, t, w)


def _batch_last(a):
    return jnp.moveaxis(a, 0, -1)


def while_moving(iterations, iteration, carry, busy=jnp.any):
    """Run iteration (carry -> (carry, move (B,) bool, whether each member moved)) up to
    `iterations` times while busy(move) holds for the last pass: by default until a pass moves no
    member, from when on every pass would repeat the last (module docstring). Returns (carry,
    passes run)."""

    def more(state):
        passes, _, go_on = state
        return (passes < iterations) & go_on

    def body(state):
        passes, carry, _ = state
        carry, move = iteration(carry)
        return passes + 1, carry, busy(move)

    passes, carry, _ = jax.lax.while_loop(more, body, (jnp.int32(0), carry, jnp.bool_(True)))
    return carry, passes


def _iterate(pr: ipm.Problem, pairs, start: ipm.Iterate, iterations, tol, delta):
    """Up to `iterations` Mehrotra steps from `start`, a member staying at its first solved and
    at its last finite iterate (module docstring), in XLA: (last iterate, steps taken (B,) int32,
    the last direction's x (n, B) and z (M, B)).

    In two phases where the batch is large: the whole batch until at most B / COMPACT members
    still move, then those members alone, gathered into a batch of B / COMPACT, for the passes
    left (a pass costs in proportion to the members it carries; members are independent and a
    member that has once not moved never moves again, so the results are the one-phase loop's)."""
    B = pairs.shape[0]

    def iteration_of(pr, pairs):
        def iteration(carry):
            it, taken, _, _ = carry
            res = _residuals(pr, it)
            new, step = _mehrotra_step(pr, pairs, it, res, delta)
            move = ~_solved(pr, it, res, tol) & _finite((new, step))
            it = jax.tree.map(lambda a, b: jnp.where(move, a, b), new, it)
            return (it, taken + move, step.x, step.z), move

        return iteration

    # the last direction's x and z, on which ipm._classify tests the infeasibility certificates,
    # are carried along: cheaper than running the last iteration outside the loop, which would
    # double the compilation time
    carry = (start, jnp.zeros(B, jnp.int32), jnp.zeros_like(start.x), jnp.zeros_like(start.z))
    few = B // COMPACT
    if few < COMPACT_LEAST:
        return while_moving(iterations, iteration_of(pr, pairs), carry)[0]
    carry, passes = while_moving(iterations, iteration_of(pr, pairs), carry, busy=lambda move: jnp.sum(move) > few)
    moving = carry[1] == passes  # (B,) moved in every pass so far: the members that may move on
    members = jnp.argsort(~moving, stable=True)[:few]  # (few,) all of those, then stopped ones
    gather = partial(jax.tree.map, lambda a: a[..., members])
    rest, _ = while_moving(iterations - passes, iteration_of(gather(pr), pairs[members]), gather(carry))
    changed = moving[members]

    def scatter(a, r):  # a (..., B) with r (..., few) written back where changed
        return a.at[..., members].set(jnp.where(changed, r, a[..., members]), unique_indices=True)

    return jax.tree.map(scatter, carry, rest)


def problem(P, q, G, d, sc: Scaling, penalty, elastic) -> tuple[ipm.Problem, jnp.ndarray]:
    """The batch-last problem that the iterations solve, from its scaled data (d = [h; -lb; ub]
    (M, B), infinite on absent rows) and scaling, and its pairs (B,): the present rows, and m more
    in the elastic mode."""
    m = G.shape[0]
    present = jnp.isfinite(d)
    pr = ipm.Problem(P=P, q=q, G=G, d=jnp.where(present, d, 0.0), present=present.astype(d.dtype),
                     A=jnp.zeros((0,) + G.shape[1:], G.dtype), b=jnp.zeros((0,) + q.shape[1:], q.dtype),
                     penalty=(sc.cost * penalty / sc.rows_G) if elastic else None)
    return pr, jnp.maximum(jnp.sum(pr.present, axis=0) + (m if elastic else 0), 1.0)


def _scale_and_iterate(qp: QP, warm_x, warm_z, iterations, tol, delta, penalty, elastic, ruiz_passes, scale_cost):
    """ipm.py's scaling on the batch-first data, then the starting point and the iterations in
    XLA, batch-last: (problem, scaling, _iterate's return)."""
    scaled, sc = jax.tree.map(_batch_last, jax.vmap(lambda qp: equilibrate(qp, ruiz_passes, scale_cost))(qp))
    pr, pairs = problem(scaled.P, scaled.q, scaled.G, jnp.concatenate([scaled.h, -scaled.lb, scaled.ub]), sc,
                        penalty, elastic)
    start = _initial_iterate(pr, pairs, delta, elastic, None if warm_x is None else _batch_last(warm_x) / sc.cols,
                             None if warm_z is None else _batch_last(warm_z) * sc.cost / sc.rows_G)
    return pr, sc, _iterate(pr, pairs, start, iterations, tol, delta)


@partial(jax.jit, static_argnames=("elastic", "ruiz_passes", "scale_cost", "solve"))
def _solve_batch(qp: QP, warm_x, warm_z, iterations, tol, tol_inf, delta, penalty, elastic, ruiz_passes, scale_cost,
                 solve):
    """qp: batch-first arrays with A (B, 0, n), b (B, 0). `solve` (_scale_and_iterate's signature
    and return; hashable, it is static) scales it, starts and iterates; the status and the
    unscaled solution follow here."""
    pr, sc, (it, taken, dx, dz) = solve(qp, warm_x, warm_z, iterations, tol, delta, penalty, elastic, ruiz_passes,
                                        scale_cost)
    step = ipm.Iterate(dx, None, dz, it.y, None, None)  # all that ipm._classify reads of it
    status = jax.vmap(ipm._classify, in_axes=(-1, -1, -1, -1, None, None))(
        pr, it, _residuals(pr, it), step, tol, tol_inf)
    stopped = jnp.where(taken < iterations, Status.NUMERICAL_ERROR, Status.MAX_ITER)
    status = jnp.where(status == ipm._RUNNING, stopped, status).astype(jnp.int32)
    return jax.vmap(ipm._unscale, in_axes=(0, -1, -1, 0, 0))(qp, it, sc, taken, status)


def solve_qp_fixed(P, q, G, h, lb, ub, *, iterations=15, tol=None, tol_inf=None, regularization=None,
                   elastic=False, penalty=1e4, warm_start=None, ruiz_passes=None, scale_cost=None) -> Solution:
    """Solve B problems min 1/2 x^T P x + q^T x s.t. G x <= h, lb <= x <= ub with `iterations`
    interior-point iterations each (module docstring); the batch axis leads every argument:
    P (B, n, n), q (B, n), G (B, m, n), h (B, m), lb and ub (B, n).

    Options are solve_qp's (solver.py), with `iterations` in place of max_iter: the batch runs at
    most that many (a traced value: changing it does not recompile), members stop moving once
    solved, and the loop ends once none moves. The default 15 leaves about 2e-4 of random
    controller QPs unconverged in float32 and 1e-4 in float64, as few as solve_qp with max_iter
    30 (12 leaves 1e-3, 10 leaves 3e-2); the relaxed problems of elastic mode on infeasible data
    take 16-22. Returns a Solution with a leading batch axis; `iterations` counts the steps each
    member took, `status` is SOLVED where the final iterate passes solve_qp's tolerances.
    Jit-able with elastic, ruiz_passes and scale_cost static; the dtype follows the inputs.
    """
    return _solve(_scale_and_iterate, P, q, G, h, lb, ub, iterations, tol, tol_inf, regularization, elastic, penalty,
                  warm_start, ruiz_passes, scale_cost)


def _solve(solve, P, q, G, h, lb, ub, iterations, tol, tol_inf, regularization, elastic, penalty, warm_start,
           ruiz_passes, scale_cost) -> Solution:
    """solve_qp_fixed with its scaling, start and iterations run by `solve` (_solve_batch)."""
    x0, z0 = (None, None) if warm_start is None else warm_start
    values = (P, q, G, h, lb, ub, x0, z0)
    dtype = _dtype(values)
    opt = ipm.resolve_options(dtype, tol, tol_inf, regularization, ruiz_passes, scale_cost)
    P, q, G, h, lb, ub, x0, z0 = [None if v is None else jnp.asarray(v, dtype) for v in values]
    B, n = q.shape
    qp = QP(P, q, G, h, jnp.zeros((B, 0, n), dtype), jnp.zeros((B, 0), dtype), lb, ub)
    options = [jnp.asarray(o, dtype) for o in (opt.tol, opt.tol_inf, opt.regularization, penalty)]
    return _solve_batch(qp, x0, z0, jnp.asarray(iterations, jnp.int32), *options,
                        elastic=elastic, ruiz_passes=opt.ruiz_passes, scale_cost=opt.scale_cost, solve=solve)
