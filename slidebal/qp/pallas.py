"""`solve_qp_pallas`: solve_qp_fixed with all its iterations in one Pallas kernel (Triton, GPU).

Why. solve_qp_fixed's iteration is elementwise over the batch, yet XLA splits it into some 60
kernels per iteration that pass the batch's intermediates through GPU memory: about 35 KB per
problem per iteration at the benchmark's shape (counted for an H100 by deviceless.py), so the
iteration is bound by memory traffic. Here one pallas_call runs every iteration; a program solves
a block of `block` members, reads its data once, and keeps its iterate on chip.

How, for Triton. A program's arrays are tiles with the block as their last axis: a vector of
k entries per member is a (k, block) tile, a matrix (k, l, block). The small axes are padded to
powers of 2 (Triton's tiles are), the padded rows absent and the padded variables fixed at 0.
Triton has no indexing of a register tile, so entry k of a tile is read by a masked sum (`_pick`)
and written by a select; the loops over rows and columns are lax.fori_loops whose bodies touch
whole tiles, and G is read a row at a time from its block in memory (G_ref[k], cached) inside
the loops over its rows. The kernel is then a few hundred tile operations, which Triton compiles
in seconds (the first form of this kernel, one traced operation per scalar entry, some 35,000
Triton operations, did not compile in 14 minutes: docs/benchmarks.md).

The iteration is fixed.py's: the same weights, reduced matrix (P + G^T W_G G + diagonal, G's rows
added one at a time in order, where fixed.py sums them in one reduction: equal to rounding),
Cholesky (right-looking: each entry starts from the data and loses one product at a time, in
fixed.py's order), Mehrotra predictor-corrector, step lengths, SOLVED test, the rule that a
member stops moving once solved or when a step is non-finite, and the loop's end once an
iteration moves no member (fixed.while_moving), which a program decides for its own block: a block waits only for its slowest member (block 32: 11.8 passes of 15 on
average on 8192 random controller QPs in float32, where one loop over the whole batch runs all
15; fixed.py's loop gets part of that back by a second phase on its last movers). Everything
outside the loop is fixed.py's: equilibration, starting point, classification,
unscaling (fixed._solve with this loop). On the same inputs both agree to rounding (the sums
over a tile's axis and the back substitution's order may differ from XLA's; on a GPU, Triton
contracts products and sums into FMAs and divides to within 2 ulp in float32).

Scope: problems with at least one row of G, in the plain and the elastic mode. Float32 and
float64 alike.
"""

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from slidebal.qp import fixed, ipm
from slidebal.qp.types import Solution

# Throughout: n and m as in fixed.py, np and mp their padded sizes, `block` the members of one
# program. fixed.py's stacked rows C x <= d (M = m + 2n: G's, then -x <= -lb, then x <= ub) are
# held as _Rows of three tiles; ipm.Problem and ipm.Iterate hold tiles and _Rows (y and the
# equalities absent: None).


class _Rows(NamedTuple):
    g: jax.Array  # (mp, block) the rows of G
    lo: jax.Array  # (np, block) the rows -x <= -lb
    up: jax.Array  # (np, block) the rows x <= ub


def _index(size, axis, ndim):  # iota along `axis` of a tile of `ndim` axes, broadcastable
    shape = [1] * ndim
    shape[axis] = size
    return jax.lax.broadcasted_iota(jnp.int32, tuple(shape), axis)


def _pick(tile, k, axis=0):
    """Entry k (traced) along `axis` of a tile, the axis removed, by a masked sum."""
    return jnp.sum(jnp.where(_index(tile.shape[axis], axis, tile.ndim) == k, tile, 0.0), axis=axis)


def _put(tile, k, value):  # tile (k, ...) with entry k along axis 0 replaced by value (...)
    return jnp.where(_index(tile.shape[0], 0, tile.ndim) == k, value[None], tile)


def _all_finite(tile):  # (block,) (Triton lowers no logical reduction: a minimum of 0s and 1s)
    return jnp.min(jnp.isfinite(tile).astype(tile.dtype), axis=tuple(range(tile.ndim - 1))) > 0


def _any(flags):  # (block,) bool -> () (as _all_finite, by a maximum)
    return jnp.max(flags.astype(jnp.float32)) > 0


def _inf_norm(v):  # a tile or _Rows -> (block,)
    return jax.tree.reduce(jnp.maximum, [jnp.max(jnp.abs(part), axis=0) for part in jax.tree.leaves(v)])


