"""`solve_qp_pallas`: solve_qp_fixed with all its iterations in one Pallas kernel (Triton, GPU),
each thread its own members, the rows of C x <= d streamed; its scaling in a second kernel.

Why. solve_qp_fixed's iteration is elementwise over the batch, yet XLA splits it into some 30
kernels per iteration that pass the batch's intermediates through GPU memory (about 30 KB per
problem per iteration at the benchmark's shape, slidebal.qp.deviceless), so the iteration is bound
by memory traffic. Here one pallas_call runs every iteration and the starting point, and a second,
smaller one before it the scaling and the cold start's x (a solve of its own).

How. A program solves `block` members; every value of a member is a (block,) vector, so that a
thread holds block / (32 x warps) members' values in its registers (LAYOUT: two float32 members
a thread ran fastest on an H200), and nothing crosses threads. What stays in registers is small:
x and the direction (n each), the reduced matrix and its Cholesky factor (n (n + 1) / 2 entries,
unrolled), and the sums the row passes accumulate.
Everything indexed by a row of C x <= d (M = m + 2n rows: G's, then -x <= -lb, then x <= ub) lives
in the block's memory and is streamed: an iteration is three passes over the rows (a fori_loop
over G's rows, reading G[k] from the block, then one over the 2n bound rows), each reading a row's
slack, multiplier and the per-row values that an earlier pass stored (the `_Scratch` outputs),
so that no (M,) vector is ever held whole. A row's presence, weight W and step are formed where
they are needed rather than stored and read again: a row is absent where its d is infinite,
W = z e, and the step is taken as the next pass A reads the row.

The passes, for an iterate (x, s, z) (and t, w in the elastic mode):
  A  the last iteration's step D on each row as it is read; residuals, row weights W and e, the
     SOLVED test's norms, G^T z, the reduced matrix H = P + G^T W_G G + diag(W_lb + W_ub + delta)
     and C^T (W r + e r_c) of the predictor; then H's Cholesky factor and the predictor's dx;
  B  the predictor's ds, dz (dt, dw), its step length and the sums that give the complementarity
     at that step (sum (s + a ds)(z + a dz) expanded in a); and the corrector's right-hand side
     in two parts, since its row values are affine in sigma_mu (unknown until B ends):
     Wr = Wr_pred + c + sigma_mu u, with c from the predictor's products ds dz (dt dw) and
     u = e (- W / w); B sums -dual - C^T (Wr_pred + c) and C^T u, then the corrector's dx comes
     from the same factor. (A's C^T Wr_pred plus a sum of C^T c would save B a sum, but that
     order lost members their convergence in float64, 1-2 of the tests' 60 controller QPs: near
     convergence its sums differed from the rows' by up to 3e-7);
  C  the corrector's ds, dz (dt, dw) and its step length;
  D  the step, where the member moves: taken in the next iteration's pass A, and after the
     loop in a pass of its own.
The arithmetic is fixed.py's (ipm.py's iteration), reordered in its sums and in the corrector's
Wr, which fixed.py forms row by row and B groups by its sigma_mu term; the rule that a
member stays at its first solved and at its last finite iterate, and the loop's end once an
iteration moves none of the block's members (fixed.while_moving), are kept. So are the scaling
(scaling.equilibrate's arithmetic in _start_kernel) and the starting point (fixed._initial_iterate:
the cold start's x in _start_kernel, then two passes over the rows before the loop, s = d - C x
and z with their least values, then both shifted). In XLA, as in fixed.py, are the moves to
batch-last, classification and unscaling (fixed._solve with these kernels): compiled for an H100
(B 65536, float32), the kernels XLA runs around the two read and write 9 KB a problem, where
with the scaling and start in XLA they read and wrote 42 KB in 33 kernels (2026-12-21). Two
differences: a member moves when its direction and new x are finite; a new slack or multiplier
that overflowed from finite values would not stop it (fixed.py tests them too). And an absent
row's ds is 0 even where the direction is not finite (fixed.py's is 0 times it); it stops no
move, the direction's x being not finite then too.

Scope: problems with at least one row of G, in the plain and the elastic mode; float32 and float64.
"""

