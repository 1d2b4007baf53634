"""`solve_qp_pallas`: solve_qp_fixed with all its iterations in one Pallas kernel (Triton, GPU).

Why. solve_qp_fixed's iteration is elementwise over the batch, yet XLA splits it into 78
fusions per iteration (counted on an H200, docs/benchmarks.md) that pass the (B,) intermediates
(the unrolled Cholesky's entries, the row products) through GPU memory, so the iteration is bound
by memory traffic. Here one pallas_call
runs every iteration: the grid is 1-D over blocks of `block` members, one member per GPU thread.
Each scalar entry of a member's data or iterate is a (block,) vector, loaded from fixed.py's
batch-last arrays (P_ref[i, j, :]) and kept in registers (at worst spilled to local memory,
which L1 caches); matrices and stacked rows are Python lists of such vectors, so every traced
operation is elementwise on (block,) vectors, all that Triton lowers well (it has no slicing,
concatenation or reduction along a short axis of a register tensor). The exception is G: its
products (G x, G^T v, G^T W G) run in loops over its rows that load one row at a time (_Rows),
which halves the kernel's code (about 9,300 traced operations per iteration at the controller's
shape against 18,000 unrolled; 35,000 Triton operations against 45,000, most of the rest
address arithmetic), for Triton's compile time, at the price of reading G from cache seven
times per iteration. (The unrolled kernel did not compile and run within 80 s on an H100.)

The iteration is fixed.py's, operation for operation in the same order (its unrolled Cholesky
and substitutions are called as they are; the products, residuals, weights, directions, step
lengths and the SOLVED test are restated here on lists), with fixed.py's rule that a member stops
moving once solved or when a step is non-finite. Everything outside the loop is fixed.py's too:
equilibration, starting point, classification, unscaling (fixed._solve with this loop). On the
same inputs both agree to rounding (summation order inside XLA's reductions may differ; on
the GPU, Triton contracts products and sums into FMAs and divides to within 2 ulp in float32).
Triton's minimum and maximum ignore a NaN operand where XLA's return it; the finiteness test
reads every entry of the new iterate and of the direction, so a NaN still stops its member.

Scope: problems with at least one row of G, in the plain and the elastic mode (the elastic
relaxation t of the G rows and its multipliers w are further lists of vectors, with fixed.py's
arithmetic on them). Float32 and float64 alike.
"""

from dataclasses import dataclass
from functools import partial, reduce

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from slidebal.qp import fixed, ipm, unrolled
from slidebal.qp.types import Solution

# Throughout: a vector is a (block,) array, one entry per member of the block; a list of k vectors
# stands for one of fixed.py's (k, B) arrays, a list of lists for (k, l, B). n, m and M = m + 2n as
# in fixed.py; ipm.Problem, ipm.Iterate and ipm.Residuals hold such lists (A, b, y and equality
# empty; t, w, elastic and penalty lists of m vectors in the elastic mode, else None).


def _sum(vectors):  # left to right
    return reduce(jnp.add, vectors)


def _dot(u, v):  # sum_k u_k v_k
    return _sum([a * b for a, b in zip(u, v)])


def _inf_norm(v):
    return reduce(jnp.maximum, [jnp.abs(a) for a in v])


def _matvec(P, x):  # P (k, n) lists, x (n,) -> (k,)
    return [_dot(row, x) for row in P]