@dataclass(frozen=True)
class _G:
    """A block's G (mp, np, block) in memory and its real row count m; its products run as loops
    over the m rows, one row (np, block) read per step."""

    ref: object
    m: int

    def apply(self, x):  # G x (mp, block)
        def body(k, out):
            return _put(out, k, jnp.sum(self.ref[k] * x, axis=0))

        return jax.lax.fori_loop(0, self.m, body, jnp.zeros((self.ref.shape[0],) + x.shape[1:], x.dtype))

    def transpose(self, v):  # G^T v (np, block), v (mp, block)
        def body(k, acc):
            return acc + self.ref[k] * _pick(v, k)[None]

        return jax.lax.fori_loop(0, self.m, body, jnp.zeros(self.ref.shape[1:], v.dtype))

    def gram(self, H, w):  # H + G^T diag(w) G, rows added in order, H (np, np, block)
        def body(k, H):
            row = self.ref[k]
            return H + (_pick(w, k) * row)[:, None] * row[None, :]

        return jax.lax.fori_loop(0, self.m, body, H)


def _stack_apply(G: _G, x) -> _Rows:  # C x
    return _Rows(G.apply(x), -x, x)


def _stack_transpose(G: _G, v: _Rows):  # C^T v (np, block)
    return G.transpose(v.g) - v.lo + v.up


def _cholesky(H, n):
    """Right-looking Cholesky of the leading n x n block of H (np, np, block): (F, inverse
    diagonal (np, block)), F's strict lower triangle holding L's (above it, garbage)."""
    rows = _index(H.shape[0], 0, 2)
    columns = _index(H.shape[1], 1, 3)

    def body(j, carry):
        F, inverse_diagonal = carry
        c = _pick(F, j, axis=1)  # (np, block) column j of what is left of H
        inverse = 1.0 / jnp.sqrt(_pick(c, j))
        c = jnp.where(rows > j, c * inverse[None], 0.0)  # L's column j below the diagonal
        F = jnp.where(columns == j, c[:, None], F - c[:, None] * c[None, :])
        return F, _put(inverse_diagonal, j, inverse)

    return jax.lax.fori_loop(0, n, body, (H, jnp.zeros(H.shape[1:], H.dtype)))


def _substitute(factor, g, n):
    """H^-1 g (np, block) from _cholesky's factor, by forward then back substitution; the padded
    entries of the result are 0."""
    F, inverse_diagonal = factor
    rows = _index(F.shape[0], 0, 2)

    def forward(j, carry):  # L y = g, a column of L at a time
        r, y = carry
        y_j = _pick(r, j) * _pick(inverse_diagonal, j)
        return r - jnp.where(rows > j, _pick(F, j, axis=1), 0.0) * y_j[None], _put(y, j, y_j)

    _, y = jax.lax.fori_loop(0, n, forward, (g, jnp.zeros_like(g)))

    def back(i, carry):  # L^T x = y, a row of L at a time, from the last
        r, x = carry
        j = n - 1 - i
        x_j = _pick(r, j) * _pick(inverse_diagonal, j)
        return r - jnp.where(rows < j, _pick(F, j, axis=0), 0.0) * x_j[None], _put(x, j, x_j)

    return jax.lax.fori_loop(0, n, back, (y, jnp.zeros_like(y)))[1]


def _weights(pr: ipm.Problem, it: ipm.Iterate, delta):
    """ipm._weights: (W, e) as _Rows."""
    denominator = jax.tree.map(lambda s, z: s + delta * z, it.s, it.z)
    if it.t is not None:
        denominator = denominator._replace(g=denominator.g + it.z.g * (it.t / it.w))
    e = jax.tree.map(lambda p, a: p / a, pr.present, denominator)
    return jax.tree.map(jnp.multiply, it.z, e), e


def _factor(pr: ipm.Problem, W: _Rows, delta, n):
    """fixed._factor: the factor of H = P + G^T W_G G + diag(W_lb + W_ub + delta)."""
    eye = _index(W.lo.shape[0], 0, 3) == _index(W.lo.shape[0], 1, 3)
    H = pr.P + jnp.where(eye, (W.lo + W.up + delta)[None], 0.0)
    return _cholesky(pr.G.gram(H, W.g), n)


