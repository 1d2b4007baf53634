"""The Newton system of the interior-point method: the stacked constraint operator and the
Cholesky factorization of the reduced (normal) matrix.

All inequalities are stacked as C x <= d with C = [G; -I; I] and d = [h; -lb; ub] (M = m + 2n
rows), but C is never formed: the bound rows act through diagonals. Eliminating the slacks and
inequality multipliers from the Newton system leaves, with row weights W (M,) >= 0,

    [H  A^T] [dx]   [g]          H = P + G^T W_G G + diag(W_lb + W_ub) + delta_p I   (n, n)
    [A  -delta_d I] [dy] = [r]

H is factored by Cholesky (n is small); equalities go through the Schur complement
S = A H^-1 A^T + delta_d I (p, p), also by Cholesky. The small regularizations delta_p,
delta_d (and the cap W <= 1 / delta of ipm.py) keep both factorizations defined and accurate
enough for a singular P, rank-deficient A, duplicate rows and float32; the interior-point
residuals are computed without them, so they only perturb the step.
"""

from typing import NamedTuple

import jax.numpy as jnp
from jax.scipy.linalg import cho_solve


def stack_apply(G, x):  # (m, n), (n,) -> (M,) C x
    return jnp.concatenate([G @ x, -x, x])


def stack_transpose(G, v):  # (m, n), (M,) -> (n,) C^T v
    m, n = G.shape
    return v[:m] @ G - v[m:m + n] + v[m + n:]


class Factor(NamedTuple):
    L: jnp.ndarray  # (n, n) lower Cholesky factor of H
    A: jnp.ndarray  # (p, n)
    H_inv_At: jnp.ndarray  # (n, p) H^-1 A^T
    L_schur: jnp.ndarray  # (p, p) lower Cholesky factor of S


def factor(P, G, A, W, delta_p, delta_d) -> Factor:
    """Factor the Newton system for row weights W (M,)."""
    m, n = G.shape
    H = (P + (G.T * W[:m]) @ G
         + jnp.diag(W[m:m + n] + W[m + n:] + delta_p))  # (n, n)
    L = jnp.linalg.cholesky(H)
    H_inv_At = cho_solve((L, True), A.T)  # (n, p)
    S = A @ H_inv_At + delta_d * jnp.eye(A.shape[0], dtype=A.dtype)  # (p, p)
    return Factor(L, A, H_inv_At, jnp.linalg.cholesky(S))


def solve(f: Factor, g, r):
    """(dx (n,), dy (p,)) of the regularized system in the module docstring."""
    H_inv_g = cho_solve((f.L, True), g)  # (n,)
    dy = cho_solve((f.L_schur, True), f.A @ H_inv_g - r)  # (p,)
    return H_inv_g - f.H_inv_At @ dy, dy