@dataclass(frozen=True)
class _Rows:
    """A block's G, read one row at a time inside loops over its m rows, so that the kernel's
    code holds one row's arithmetic instead of m rows' (unrolled, the G products are most of an
    iteration's operations: module docstring). Vectors with one entry per row pass into and out
    of those loops through `scratch`, a (m, block) output used as working memory (each thread
    reads back only its own column)."""

    G: object  # ref (m, n, block)
    scratch: object  # ref (m, block)

    @property
    def m(self) -> int:
        return self.G.shape[0]

    @property
    def n(self) -> int:
        return self.G.shape[1]

    def row(self, i):  # row i (traced) as n vectors
        return [self.G[i, j, :] for j in range(self.n)]

    def put(self, vectors):  # the first m vectors into scratch
        for i in range(self.m):
            self.scratch[i, :] = vectors[i]

    def loop(self, body, carry, start=0):  # body(i, row i, carry) -> carry, over rows start.. in order
        return jax.lax.fori_loop(start, self.m, lambda i, c: body(i, self.row(i), c), carry)

    def apply(self, x):  # G x, m vectors
        def body(i, row, carry):
            self.scratch[i, :] = _dot(row, x)
            return carry

        self.loop(body, 0)
        return [self.scratch[i, :] for i in range(self.m)]

    def transpose(self, v):  # G^T v_G, n vectors, from v's first m entries
        self.put(v)
        def body(i, row, acc):
            v_i = self.scratch[i, :]
            return [a + g * v_i for a, g in zip(acc, row)]

        return self.loop(body, [v[0] * g for g in self.row(0)], start=1)

    def gram(self, H, W):  # H + G^T diag(W_G) G on H's lower triangle H[j][k], k <= j, a row at a time
        self.put(W)

        def body(i, row, H):
            w_i = self.scratch[i, :]
            wg = [w_i * g for g in row]
            return [[H[j][k] + wg[j] * row[k] for k in range(j + 1)] for j in range(self.n)]

        return self.loop(body, H)


def _stack_apply(G: _Rows, x):  # C x (M,) = [G x; -x; x]
    return G.apply(x) + [-a for a in x] + list(x)


def _stack_transpose(G: _Rows, v):  # C^T v (n,) = G^T v_G - v_lb + v_ub
    m, n = G.m, G.n
    return [a - v[m + j] + v[m + n + j] for j, a in enumerate(G.transpose(v))]


def _on_G_rows(f, v, *rows):
    """v (M,) with its first m entries (the G rows) replaced by f(v_i, *rows_i); rows (m,) or
    longer, of which the first m entries are read, m being the shortest's length."""
    m = min(len(r) for r in rows)
    return [f(*args) for args in zip(v[:m], *rows)] + v[m:]


def _weights(pr: ipm.Problem, it: ipm.Iterate, delta):
    """fixed._weights: (W, e) of (M,)."""
    denominator = [s + delta * z for s, z in zip(it.s, it.z)]
    if it.t is not None:
        denominator = _on_G_rows(lambda a, z, t, w: a + z * (t / w), denominator, it.z, it.t, it.w)
    e = [p / a for p, a in zip(pr.present, denominator)]
    return [z * e_i for z, e_i in zip(it.z, e)], e


def _factor(pr: ipm.Problem, W, delta):
    """fixed._factor: unrolled.cholesky of H = P + G^T W_G G + diag(W_lb + W_ub + delta), whose lower
    triangle H[j][k], k <= j, sums the rows' products (W_i G_ij) G_ik one at a time, in row order."""
    m, n = pr.G.m, len(pr.q)
    H = [[pr.P[j][k] + (W[m + j] + W[m + n + j] + delta) if k == j else pr.P[j][k] for k in range(j + 1)]
         for j in range(n)]
    return unrolled.cholesky(pr.G.gram(H, W))


def _direction(pr: ipm.Problem, it: ipm.Iterate, res: ipm.Residuals, factor, W, e, r_c, r_ct) -> ipm.Iterate:
    """fixed._direction: the Newton direction for the complementarity targets
    s z + (z ds + s dz) = s z + r_c (M,) and, elastic, t w + (w dt + t dw) = t w + r_ct (m,)."""
    Wr = [w * r + e_i * c for w, r, e_i, c in zip(W, res.primal, e, r_c)]
    if it.t is not None:
        Wr = _on_G_rows(lambda a, w_i, c, t, r, w: a - w_i * ((c + t * r) / w), Wr, W, r_ct, it.t, res.elastic, it.w)
    dx = unrolled.substitute(factor, [-a - b for a, b in zip(res.dual, _stack_transpose(pr.G, Wr))])
    C_dx = _stack_apply(pr.G, dx)
    dz = [w * c + a for w, c, a in zip(W, C_dx, Wr)]
    ds = [-r - c for r, c in zip(res.primal, C_dx)]
    if it.t is None:
        return ipm.Iterate(dx, [p * a for p, a in zip(pr.present, ds)], dz, [], None, None)
    dt = [(c + t * r + t * a) / w for c, t, r, a, w in zip(r_ct, it.t, res.elastic, dz, it.w)]
    dw = [-r - a for r, a in zip(res.elastic, dz)]
    ds = _on_G_rows(lambda a, b: a + b, ds, dt)
    return ipm.Iterate(dx, [p * a for p, a in zip(pr.present, ds)], dz, [], dt, dw)