def _direction(pr, it, res, factor, W, e, r_c, r_ct, n) -> ipm.Iterate:
    """fixed._direction: the Newton direction for the complementarity targets
    s z + (z ds + s dz) = s z + r_c and, elastic, t w + (w dt + t dw) = t w + r_ct."""
    Wr = jax.tree.map(lambda w, r, e_i, c: w * r + e_i * c, W, res.primal, e, r_c)
    if it.t is not None:
        Wr = Wr._replace(g=Wr.g - W.g * ((r_ct + it.t * res.elastic) / it.w))
    dx = _substitute(factor, -res.dual - _stack_transpose(pr.G, Wr), n)
    C_dx = _stack_apply(pr.G, dx)
    dz = jax.tree.map(lambda w, c, a: w * c + a, W, C_dx, Wr)
    ds = jax.tree.map(lambda r, c: -r - c, res.primal, C_dx)
    if it.t is None:
        return ipm.Iterate(dx, jax.tree.map(jnp.multiply, pr.present, ds), dz, None, None, None)
    dt = (r_ct + it.t * res.elastic + it.t * dz.g) / it.w
    dw = -res.elastic - dz.g
    ds = ds._replace(g=ds.g + dt)
    return ipm.Iterate(dx, jax.tree.map(jnp.multiply, pr.present, ds), dz, None, dt, dw)


def _max_step(it: ipm.Iterate, d: ipm.Iterate):
    """fixed._max_step: (block,) the largest alpha in [0, 1] keeping every slack and multiplier
    of it + alpha d >= 0."""
    def ratio(v, dv):
        negative = dv < 0
        return jnp.min(jnp.where(negative, -v / jnp.where(negative, dv, -1.0), jnp.inf), axis=0)

    ratios = jax.tree.leaves(jax.tree.map(ratio, ipm._positive_pairs(it), ipm._positive_pairs(d)))
    return jnp.minimum(1.0, jax.tree.reduce(jnp.minimum, ratios))


def _complementarity(it: ipm.Iterate):  # (block,) sum of s z (+ t w)
    products = [jax.tree.map(jnp.multiply, u, v) for u, v in ipm._positive_pairs(it)]
    return jax.tree.reduce(jnp.add, [jnp.sum(p, axis=0) for p in jax.tree.leaves(products)])


def _mehrotra_step(pr: ipm.Problem, pairs, it: ipm.Iterate, res: ipm.Residuals, delta, real, n):
    """fixed._mehrotra_step: (next iterate, the direction taken); real (mp, 1) marks G's rows
    that are not padding (in the elastic mode, the padded rows' t stays 0)."""
    W, e = _weights(pr, it, delta)
    factor = _factor(pr, W, delta, n)
    mu = _complementarity(it) / pairs
    tw = None if it.t is None else it.t * it.w
    affine = _direction(pr, it, res, factor, W, e, jax.tree.map(lambda s, z: -s * z, it.s, it.z),
                        None if tw is None else -tw, n)
    alpha = _max_step(it, affine)
    mu_affine = _complementarity(ipm._axpy(alpha, affine, it)) / pairs
    sigma_mu = jnp.clip(mu_affine / mu, 0.0, 1.0) ** 3 * mu
    corrected = _direction(
        pr, it, res, factor, W, e,
        jax.tree.map(lambda p, s, z, ds, dz: p * (sigma_mu - s * z - ds * dz), pr.present, it.s, it.z, affine.s,
                     affine.z),
        None if tw is None else real * (sigma_mu - tw - affine.t * affine.w), n)
    alpha = jnp.minimum(1.0, ipm._STEP_TO_BOUNDARY * _max_step(it, corrected))
    return ipm._axpy(alpha, corrected, it), corrected


def _step(pr: ipm.Problem, pairs, it: ipm.Iterate, tol, delta, norms, real, n):
    """One iteration of fixed._iterate's loop: (next iterate, whether the member moved to it,
    the direction computed). P x, C x and C^T z serve both the residuals (fixed._residuals) and
    the SOLVED test (fixed._solved); norms (block,) are |d|_inf, |q|_inf and |penalty|_inf."""
    norm_d, norm_q, norm_penalty = norms
    Px, Cx, CTz = jnp.sum(pr.P * it.x[None], axis=1), _stack_apply(pr.G, it.x), _stack_transpose(pr.G, it.z)
    primal = jax.tree.map(lambda a, s, d: a + s - d, Cx, it.s, pr.d)
    objective = jnp.sum(it.x * (0.5 * Px + pr.q), axis=0)
    dual = Px + pr.q + CTz
    dual_residual = _inf_norm(dual)
    elastic = None
    if it.t is not None:
        primal = primal._replace(g=primal.g - it.t)
        elastic = it.z.g + it.w - pr.penalty
        objective = objective + jnp.sum(pr.penalty * it.t, axis=0)
        dual_residual = jnp.maximum(dual_residual, _inf_norm(elastic) / (1.0 + norm_penalty))
    res = ipm.Residuals(dual=dual, primal=jax.tree.map(jnp.multiply, pr.present, primal), equality=None,
                        elastic=elastic)
    primal_scale = 1.0 + jnp.maximum(norm_d, _inf_norm(jax.tree.map(jnp.multiply, pr.present, Cx)))
    dual_scale = 1.0 + jnp.maximum(jnp.maximum(norm_q, _inf_norm(Px)), _inf_norm(CTz))
    solved = ((_inf_norm(res.primal) <= tol * primal_scale)
              & (dual_residual <= tol * dual_scale)
              & (_complementarity(it) <= tol * (1.0 + jnp.abs(objective))))
    new, direction = _mehrotra_step(pr, pairs, it, res, delta, real, n)
    finite = jax.tree.reduce(jnp.logical_and, [_all_finite(v) for v in jax.tree.leaves((new, direction))])
    return new, ~solved & finite, direction


