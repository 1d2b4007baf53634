"""slidebal.qp.unrolled: small solves as elementwise operations, against NumPy's LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal.qp import unrolled

pytestmark = pytest.mark.usefixtures("x64")


def _spd(rng, n, batch):
    L = rng.standard_normal(batch + (n, n))
    return L @ np.swapaxes(L, -1, -2) + n * np.eye(n)


def test_solve_spd_equals_lapack_under_vmap_and_batch_last():
    rng = np.random.default_rng(0)
    H, b = _spd(rng, 12, (50,)), rng.standard_normal((50, 12))
    expected = np.linalg.solve(H, b[..., None])[..., 0]
    np.testing.assert_allclose(jax.vmap(unrolled.solve_spd)(H, b), expected, rtol=1e-10, atol=1e-12)
    batch_last = unrolled.solve_spd(jnp.moveaxis(H, 0, -1), b.T)
    np.testing.assert_allclose(batch_last.T, expected, rtol=1e-10, atol=1e-12)


def test_the_pivot_floor_changes_nothing_on_a_definite_matrix():
    rng = np.random.default_rng(2)
    H, b = jnp.moveaxis(_spd(rng, 12, (50,)), 0, -1), rng.standard_normal((12, 50))
    plain = jnp.stack(unrolled.substitute(unrolled.cholesky(H), b))
    floored = jnp.stack(unrolled.substitute(unrolled.cholesky(H, floor=1e-12), b))
    np.testing.assert_array_equal(plain, floored)


def test_the_pivot_floor_drops_the_direction_a_singular_matrix_lacks():
    """H = v v^T + diag(1, 0, 1)-like: rank-deficient in one direction, whose pivot is 0 (or rounds
    below 0). Without a floor the factor is NaN; with one, the solve is finite, leaves that direction
    out, and solves H x = b exactly for b in H's range."""
    H = np.array([[4.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 3.0]])  # second pivot 1 - 2 * 2 / 4 = 0
    b = H @ np.array([1.0, -2.0, 0.5])  # in the range of H
    assert not np.all(np.isfinite(unrolled.cholesky(jnp.asarray(H))[1]))
    x = np.asarray(jnp.stack(unrolled.substitute(unrolled.cholesky(jnp.asarray(H), floor=1e-12), b)))
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(H @ x, b, atol=1e-12)
    assert x[1] == 0.0  # the dropped pivot's component


def test_inv3_equals_lapack():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((50, 3, 3))
    np.testing.assert_allclose(jax.vmap(unrolled.inv3)(A), np.linalg.inv(A), rtol=1e-9, atol=1e-12)


def _primitives(jaxpr) -> set[str]:
    """The primitive names of a jaxpr, its sub-jaxprs' included."""
    names = set()
    for eqn in jaxpr.eqns:
        names.add(eqn.primitive.name)
        for param in eqn.params.values():
            inner = getattr(param, "jaxpr", param)
            if hasattr(inner, "eqns"):
                names |= _primitives(inner)
    return names


def test_no_linear_algebra_library_call_is_left():
    """Under vmap the solves are elementwise: no LU, Cholesky or triangular solve primitive (which
    jnp.linalg.solve, the control, has)."""
    library = {"lu", "cholesky", "triangular_solve"}
    H, A, b = jnp.eye(12)[None], jnp.eye(3)[None], jnp.ones(12)[None]
    assert not library & _primitives(jax.make_jaxpr(jax.vmap(unrolled.solve_spd))(H, b).jaxpr)
    assert not library & _primitives(jax.make_jaxpr(jax.vmap(unrolled.inv3))(A).jaxpr)
    assert library & _primitives(jax.make_jaxpr(jax.vmap(jnp.linalg.solve))(H, b).jaxpr)


@pytest.mark.parametrize("a_shape, b_shape", [((3, 4), (4, 5)), ((3, 4), (4,)), ((4,), (4, 5)), ((4,), (4,)),
                                              ((7, 3, 3), (7, 3, 3)), ((7, 3, 12), (12,))])
def test_matmul_equals_numpys(a_shape, b_shape):
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal(a_shape), rng.standard_normal(b_shape)
    np.testing.assert_allclose(unrolled.matmul(a, b), a @ b, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("spec, shapes", [
    ("lij,ljk,lmk->lim", [(7, 3, 3)] * 3), ("l,lin,lim->nm", [(7,), (7, 3, 12), (7, 3, 12)]),
    ("lin,n->li", [(7, 3, 12), (12,)]), ("l,lk,lk->", [(7,), (7, 2), (7, 2)]), ("ij,jk->ki", [(3, 4), (4, 5)])])
def test_einsum_equals_numpys(spec, shapes):
    rng = np.random.default_rng(3)
    operands = [rng.standard_normal(s) for s in shapes]
    np.testing.assert_allclose(unrolled.einsum(spec, *operands), np.einsum(spec, *operands), rtol=1e-12, atol=1e-12)


def test_products_have_no_dot_under_vmap():
    """matmul and einsum are a multiply and a sum under vmap, where `@` and jnp.einsum, the
    controls, are a dot_general (a GEMM kernel of its own on a GPU)."""
    A, x = jnp.ones((5, 3, 3)), jnp.ones((5, 3))
    assert "dot_general" not in _primitives(jax.make_jaxpr(jax.vmap(unrolled.matmul))(A, A).jaxpr)
    assert "dot_general" not in _primitives(jax.make_jaxpr(jax.vmap(unrolled.matmul))(A, x).jaxpr)
    assert "dot_general" not in _primitives(jax.make_jaxpr(jax.vmap(lambda a: unrolled.einsum("ij,kj->ik", a, a)))(A).jaxpr)
    assert "dot_general" in _primitives(jax.make_jaxpr(jax.vmap(jnp.matmul))(A, A).jaxpr)
    assert "dot_general" in _primitives(jax.make_jaxpr(jax.vmap(lambda a: jnp.einsum("ij,kj->ik", a, a)))(A).jaxpr)