def _pair_entries(it: ipm.Iterate):  # every slack and multiplier kept positive, one list
    return [v for pair in ipm._positive_pairs(it) for part in pair for v in part]


def _max_step(it: ipm.Iterate, d: ipm.Iterate):
    """fixed._max_step: the largest alpha in [0, 1] keeping s + alpha ds and z + alpha dz >= 0."""
    def ratio(v, dv):
        negative = dv < 0
        return jnp.where(negative, -v / jnp.where(negative, dv, -1.0), jnp.inf)

    return jnp.minimum(1.0, reduce(jnp.minimum, [ratio(v, dv) for v, dv in zip(_pair_entries(it), _pair_entries(d))]))


def _complementarity(it: ipm.Iterate):  # sum of s z (+ t w)
    return _sum([_dot(u, v) for u, v in ipm._positive_pairs(it)])


def _mehrotra_step(pr: ipm.Problem, pairs, it: ipm.Iterate, res: ipm.Residuals, delta):
    """fixed._mehrotra_step: (next iterate, the direction taken)."""
    W, e = _weights(pr, it, delta)
    factor = _factor(pr, W, delta)
    mu = _complementarity(it) / pairs
    tw = None if it.t is None else [t * w for t, w in zip(it.t, it.w)]
    affine = _direction(pr, it, res, factor, W, e, [-s * z for s, z in zip(it.s, it.z)],
                        None if tw is None else [-a for a in tw])
    alpha = _max_step(it, affine)
    mu_affine = _complementarity(ipm._axpy(alpha, affine, it)) / pairs
    sigma_mu = jnp.clip(mu_affine / mu, 0.0, 1.0) ** 3 * mu
    corrected = _direction(pr, it, res, factor, W, e,
                           [p * (sigma_mu - s * z - ds * dz)
                            for p, s, z, ds, dz in zip(pr.present, it.s, it.z, affine.s, affine.z)],
                           None if tw is None else [sigma_mu - a - dt * dw for a, dt, dw in zip(tw, affine.t, affine.w)])
    alpha = jnp.minimum(1.0, ipm._STEP_TO_BOUNDARY * _max_step(it, corrected))
    return ipm._axpy(alpha, corrected, it), corrected


def _step(pr: ipm.Problem, pairs, it: ipm.Iterate, tol, delta, norm_d, norm_q):
    """One iteration of fixed._iterate's loop: (next iterate, whether the member moved to it,
    the direction computed). The products P x, C x, C^T z serve both the residuals
    (fixed._residuals) and the SOLVED test (fixed._solved); norm_d, norm_q are |d|_inf, |q|_inf."""
    Px, Cx, CTz = _matvec(pr.P, it.x), _stack_apply(pr.G, it.x), _stack_transpose(pr.G, it.z)
    primal = [a + s - d for a, s, d in zip(Cx, it.s, pr.d)]
    objective = _dot(it.x, [0.5 * a + b for a, b in zip(Px, pr.q)])
    dual = [a + b + c for a, b, c in zip(Px, pr.q, CTz)]
    dual_residual = _inf_norm(dual)
    elastic = None
    if it.t is not None:
        primal = _on_G_rows(lambda a, t: a - t, primal, it.t)
        elastic = [z + w - p for z, w, p in zip(it.z, it.w, pr.penalty)]
        objective = objective + _dot(pr.penalty, it.t)
        dual_residual = jnp.maximum(dual_residual, _inf_norm(elastic) / (1.0 + _inf_norm(pr.penalty)))
    res = ipm.Residuals(dual=dual, primal=[p * a for p, a in zip(pr.present, primal)], equality=[], elastic=elastic)
    primal_scale = 1.0 + jnp.maximum(norm_d, _inf_norm([p * a for p, a in zip(pr.present, Cx)]))
    dual_scale = 1.0 + jnp.maximum(jnp.maximum(norm_q, _inf_norm(Px)), _inf_norm(CTz))
    solved = ((_inf_norm(res.primal) <= tol * primal_scale)
              & (dual_residual <= tol * dual_scale)
              & (_complementarity(it) <= tol * (1.0 + jnp.abs(objective))))
    new, direction = _mehrotra_step(pr, pairs, it, res, delta)
    finite = reduce(jnp.logical_and, [jnp.isfinite(v) for v in jax.tree.leaves((new, direction))])
    return new, ~solved & finite, direction