from dataclasses import dataclass
from functools import partial, reduce
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from slidebal.qp import fixed, ipm, unrolled
from slidebal.qp.scaling import Scaling, _inverse_sqrt_norm
from slidebal.qp.types import Solution

# Throughout: n variables, m rows of G, M = m + 2n rows of C x <= d; every array of a block has
# the block's members as its last axis; "vector" below means a Python list of n (block,) arrays.


class _Inputs(NamedTuple):  # one block's inputs
    P: object  # (n, n, block)
    q: object  # (n, block)
    G: object  # (m, n, block)
    d: object  # (M, block), infinite on absent rows (a row's presence read from its d)
    penalty: object  # (m, block) the elastic mode's, or None
    norms: object  # (3, block) |d|_inf, |q|_inf, |penalty|_inf (0 without elastic)
    pairs: object  # (block,)
    x: object  # (n, block) the start's x (_start_kernel's)
    warm_z: object  # (m, block) the warm start's z on G's rows, scaled, or None
    iterations: object  # (1,) int32
    tol: object  # (1,)
    delta: object  # (1,)


class _Scratch(NamedTuple):  # per-row values one pass leaves for a later one: (M, block), (m, block)
    primal: object  # present (C x + s - d - t)
    e: object  # the row weight W is z e (z unchanged until the step): formed again, not stored
    ds: object  # the corrector's
    Wr: object  # W r + e r_c - W (r_ct + t r_e) / w: the predictor's, then the corrector's less its sigma_mu term
    elastic: object  # (m,) z + w - penalty, or None
    dt: object  # (m,) the corrector's, or None
    dw: object
    r_ct: object  # (m,) the corrector's t w target less sigma_mu


class _Outputs(NamedTuple):
    x: object  # (n, block) the last iterate
    s: object  # (M, block)
    z: object
    t: object  # (m, block) or None
    w: object
    taken: object  # (block,) int32
    dx: object  # (n, block) the last direction's x
    dz: object  # (M, block) and z
    scratch: _Scratch


class _GRow(NamedTuple):
    """Row k of G, its entries (block,) read from memory."""

    g: list

    def dot(self, v):  # row . v
        return reduce(jnp.add, [g * v_j for g, v_j in zip(self.g, v)])

    def spread(self, acc, value):  # acc + row^T value
        return [a + g * value for a, g in zip(acc, self.g)]

    def gram(self, H, W):  # H + W row^T row, H's lower triangle
        Wg = [W * g for g in self.g]
        return [[H[i][j] + Wg[i] * self.g[j] for j in range(i + 1)] for i in range(len(H))]


class _BoundRow(NamedTuple):
    """The row -x_i <= -lb_i or (upper) x_i <= ub_i, i and upper traced: entry i of a vector is
    picked and written by selects over its n entries."""

    i: object
    upper: object

    def _signed(self, value):
        return jnp.where(self.upper, value, -value)

    def dot(self, v):
        return self._signed(_pick(v, self.i))

    def spread(self, acc, value):
        value = self._signed(value)
        return [a + jnp.where(self.i == j, value, 0.0) for j, a in enumerate(acc)]

    def gram(self, H, W):
        return [[h + jnp.where(self.i == j, W, 0.0) if j == k else h for k, h in enumerate(row)]
                for j, row in enumerate(H)]


def _pick(v, i):  # entry i (traced) of a vector
    return reduce(jnp.add, [jnp.where(i == j, v_j, 0.0) for j, v_j in enumerate(v)])


def _over_rows(G, n, body, carry):
    """carry after body(row, r, carry) for every row r of C x <= d: G's m rows, then the 2n bound
    rows, each in a fori_loop (r traced)."""
    m = G.shape[0]
    carry = jax.lax.fori_loop(0, m, lambda k, c: body(_GRow([G[k, j] for j in range(n)]), k, c), carry)

    def bound(b, c):  # b in [0, 2n): -x_b <= -lb_b, then x_(b-n) <= ub_(b-n)
        upper = b >= n
        return body(_BoundRow(jnp.where(upper, b - n, b), upper), m + b, c)

    return jax.lax.fori_loop(0, 2 * n, bound, carry)


def _for_each(count, body):
    """body(r) (stores only) for r in [0, count), in a fori_loop."""
    def step(r, carry):
        body(r)
        return carry

    jax.lax.fori_loop(0, count, step, 0)