class _Inputs(NamedTuple):  # one block's inputs (module comment's shapes)
    P: object  # (np, np, block)
    q: object  # (np, block)
    G: object  # (mp, np, block)
    d: _Rows
    present: _Rows
    penalty: object  # (mp, block) or None
    pairs: object  # (block,)
    start: ipm.Iterate  # x (np, block), s and z _Rows, t and w (mp, block) or None
    iterations: object  # (1,) int32
    tol: object  # (1,)
    delta: object  # (1,)


class _Outputs(NamedTuple):
    last: ipm.Iterate  # x, s, z (and t, w)
    taken: object  # (block,) int32
    dx: object  # (np, block) the last direction's x
    dz: _Rows  # and z


def _kernel(treedef, n, m, *refs):
    """One block: the iterations from the start iterate (ending once none of the block's members
    moves: fixed.while_moving), every direction stored to dx, dz as it is computed (zeros before
    the first, as fixed._iterate starts from), which keeps it out of the loop's carry."""
    inputs, outputs = jax.tree.unflatten(treedef, refs)
    load = partial(jax.tree.map, lambda ref: ref[...])
    pr = ipm.Problem(P=inputs.P[...], q=inputs.q[...], G=_G(inputs.G, m), d=load(inputs.d),
                     present=load(inputs.present), A=None, b=None,
                     penalty=None if inputs.penalty is None else inputs.penalty[...])
    real = (_index(inputs.G.shape[0], 0, 2) < m).astype(pr.q.dtype)
    norms = (_inf_norm(pr.d), _inf_norm(pr.q), 0.0 if pr.penalty is None else _inf_norm(real * pr.penalty))
    pairs, tol, delta = inputs.pairs[...], inputs.tol[0], inputs.delta[0]

    def store(refs, values):
        for ref, value in zip(jax.tree.leaves(refs), jax.tree.leaves(values)):
            ref[...] = value

    def iteration(carry):
        it, taken = carry
        new, move, direction = _step(pr, pairs, it, tol, delta, norms, real, n)
        store((outputs.dx, outputs.dz), (direction.x, direction.z))
        return (jax.tree.map(lambda a, b: jnp.where(move, a, b), new, it), taken + move), move

    start = load(inputs.start)
    store((outputs.dx, outputs.dz), jax.tree.map(jnp.zeros_like, (start.x, start.z)))
    first = (start, jnp.zeros(pairs.shape, jnp.int32))
    (it, taken), _ = fixed.while_moving(inputs.iterations[0], iteration, first, busy=_any)
    store((outputs.last, outputs.taken), (it, taken))


def _power_of_2(k):
    return 1 << max(0, k - 1).bit_length()