def _load(ref):
    """A block ref (k, ..., block) as nested lists of (block,) vectors, one load per entry."""
    def entries(index):
        if len(index) == len(ref.shape) - 1:
            return ref[index + (slice(None),)]
        return [entries(index + (i,)) for i in range(ref.shape[len(index)])]

    return entries(())


def _kernel(elastic, *refs):
    """One block of `block` members. Inputs: P (n, n, block), q (n, block), G (m, n, block), d
    and present (M, block), pairs (block,) (ipm._pair_count), the start x (n, block), s and z
    (M, block), if `elastic` (static) the penalty (m, block) and the start t and w (m, block),
    then iterations (int32), tol, delta, each (1,). Outputs: the last iterate's x, s, z (and t,
    w), the steps taken (block,) int32, the last direction's x and z, and _Rows's scratch (m, block).

    The loop carries the iterate and the steps taken. The problem data are loaded in the loop
    body, where they are used, rather than held in registers across iterations; the direction,
    which the loop never reads back, is stored to dx_out, dz_out in every iteration (zeros
    before the first, as fixed._iterate starts from) instead of occupying registers in the carry."""
    refs = list(refs)
    P_ref, q_ref, G_ref, d_ref, present_ref, pairs_ref, x_ref, s_ref, z_ref = [refs.pop(0) for _ in range(9)]
    penalty_ref, t_ref, w_ref = [refs.pop(0) for _ in range(3)] if elastic else (None, None, None)
    iterations_ref, tol_ref, delta_ref, x_out, s_out, z_out = [refs.pop(0) for _ in range(6)]
    t_out, w_out = [refs.pop(0) for _ in range(2)] if elastic else (None, None)
    taken_out, dx_out, dz_out, scratch = refs
    tol, delta = tol_ref[0], delta_ref[0]
    norm_d, norm_q = _inf_norm(_load(d_ref)), _inf_norm(_load(q_ref))
    pairs = pairs_ref[:]

    def store(ref, vectors):
        for i, v in enumerate(vectors):
            ref[i, :] = v

    def iteration(_, carry):
        it, taken = carry
        pr = ipm.Problem(P=_load(P_ref), q=_load(q_ref), G=_Rows(G_ref, scratch), d=_load(d_ref),
                         present=_load(present_ref), A=[], b=[], penalty=_load(penalty_ref) if elastic else None)
        new, move, direction = _step(pr, pairs, it, tol, delta, norm_d, norm_q)
        store(dx_out, direction.x)
        store(dz_out, direction.z)
        return jax.tree.map(lambda a, b: jnp.where(move, a, b), new, it), taken + move

    start = ipm.Iterate(_load(x_ref), _load(s_ref), _load(z_ref), [],
                        _load(t_ref) if elastic else None, _load(w_ref) if elastic else None)
    zeros = jnp.zeros_like(pairs)
    store(dx_out, [zeros] * len(start.x))
    store(dz_out, [zeros] * len(start.z))
    it, taken = jax.lax.fori_loop(0, iterations_ref[0], iteration, (start, jnp.zeros(pairs.shape, jnp.int32)))
    for ref, vectors in zip((x_out, s_out, z_out, t_out, w_out), (it.x, it.s, it.z, it.t, it.w)):
        if ref is not None:
            store(ref, vectors)
    taken_out[:] = taken


def _batch_block_spec(shape, block):  # (..., B) arrays in blocks (..., block) along the last axis
    leading = (0,) * (len(shape) - 1)
    return pl.BlockSpec(shape[:-1] + (block,), lambda b: leading + (b,))