def _pair_ratio(ratio, s, ds, z, dz):  # ratio lowered to the largest a keeping s + a ds and z + a dz >= 0
    return jnp.minimum(ratio, jnp.minimum(ipm._step_ratio(s, ds), ipm._step_ratio(z, dz)))


def _finite(*values):
    return reduce(jnp.logical_and, [jnp.isfinite(v) for v in values])


def _with_P(P, x, delta):
    """(P x, the lower triangle of P + delta I) for a block's P (n, n, block) and a vector x, a row
    of P at a time."""
    n, zeros = len(x), jnp.zeros_like(x[0])

    def body(i, c):
        Px, H = c
        row = [P[i, j] for j in range(n)]
        Px_i = reduce(jnp.add, [a * b for a, b in zip(row, x)])
        Px = [a + jnp.where(i == j, Px_i, 0.0) for j, a in enumerate(Px)]
        return Px, [[h + jnp.where(i == j, row[k], 0.0) for k, h in enumerate(H_j)] for j, H_j in enumerate(H)]

    H = [[zeros + delta if j == k else zeros for k in range(j + 1)] for j in range(n)]
    return jax.lax.fori_loop(0, n, body, ([zeros] * n, H))


class _Caller(NamedTuple):  # one block's data as the caller gave it, batch-last
    P: object  # (n, n, block)
    q: object  # (n, block)
    G: object  # (m, n, block)
    h: object  # (m, block)
    lb: object  # (n, block)
    ub: object
    warm_x: object  # (n, block) or None
    warm_z: object  # (m, block) or None
    delta: object  # (1,)


class _Start(NamedTuple):  # _start_kernel's outputs: the scaled problem, its scaling, the start
    P: object  # (n, n, block) P_s
    q: object  # (n, block)
    G: object  # (m, n, block)
    d: object  # (M, block) [h_s; -lb_s; ub_s], infinite on absent rows
    cols: object  # (n, block) the scaling: D
    rows_G: object  # (m, block) R_G
    cost: object  # (block,) c
    x: object  # (n, block) the start's x: the warm one scaled, or the cold start's
    z: object  # (m, block) the warm start's z scaled, or None


def _start_kernel(treedef, *refs, n, m, ruiz_passes, scale_cost):
    """One block: scaling.equilibrate's scaled problem and scaling (its arithmetic, in its order),
    and the start's x: the warm start's, or the cold start's, the solution of (P + C^T
    diag(present) C + delta I) x = C^T (present d) - q, the reduced system with unit row weights
    (fixed._initial_iterate). A kernel of its own: in _kernel, this Cholesky factor beside the
    iteration's tripled the kernel's compile time (46 s to 145 s for an H100, float32)."""
    raw, out = jax.tree.unflatten(treedef, refs)
    zeros = jnp.zeros_like(raw.q[0])

    def row_max(row):  # scaling._row_max of a row's n entries
        largest = reduce(jnp.maximum, [jnp.abs(v) for v in row], zeros)
        return jnp.where(largest > 0, largest, 1.0)

    def ruiz(cols):  # one pass: the KKT matrix's columns brought towards 1
        def P_row(i, column_max):
            scaled = [_pick(cols, i) * raw.P[i, j] * cols[j] for j in range(n)]
            return [jnp.maximum(a, jnp.abs(v)) for a, v in zip(column_max, scaled)]

        def G_row(k, column_max):
            scaled = [raw.G[k, j] * cols[j] for j in range(n)]
            largest = row_max(scaled)
            return [jnp.maximum(a, jnp.abs(v / largest)) for a, v in zip(column_max, scaled)]

        column_max = jax.lax.fori_loop(0, m, G_row, jax.lax.fori_loop(0, n, P_row, [zeros] * n))
        return [c * _inverse_sqrt_norm(a) for c, a in zip(cols, column_max)]

    cols = [zeros + 1.0] * n
    for _ in range(ruiz_passes):
        cols = ruiz(cols)
    q = [c * raw.q[j] for j, c in enumerate(cols)]
    diagonal = [jnp.abs(c * raw.P[j, j] * c) for j, c in enumerate(cols)]
    largest_q = reduce(jnp.maximum, [jnp.abs(v) for v in q])
    cost = 1.0 / jnp.maximum(1.0, jnp.maximum(reduce(jnp.add, diagonal) / n, largest_q)) if scale_cost else zeros + 1.0

    def P_row(i, carry):
        c_i = _pick(cols, i)
        for j in range(n):
            out.P[i, j] = cost * (c_i * raw.P[i, j] * cols[j])
        return carry

    def G_row(k, carry):
        rows_G = 1.0 / row_max([raw.G[k, j] * cols[j] for j in range(n)])
        for j in range(n):
            out.G[k, j] = rows_G * raw.G[k, j] * cols[j]
        out.d[k], out.rows_G[k] = rows_G * raw.h[k], rows_G
        if raw.warm_z is not None:
            out.z[k] = raw.warm_z[k] * cost / rows_G
        return carry

    jax.lax.fori_loop(0, n, P_row, 0)
    jax.lax.fori_loop(0, m, G_row, 0)
    for j, c in enumerate(cols):
        out.q[j], out.cols[j] = cost * q[j], c
        out.d[m + j], out.d[m + n + j] = -(raw.lb[j] / c), raw.ub[j] / c
    out.cost[...] = cost
    if raw.warm_x is not None:
        x = [raw.warm_x[j] / c for j, c in enumerate(cols)]
    else:
        x = _cold_x(out, n, raw.delta[0])
    for j in range(n):
        out.x[j] = x[j]


