"""Small dense solves and products unrolled into elementwise operations, for batches.

Under jax.vmap, jnp.linalg.solve, inv and cholesky become batched LAPACK calls on a CPU and
cuSOLVER/cuBLAS calls on a GPU: one library kernel each (an LU, its pivots, two triangular
solves), reading and writing the whole batch, none fused with its neighbours. Written out entry by
entry, a small solve is a few hundred multiply-adds that XLA fuses with the code around it. The
functions take arrays whose leading axes are the matrix's (H (n, n, ...), b (n, ...)), or nested
lists of entries; any trailing axes are batch axes (fixed.py's batch-last layout), and under vmap
the entries are scalars.
"""

import jax.numpy as jnp


def _subtract_products(a, u, v):  # a - u[0] v[0] - u[1] v[1] - ... over the shorter list
    for u_k, v_k in zip(u, v):
        a = a - u_k * v_k
    return a


def cholesky(H, floor=None):
    """Unrolled Cholesky of a symmetric positive definite H (n, n, ...), or of nested lists H[i][j]
    (it reads the lower triangle): (L, inverse_diagonal) with L[i][j] for j < i and
    inverse_diagonal[j] = 1 / L_jj, all the substitutions need. A non-positive pivot gives NaN,
    unless `floor` is given: then a pivot at most floor x H_jj (a definite H that rounding made
    look singular) drops its direction, 1 / L_jj taken as 0, so the solve leaves that component
    of the answer out instead of returning NaN (the modified Cholesky of interior-point codes,
    S. Wright, "Modified Cholesky factorizations in interior-point algorithms for linear
    programming", SIAM J. Optim. 1999).
    Here and in `substitute`, each entry starts from the data and subtracts one product at a time,
    as LAPACK does: in float32 that is markedly more accurate than subtracting a separately
    accumulated sum (measured: 0.3% of random controller QPs stall unconverged in fixed.py the
    other way, 0.01% this way)."""
    n = len(H)
    L = [[None] * i for i in range(n)]
    inverse_diagonal = [None] * n
    for j in range(n):
        pivot = _subtract_products(H[j][j], L[j], L[j])
        if floor is None:
            inverse_diagonal[j] = 1.0 / jnp.sqrt(pivot)
        else:
            kept = pivot > floor * H[j][j]
            inverse_diagonal[j] = jnp.where(kept, 1.0 / jnp.sqrt(jnp.where(kept, pivot, 1.0)), 0.0)
        for i in range(j + 1, n):
            L[i][j] = _subtract_products(H[i][j], L[i], L[j]) * inverse_diagonal[j]
    return L, inverse_diagonal


def substitute(factor, g):
    """H^-1 g as a list of n entries, g (n, ...) or such a list, by unrolled forward and back
    substitution on `cholesky`'s factor of H."""
    L, inverse_diagonal = factor
    n = len(inverse_diagonal)
    y = []
    for i in range(n):  # L y = g
        y.append(_subtract_products(g[i], L[i], y) * inverse_diagonal[i])
    x = [None] * n
    for i in reversed(range(n)):  # L^T x = y
        x[i] = _subtract_products(y[i], [L[k][i] for k in range(i + 1, n)], x[i + 1:]) * inverse_diagonal[i]
    return x


def solve_spd(H, b):
    """H^-1 b (n, ...) for a symmetric positive definite H (n, n, ...) (a mass matrix)."""
    return jnp.stack(substitute(cholesky(H), b))


def inv3(A):
    """A^-1 (3, 3) of an invertible A (3, 3) by its adjugate: the rows of the inverse are the cross
    products of A's columns, over det A."""
    a0, a1, a2 = A[:, 0], A[:, 1], A[:, 2]
    rows = jnp.stack([jnp.cross(a1, a2), jnp.cross(a2, a0), jnp.cross(a0, a1)])
    return rows / jnp.sum(a0 * rows[0])


def matmul(a, b):
    """a @ b for small a (..., i, k) or (k,) and b (..., k, j) or (k,), as a multiply and a sum
    over k. Under jax.vmap a matrix product is a batched dot, which XLA:GPU makes a GEMM kernel of
    its own (a Triton fusion, autotuned when compiled) that reads and writes the whole batch; a
    3 x 3 product of rotations is 27 multiply-adds, which this way fuse with the code around them."""
    if jnp.ndim(b) == 1:
        return jnp.sum(a * b, axis=-1)
    if jnp.ndim(a) == 1:
        return jnp.sum(a[:, None] * b, axis=-2)
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def einsum(spec, *operands):
    """jnp.einsum(spec, *operands) for small operands, as matmul does it: one broadcast product,
    summed over the indices the output drops (no index may repeat within an operand)."""
    terms, output = spec.replace(" ", "").split("->")
    terms = terms.split(",")
    order = list(output) + [c for c in dict.fromkeys("".join(terms)) if c not in output]
    product = 1
    for term, x in zip(terms, operands, strict=True):
        assert len(set(term)) == len(term), f"einsum: index repeated within {term!r}"
        ranked = sorted(term, key=order.index)
        x = jnp.transpose(x, [term.index(c) for c in ranked])
        product = product * jnp.reshape(x, [x.shape[ranked.index(c)] if c in term else 1 for c in order])
    return jnp.sum(product, axis=tuple(range(len(output), len(order))))
