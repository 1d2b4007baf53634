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