def _cold_x(scaled: _Start, n, delta):
    """The cold start's x (_start_kernel) from the scaled problem's P, q, G and d."""

    def body(row, r, c):
        H, rhs = c
        d = scaled.d[r]
        present = jnp.isfinite(d)
        return row.gram(H, present.astype(d.dtype)), row.spread(rhs, jnp.where(present, d, 0.0))

    _, H = _with_P(scaled.P, [jnp.zeros_like(scaled.q[0])] * n, delta)
    H, rhs = _over_rows(scaled.G, n, body, (H, [-scaled.q[i] for i in range(n)]))
    return unrolled.substitute(fixed.cholesky(H), rhs)


class _Row(NamedTuple):
    """A row's slack and multiplier (and t, w in an elastic row of G), as read."""

    s: object
    z: object
    t: object = None
    w: object = None


def _kernel(treedef, *refs, n, m, elastic):
    """One block: the iterations from the start (module docstring)."""
    inputs, out = jax.tree.unflatten(treedef, refs)
    sc = out.scratch
    tol, delta, pairs = inputs.tol[0], inputs.delta[0], inputs.pairs[...]
    norm_d, norm_q, norm_penalty = inputs.norms[0], inputs.norms[1], inputs.norms[2]
    q = [inputs.q[i] for i in range(n)]
    zeros = jnp.zeros_like(pairs)

    def is_elastic(row):  # static: an elastic row of G
        return elastic and isinstance(row, _GRow)

    def read(row, r) -> _Row:
        if is_elastic(row):
            return _Row(out.s[r], out.z[r], out.t[r], out.w[r])
        return _Row(out.s[r], out.z[r])

    def stepped(r, step, elastic_row) -> _Row:
        """Row r's values after the step (alpha, move) of the last iteration, stored: pass D, which
        the next iteration's pass A runs as it reads a row (and pass_d once after the loop)."""
        alpha, move = step

        def moved(ref, direction):
            value = ref[r]
            value = jnp.where(move, value + alpha * direction[r], value)
            ref[r] = value
            return value

        values = [moved(out.s, sc.ds), moved(out.z, out.dz)]
        return _Row(*values, moved(out.t, sc.dt), moved(out.w, sc.dw)) if elastic_row else _Row(*values)

    def weights(v: _Row, r):  # (W, e) of a row, as pass A formed them
        e = sc.e[r]
        return v.z * e, e

    def direction(row, r, v: _Row, W, e, C_dx, Wr, r_ct):
        """A row's (ds, dz, dt, dw) of the direction with row . dx = C_dx (fixed._direction); ds
        is 0 on absent rows, those where pass A's e = present / (s + delta z) is 0 (the presence
        not read again)."""
        primal = sc.primal[r]
        dz = W * C_dx + Wr
        ds = -primal - C_dx
        if not is_elastic(row):
            return jnp.where(e > 0, ds, 0.0), dz, None, None
        residual = sc.elastic[r]
        dt = (r_ct + v.t * residual + v.t * dz) / v.w
        return jnp.where(e > 0, ds + dt, 0.0), dz, dt, -residual - dz

    def combine(row, v, W, e, primal, residual, r_c, r_ct):
        """fixed._direction's Wr: W r + e r_c (- W (r_ct + t r_e) / w in an elastic row)."""
        Wr = W * primal + e * r_c
        if is_elastic(row):
            Wr = Wr - W * ((r_ct + v.t * residual) / v.w)
        return Wr

    def pass_a(x, H, step):
        """The last step (pass D) taken on each row; residuals, weights, norms, G^T z, H and the
        predictor's C^T Wr."""

        def body(row, r, c):
            CTz, CTWr, H, comp, primal_max, Cx_max, elastic_max, penalty_t = c
            v, d = stepped(r, step, is_elastic(row)), inputs.d[r]
            present = jnp.isfinite(d)
            Cx = row.dot(x)
            primal = Cx + v.s - d
            denominator = v.s + delta * v.z
            r_c = -v.s * v.z
            if is_elastic(row):
                primal = primal - v.t
                residual = v.z + v.w - inputs.penalty[r]
                sc.elastic[r] = residual
                denominator = denominator + v.z * (v.t / v.w)
                comp = comp + v.t * v.w
                elastic_max = jnp.maximum(elastic_max, jnp.abs(residual))
                penalty_t = penalty_t + inputs.penalty[r] * v.t
            else:
                residual = None
            primal = jnp.where(present, primal, 0.0)
            e = jnp.where(present, 1.0 / denominator, 0.0)
            W = v.z * e
            Wr = combine(row, v, W, e, primal, residual, r_c, -v.t * v.w if is_elastic(row) else None)
            sc.primal[r], sc.e[r], sc.Wr[r] = primal, e, Wr
            Cx_max = jnp.maximum(Cx_max, jnp.where(present, jnp.abs(Cx), 0.0))
            return (row.spread(CTz, v.z), row.spread(CTWr, Wr), row.gram(H, W), comp + v.s * v.z,
                    jnp.maximum(primal_max, jnp.abs(primal)), Cx_max,
                    elastic_max, penalty_t)

        return _over_rows(inputs.G, n, body, ([zeros] * n, [zeros] * n, H, zeros, zeros, zeros, zeros, zeros))

    def unit(row, v, W, e):  # u: the corrector's Wr per unit of sigma_mu (combine's r_c and r_ct terms)
        return e - W / v.w if is_elastic(row) else e

    def pass_b(dx, minus_dual):
        """The predictor's step ratio and the complementarity's terms in a; the corrector's Wr
        less its sigma_mu term, Wr_pred + c (c from the predictor's products ds dz, dt dw), stored
        (and r_ct less sigma_mu); the corrector's right-hand side less its sigma_mu term,
        -dual - C^T (Wr_pred + c), and that term's C^T u (module docstring)."""

        def body(row, r, c):
            ratio, linear, quadratic, rhs, CTu = c
            v = read(row, r)
            (W, e), Wr = weights(v, r), sc.Wr[r]
            r_ct = None if not is_elastic(row) else -v.t * v.w
            ds, dz, dt, dw = direction(row, r, v, W, e, row.dot(dx), Wr, r_ct)
            ratio = _pair_ratio(ratio, v.s, ds, v.z, dz)
            linear, quadratic = linear + v.s * dz + ds * v.z, quadratic + ds * dz
            Wr = Wr - e * (ds * dz)
            if is_elastic(row):
                ratio = _pair_ratio(ratio, v.t, dt, v.w, dw)
                linear, quadratic = linear + v.t * dw + dt * v.w, quadratic + dt * dw
                Wr = Wr + W * ((dt * dw) / v.w)
                sc.r_ct[r] = r_ct - dt * dw
            sc.Wr[r] = Wr
            return ratio, linear, quadratic, row.spread(rhs, -Wr), row.spread(CTu, unit(row, v, W, e))

        return _over_rows(inputs.G, n, body, (jnp.full_like(pairs, jnp.inf), zeros, zeros, minus_dual, [zeros] * n))

    def pass_c(dx, sigma_mu):
        """The corrector's ds (dt, dw) stored, dz into the output; its step ratio and finiteness."""

        def body(row, r, c):
            ratio, finite = c
            v = read(row, r)
            r_ct = sc.r_ct[r] + sigma_mu if is_elastic(row) else None
            W, e = weights(v, r)
            Wr = sc.Wr[r] + sigma_mu * unit(row, v, W, e)
            ds, dz, dt, dw = direction(row, r, v, W, e, row.dot(dx), Wr, r_ct)
            sc.ds[r], out.dz[r] = ds, dz
            ratio = _pair_ratio(ratio, v.s, ds, v.z, dz)
            finite = finite & _finite(ds, dz)
            if is_elastic(row):
                sc.dt[r], sc.dw[r] = dt, dw
                ratio = _pair_ratio(ratio, v.t, dt, v.w, dw)
                finite = finite & _finite(dt, dw)
            return ratio, finite

        return _over_rows(inputs.G, n, body, (jnp.full_like(pairs, jnp.inf), jnp.ones(pairs.shape, jnp.bool_)))

    def pass_d(step):
        """The last iteration's step, after the loop (G's rows not needed)."""
        _for_each(m, lambda k: stepped(k, step, elastic))
        _for_each(2 * n, lambda b: stepped(m + b, step, False))

    def iteration(carry):
        x, taken, step = carry
        Px, H = _with_P(inputs.P, x, delta)
        CTz, CTWr, H, comp, primal_max, Cx_max, elastic_max, penalty_t = pass_a(x, H, step)
        dual = [a + b + c for a, b, c in zip(Px, q, CTz)]
        objective = reduce(jnp.add, [x_i * (0.5 * a + b) for x_i, a, b in zip(x, Px, q)]) + penalty_t
        primal_scale = 1.0 + jnp.maximum(norm_d, Cx_max)
        dual_scale = 1.0 + jnp.maximum(jnp.maximum(norm_q, reduce(jnp.maximum, [jnp.abs(a) for a in Px])),
                                       reduce(jnp.maximum, [jnp.abs(a) for a in CTz]))
        dual_residual = reduce(jnp.maximum, [jnp.abs(a) for a in dual])
        if elastic:
            dual_residual = jnp.maximum(dual_residual, elastic_max / (1.0 + norm_penalty))
        solved = ((primal_max <= tol * primal_scale) & (dual_residual <= tol * dual_scale)
                  & (comp <= tol * (1.0 + jnp.abs(objective))))
        factor = fixed.cholesky(H)
        mu = comp / pairs
        affine = unrolled.substitute(factor, [-a - b for a, b in zip(dual, CTWr)])
        ratio, linear, quadratic, rhs, CTu = pass_b(affine, [-a for a in dual])
        alpha = jnp.minimum(1.0, ratio)
        mu_affine = (comp + alpha * (linear + alpha * quadratic)) / pairs
        sigma_mu = jnp.clip(mu_affine / mu, 0.0, 1.0) ** 3 * mu
        dx = unrolled.substitute(factor, [a - sigma_mu * b for a, b in zip(rhs, CTu)])
        ratio, finite = pass_c(dx, sigma_mu)
        alpha = jnp.minimum(1.0, ipm._STEP_TO_BOUNDARY * jnp.minimum(1.0, ratio))
        new_x = [a + alpha * b for a, b in zip(x, dx)]
        move = ~solved & finite & reduce(jnp.logical_and, [_finite(a, b) for a, b in zip(dx, new_x)])
        for i in range(n):
            out.dx[i] = dx[i]
        x = [jnp.where(move, a, b) for a, b in zip(new_x, x)]
        return (x, taken + move, (alpha, move)), move

    def start(x):
        """fixed._initial_iterate's slacks and multipliers for x into the outputs, dz zeroed: s =
        d - C x and z = -s (the warm z on G's rows), each shifted above 0 over the present rows
        (in the elastic mode z capped on G's rows at half the penalty, w = penalty - z, t the mean
        complementarity over w)."""

        def raw(row, r, c):  # unshifted s, z stored; their least values on present rows
            least_s, least_z = c
            s = inputs.d[r] - row.dot(x)
            z = inputs.warm_z[r] if inputs.warm_z is not None and isinstance(row, _GRow) else -s
            out.s[r], out.z[r] = s, z
            present = jnp.isfinite(inputs.d[r])
            return (jnp.minimum(least_s, jnp.where(present, s, jnp.inf)),
                    jnp.minimum(least_z, jnp.where(present, z, jnp.inf)))

        least_s, least_z = _over_rows(inputs.G, n, raw, (jnp.full_like(pairs, jnp.inf),) * 2)

        def shift(v, least):  # ipm._shift_positive
            return jnp.where(least > 0, v, v + 1.0 - least)

        def shifted(row, r, complementarity):
            present = jnp.isfinite(inputs.d[r])
            s = jnp.where(present, shift(out.s[r], least_s), 1.0)
            z = jnp.where(present, shift(out.z[r], least_z), 0.0)
            if is_elastic(row):
                z = jnp.minimum(z, 0.5 * inputs.penalty[r])
                out.w[r] = inputs.penalty[r] - z
            out.s[r], out.z[r], out.dz[r] = s, z, zeros
            return complementarity + s * z

        complementarity = _over_rows(inputs.G, n, shifted, zeros)
        if elastic:
            def t(k):
                out.t[k] = complementarity / pairs / out.w[k]

            _for_each(m, t)

    x0 = [inputs.x[i] for i in range(n)]
    start(x0)
    for i in range(n):
        out.dx[i] = zeros
    no_step = (zeros, jnp.zeros(pairs.shape, jnp.bool_))
    (x, taken, step), _ = fixed.while_moving(inputs.iterations[0], iteration,
                                             (x0, jnp.zeros(pairs.shape, jnp.int32), no_step),
                                             busy=lambda move: jnp.max(move.astype(jnp.float32)) > 0)
    pass_d(step)
    for i in range(n):
        out.x[i] = x[i]
    out.taken[...] = taken