@dataclass(frozen=True)
class _PallasLoop:
    """fixed._iterate's signature and return, run as one pallas_call over blocks of `block`
    members and `warps` warps (the batch padded to a multiple of it with copies of its last member,
    the small axes to powers of 2). Frozen, so that fixed._solve_batch's jit, to which it is
    static, caches on (block, warps, interpret)."""

    block: int
    warps: int
    interpret: bool

    def __call__(self, pr: ipm.Problem, pairs, start: ipm.Iterate, iterations, tol, delta):
        (m, n), B = pr.G.shape[:2], pairs.shape[0]
        mp, np_, padded = _power_of_2(m), _power_of_2(n), B + (-B % self.block)

        def pad(a, *sizes, value=0.0):  # small axes to `sizes` with `value`, the batch with its last member
            a = jnp.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, padded - B)], mode="edge")
            return jnp.pad(a, [(0, s - k) for s, k in zip(sizes, a.shape)] + [(0, 0)], constant_values=value)

        def rows(v, absent):  # a stacked (M, B) array as padded _Rows
            return _Rows(pad(v[:m], mp, value=absent), pad(v[m:m + n], np_, value=absent),
                         pad(v[m + n:], np_, value=absent))

        elastic = start.t is not None
        start = ipm.Iterate(pad(start.x, np_), rows(start.s, 1.0), rows(start.z, 0.0), None,
                            pad(start.t, mp) if elastic else None, pad(start.w, mp, value=1.0) if elastic else None)
        inputs = _Inputs(P=pad(pr.P, np_, np_), q=pad(pr.q, np_), G=pad(pr.G, mp, np_), d=rows(pr.d, 0.0),
                         present=rows(pr.present, 0.0), penalty=pad(pr.penalty, mp, value=1.0) if elastic else None,
                         pairs=pad(pairs), start=start, iterations=jnp.reshape(iterations, (1,)),
                         tol=jnp.reshape(tol, (1,)), delta=jnp.reshape(delta, (1,)))
        like = partial(jax.tree.map, lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype))
        out_shape = _Outputs(last=like(start), taken=jax.ShapeDtypeStruct((padded,), jnp.int32), dx=like(start.x),
                             dz=like(start.z))

        def spec(a):  # (..., padded) arrays in blocks (..., block) along the last axis; (1,) whole
            if a.shape == (1,):
                return pl.BlockSpec((1,), lambda b: (0,))
            leading = (0,) * (a.ndim - 1)
            return pl.BlockSpec(a.shape[:-1] + (self.block,), lambda b: leading + (b,))

        flat_in, flat_out = jax.tree.leaves(inputs), jax.tree.leaves(out_shape)
        treedef = jax.tree.structure((inputs, out_shape))
        outputs = pl.pallas_call(
            partial(_kernel, treedef, n, m), grid=(padded // self.block,), out_shape=flat_out,
            in_specs=[spec(a) for a in flat_in], out_specs=[spec(o) for o in flat_out],
            compiler_params=pltriton.CompilerParams(num_warps=self.warps, num_stages=1),
            interpret=self.interpret,
        )(*flat_in)
        out = jax.tree.unflatten(jax.tree.structure(out_shape), outputs)

        def unpad(v, k):
            return v[:k, :B]

        def stacked(v: _Rows):
            return jnp.concatenate([unpad(v.g, m), unpad(v.lo, n), unpad(v.up, n)])

        last = out.last
        it = ipm.Iterate(unpad(last.x, n), stacked(last.s), stacked(last.z), pr.b,
                         unpad(last.t, m) if elastic else None, unpad(last.w, m) if elastic else None)
        return it, out.taken[:B], unpad(out.dx, n), stacked(out.dz)


def solve_qp_pallas(P, q, G, h, lb, ub, *, iterations=15, tol=None, tol_inf=None, regularization=None,
                    elastic=False, penalty=1e4, warm_start=None, ruiz_passes=None, scale_cost=None, block=32,
                    warps=4, interpret=False) -> Solution:
    """solve_qp_fixed (same arguments, options, semantics and Solution; the batch axis leads
    every argument: P (B, n, n), q (B, n), G (B, m, n) with m >= 1, h (B, m), lb and ub (B, n))
    with its iterations in one Pallas Triton kernel (module docstring), for a CUDA GPU.

    block: members per program, a power of 2; the batch is padded to a multiple of it.
    warps: a program's warps of 32 threads (Triton's num_warps), a power of 2; Triton spreads a
    block's tiles over them (block 32 with 1 warp: a thread a member).
    interpret: run the kernel in Pallas's HLO interpreter instead, on any backend (for tests on
    the CPU). Jit-able with elastic, ruiz_passes, scale_cost, block, warps and interpret static.
    """
    for name, value in (("block", block), ("warps", warps)):
        if value < 1 or value & (value - 1):
            raise ValueError(f"{name} must be a power of 2, got {value}")
    if jnp.shape(G)[-2] == 0:
        raise ValueError("solve_qp_pallas needs at least one row of G")
    return fixed._solve(_PallasLoop(block, warps, interpret), P, q, G, h, lb, ub, iterations, tol, tol_inf, regularization,
                        elastic, penalty, warm_start, ruiz_passes, scale_cost)