@dataclass(frozen=True)
class _PallasLoop:
    """fixed._iterate's signature and return, run as one pallas_call over blocks of `block`
    members (the batch padded to a multiple of it with copies of its last member). Frozen, so
    that fixed._solve_batch's jit, to which it is static, caches on (block, interpret)."""

    block: int
    interpret: bool

    def __call__(self, pr: ipm.Problem, pairs, start: ipm.Iterate, iterations, tol, delta):
        (n, m, M), B = (pr.q.shape[0], pr.G.shape[0], pr.d.shape[0]), pairs.shape[0]
        padded = B + (-B % self.block)
        elastic = start.t is not None

        def pad(a):
            return jnp.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, padded - B)], mode="edge")

        batched = (pr.P, pr.q, pr.G, pr.d, pr.present, pairs, start.x, start.s, start.z)
        batched = [pad(a) for a in batched + ((pr.penalty, start.t, start.w) if elastic else ())]
        scalars = [jnp.reshape(v, (1,)) for v in (iterations, tol, delta)]
        dtype = pr.q.dtype
        iterate_shapes = ((n, padded), (M, padded), (M, padded)) + ((m, padded),) * (2 if elastic else 0)
        out_shape = [jax.ShapeDtypeStruct(shape, dtype) for shape in iterate_shapes]
        out_shape += [jax.ShapeDtypeStruct((padded,), jnp.int32)]
        out_shape += [jax.ShapeDtypeStruct(shape, dtype) for shape in ((n, padded), (M, padded), (m, padded))]
        outputs = pl.pallas_call(
            partial(_kernel, elastic), grid=(padded // self.block,), out_shape=out_shape,
            in_specs=[_batch_block_spec(a.shape, self.block) for a in batched]
            + [pl.BlockSpec((1,), lambda b: (0,))] * len(scalars),
            out_specs=[_batch_block_spec(o.shape, self.block) for o in out_shape],
            # one member per thread (up to 32 warps); no dot products to pipeline
            compiler_params=pltriton.CompilerParams(num_warps=min(32, max(1, self.block // 32)), num_stages=1),
            interpret=self.interpret,
        )(*batched, *scalars)
        outputs = [a[..., :B] for a in outputs]
        x, s, z = outputs[:3]
        t, w = outputs[3:5] if elastic else (None, None)
        taken, dx, dz = outputs[-4:-1]  # the last is _Rows's scratch
        return ipm.Iterate(x, s, z, start.y, t, w), taken, dx, dz


def solve_qp_pallas(P, q, G, h, lb, ub, *, iterations=15, tol=None, tol_inf=None, regularization=None,
                    elastic=False, penalty=1e4, warm_start=None, ruiz_passes=None, scale_cost=None, block=128,
                    interpret=False) -> Solution:
    """solve_qp_fixed (same arguments, options, semantics and Solution; the batch axis leads
    every argument: P (B, n, n), q (B, n), G (B, m, n) with m >= 1, h (B, m), lb and ub (B, n))
    with its iterations in one Pallas Triton kernel (module docstring), for a CUDA GPU.

    block: members per program, a power of 2 (one per thread: block / 32 warps, at most 32); the
    batch is padded to a multiple of it. interpret: run the kernel in Pallas's HLO interpreter
    instead, on any backend (for tests on the CPU). Compile that program with XLA's fusion pass
    off, compiler_options={"xla_disable_hlo_passes": "fusion"} on the outermost jax.jit: XLA:CPU's
    fusion duplicates the unrolled kernel into hundreds of large fusions (minutes and more than
    20 GB to compile at the controller shape), without it it compiles in about 30 s. Jit-able
    with elastic, ruiz_passes, scale_cost, block and interpret static.
    """
    if block < 1 or block & (block - 1):
        raise ValueError(f"block must be a power of 2, got {block}")
    if jnp.shape(G)[-2] == 0:
        raise ValueError("solve_qp_pallas needs at least one row of G")
    return fixed._solve(_PallasLoop(block, interpret), P, q, G, h, lb, ub, iterations, tol, tol_inf, regularization,
                        elastic, penalty, warm_start, ruiz_passes, scale_cost)