@dataclass(frozen=True)
class _PallasSolve:
    """fixed._scale_and_iterate's signature and return, run as two pallas_calls (_start_kernel,
    then _kernel) over blocks of `block` members and `warps` warps (the batch padded to a multiple
    of it with copies of its last member). Frozen, so that fixed._solve_batch's jit, to which it
    is static, caches on it."""

    block: int
    warps: int
    interpret: bool

    def __call__(self, qp, warm_x, warm_z, iterations, tol, delta, penalty, elastic, ruiz_passes, scale_cost):
        (B, m, n), dtype = qp.G.shape, qp.q.dtype
        padded = B + (-B % self.block)

        def pad(a):  # batch-first a batch-last, padded with copies of its last member
            return None if a is None else jnp.pad(jnp.moveaxis(a, 0, -1), [(0, 0)] * (a.ndim - 1) + [(0, padded - B)],
                                                   mode="edge")

        def rows(k):
            return jax.ShapeDtypeStruct((k, padded), dtype)

        M, row_m = m + 2 * n, rows(m) if elastic else None
        raw = _Caller(*[pad(a) for a in (qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, warm_x, warm_z)],
                      jnp.reshape(delta, (1,)))
        start = self._call(
            partial(_start_kernel, n=n, m=m, ruiz_passes=ruiz_passes, scale_cost=scale_cost), raw,
            _Start(P=jax.ShapeDtypeStruct((n, n, padded), dtype), q=rows(n),
                   G=jax.ShapeDtypeStruct((m, n, padded), dtype), d=rows(M), cols=rows(n), rows_G=rows(m),
                   cost=jax.ShapeDtypeStruct((padded,), dtype), x=rows(n), z=None if warm_z is None else rows(m)))
        sc = Scaling(start.cols, start.rows_G, jnp.zeros((0, padded), dtype), start.cost)
        pr, pairs = fixed.problem(start.P, start.q, start.G, start.d, sc, penalty, elastic)
        norms = jnp.stack([jnp.max(jnp.abs(pr.d), axis=0), jnp.max(jnp.abs(pr.q), axis=0),
                           jnp.max(jnp.abs(pr.penalty), axis=0) if elastic else jnp.zeros_like(pairs)])
        inputs = _Inputs(P=pr.P, q=pr.q, G=pr.G, d=start.d, penalty=pr.penalty, norms=norms,
                         pairs=pairs, x=start.x, warm_z=start.z, iterations=jnp.reshape(iterations, (1,)),
                         tol=jnp.reshape(tol, (1,)), delta=raw.delta)
        out_shape = _Outputs(x=rows(n), s=rows(M), z=rows(M), t=row_m, w=row_m,
                             taken=jax.ShapeDtypeStruct((padded,), jnp.int32), dx=rows(n), dz=rows(M),
                             scratch=_Scratch(*[rows(M)] * 4, *[row_m] * 4))
        o = self._call(partial(_kernel, n=n, m=m, elastic=elastic), inputs, out_shape)
        cut = partial(jax.tree.map, lambda a: a[..., :B])
        it = ipm.Iterate(*cut((o.x, o.s, o.z)), pr.b[..., :B], *cut((o.t, o.w)))
        return cut(pr), cut(sc), (it, o.taken[:B], o.dx[:, :B], o.dz[:, :B])

    def _call(self, kernel, inputs, out_shape):
        """kernel(treedef, *refs) as a pallas_call over the blocks of the batch: inputs and
        out_shape pytrees of (..., padded) arrays, cut into blocks along the last axis, and of (1,)
        arrays passed whole; returns out_shape's tree of results."""

        def spec(a):
            if a.shape == (1,):
                return pl.BlockSpec((1,), lambda b: (0,))
            leading = (0,) * (a.ndim - 1)
            return pl.BlockSpec(a.shape[:-1] + (self.block,), lambda b: leading + (b,))

        flat_in, flat_out = jax.tree.leaves(inputs), jax.tree.leaves(out_shape)
        outputs = pl.pallas_call(
            partial(kernel, jax.tree.structure((inputs, out_shape))),
            grid=(flat_out[0].shape[-1] // self.block,), out_shape=flat_out,
            in_specs=[spec(a) for a in flat_in], out_specs=[spec(o) for o in flat_out],
            compiler_params=pltriton.CompilerParams(num_warps=self.warps, num_stages=1),
            interpret=self.interpret,
        )(*flat_in)
        return jax.tree.unflatten(jax.tree.structure(out_shape), outputs)


# (block, warps) by dtype: two float32 members a thread ran fastest (H200, B = 65536); two float64
# members a thread spill 10 KB (ptxas for sm_90a, B = 65536: one a thread 1.1 KB), so float64 holds
# one, in the smallest program (its speed not yet measured; docs/benchmarks.md)
LAYOUT = {"float32": (64, 1), "float64": (32, 1)}


def solve_qp_pallas(P, q, G, h, lb, ub, *, iterations=15, tol=None, tol_inf=None, regularization=None,
                    elastic=False, penalty=1e4, warm_start=None, ruiz_passes=None, scale_cost=None, block=None,
                    warps=None, interpret=False) -> Solution:
    """solve_qp_fixed (same arguments, options, semantics and Solution; the batch axis leads
    every argument: P (B, n, n), q (B, n), G (B, m, n) with m >= 1, h (B, m), lb and ub (B, n))
    with its scaling, start and iterations in two Pallas Triton kernels (module docstring), for a
    CUDA GPU.

    block: members per program, a power of 2; the batch is padded to a multiple of it.
    warps: a program's warps of 32 threads (Triton's num_warps), a power of 2; a thread holds
    block / (32 x warps) members. Either left None takes LAYOUT's for q's dtype.
    interpret: run the kernel in Pallas's HLO interpreter instead, on any backend (for tests on
    the CPU). Jit-able with elastic, ruiz_passes, scale_cost, block, warps and interpret static.
    """
    layout = LAYOUT[jnp.dtype(jnp.result_type(q)).name]
    block, warps = (layout[0] if block is None else block), (layout[1] if warps is None else warps)
    for name, value in (("block", block), ("warps", warps)):
        if value < 1 or value & (value - 1):
            raise ValueError(f"{name} must be a power of 2, got {value}")
    if jnp.shape(G)[-2] == 0:
        raise ValueError("solve_qp_pallas needs at least one row of G")
    return fixed._solve(_PallasSolve(block, warps, interpret), P, q, G, h, lb, ub, iterations, tol, tol_inf,
                        regularization, elastic, penalty, warm_start, ruiz_passes, scale_cost)
