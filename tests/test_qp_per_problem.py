"""per_problem: a batch solver called per problem under jax.vmap is one call of it on the batch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal.qp import per_problem, solve_qp_fixed
from slidebal.qp.random_qp import controller_qps


def _recording(calls):
    """A batch function (a, b) -> {sum, product} that records the batch size of every call."""

    def solve_batch(a, b):  # (B, k), (B,) -> {"sum": (B,), "scaled": (B, k)}
        calls.append(a.shape[0])
        return {"sum": jnp.sum(a, axis=1), "scaled": a * b[:, None]}

    return solve_batch


def test_vmap_inside_scan_calls_the_batch_function_once_per_step():
    calls = []
    one = per_problem(_recording(calls))
    a = np.arange(15.0).reshape(5, 3)

    def episode(a_i):  # per instance: three steps, each calling the solver
        def step(carry, _):
            out = one(carry, jnp.asarray(2.0))
            return out["scaled"], out["sum"]
        return jax.lax.scan(step, a_i, None, length=3)

    final, sums = jax.jit(jax.vmap(episode))(a)
    # the scan traces the per-problem definition for its shapes (a batch of one), then the vmapped
    # step is one call on the whole batch of 5, not 5 calls or a vmap of the batch function
    assert calls == [1, 5]
    np.testing.assert_allclose(final, 8.0 * a)
    np.testing.assert_allclose(sums[:, 2], 4.0 * a.sum(axis=1))


def test_unbatched_arguments_are_broadcast_and_a_plain_call_is_a_batch_of_one():
    one = per_problem(_recording([]))
    a, b = np.arange(6.0).reshape(2, 3), np.array([3.0, 5.0])
    shared_b = jax.vmap(one, in_axes=(0, None))(a, jnp.asarray(3.0))
    np.testing.assert_allclose(shared_b["scaled"], 3.0 * a)
    shared_a = jax.vmap(one, in_axes=(None, 0))(jnp.asarray(a[0]), b)
    np.testing.assert_allclose(shared_a["scaled"], a[0] * b[:, None])
    single = one(jnp.asarray(a[1]), jnp.asarray(b[1]))
    np.testing.assert_allclose(single["scaled"], a[1] * b[1])


@pytest.mark.slow  # solve_qp_fixed under vmap and as a batch: 42 s of CPU
def test_vmapped_solve_qp_fixed_equals_the_batch_call():
    with jax.enable_x64(True):
        qp = controller_qps(np.random.default_rng(3), 6)
        args = (qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub)
        batch = solve_qp_fixed(*args)
        vmapped = jax.jit(jax.vmap(per_problem(lambda *a: solve_qp_fixed(*a))))(*args)
    assert np.all(np.asarray(batch.converged))
    for name in ("x", "z", "z_box", "iterations", "status"):
        np.testing.assert_array_equal(np.asarray(getattr(vmapped, name)), np.asarray(getattr(batch, name)), err_msg=name)


@pytest.mark.slow  # a subprocess compiling for four devices: 33 s of CPU
def test_sharded_over_four_devices_it_solves_as_one_device_does(run_python):
    """The jax backend shards its batch over the local devices (devices.shard): the vmapped batch call
    on a batch split over four (host) devices gives the unsharded solution."""
    code = """
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from slidebal import devices
from slidebal.qp import per_problem, solve_qp_fixed
from slidebal.qp.random_qp import controller_qps
assert devices.device_count() == 4
qp = controller_qps(np.random.default_rng(5), 8)
args = [qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub]
sharded = list(devices.shard(dict(enumerate(args))).values())
assert len(sharded[0].sharding.device_set) == 4
x = jax.jit(jax.vmap(per_problem(lambda *a: solve_qp_fixed(*a).x)))(*sharded)
np.testing.assert_allclose(np.asarray(x), np.asarray(solve_qp_fixed(*args).x), rtol=1e-10, atol=1e-10)
"""
    result = run_python(code, env={"XLA_FLAGS": "--xla_force_host_platform_device_count=4"})
    assert result.returncode == 0, result.stderr
