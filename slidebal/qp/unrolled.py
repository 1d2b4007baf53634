"""Small dense solves unrolled into elementwise operations, for batches.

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


def cholesky(H):
    """Unrolled Cholesky of a symmetric positive definite H (n, n, ...), or of nested lists H[i][j]
    (it reads the lower triangle): (L, inverse_diagonal) with L[i][j] for j < i and
    inverse_diagonal[j] = 1 / L_jj, all the substitutions need. A non-positive pivot gives NaN.
    Here and in `substitute`, each entry starts from the data and subtracts one product at a time,
    as LAPACK does: in float32 that is markedly more accurate than subtracting a separately
    accumulated sum (measured: 0.3% of random controller QPs stall unconverged in fixed.py the
    other way, 0.01% this way)."""
    n = len(H)
    L = [[None] * i for i in range(n)]
    inverse_diagonal = [None] * n
    for j in range(n):
        inverse_diagonal[j] = 1.0 / jnp.sqrt(_subtract_products(H[j][j], L[j], L[j]))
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
    return rows / jnp.dot(a0, rows[0])
