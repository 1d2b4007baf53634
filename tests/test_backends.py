"""The jax backend (MJX + JAX QP) and the cpu reference (MuJoCo C + Clarabel) on the same episodes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slidebal  # noqa: F401
from slidebal import kinematics, model
from slidebal._mjx_import import mjx
from slidebal.errors import InputError
from slidebal.params import BipedParams
from slidebal.qp import solve_qp_fixed
from slidebal.qp.random_qp import controller_qps
from slidebal.sim import bench as sim_bench
from slidebal.sim import cell, episode, rollout_cpu, rollout_jax
from slidebal.sim.simulator import BipedSimulator
from slidebal.simulator import Settings

# 20 plant steps (MJX compiles slowly on CPUs), float64 as the reference (in float32 5-15 % of the
# QPs stay unsolved: docs/benchmarks.md).
SETTINGS = Settings(duration=0.04, trace_every=2, dtype="float64")


@pytest.fixture(scope="module")
def cells():
    """Two leans from rest and a third cell moving and pushed: an initial COM velocity and 500 N on
    the trunk from 10 to 30 ms (2.0 mm off the unpushed path by 40 ms on the cpu backend: four times
    the COM comparison's tolerance)."""
    c = cell.defaults(3)
    c["dx"][:], c["dy"][:] = [0.05, 0.0, 0.03], [0.0, 0.07, -0.02]
    c["controller"][:] = [0, 1, 0]
    c["lean"][2], c["vx"][2], c["vy"][2] = cell.LEANS.index("upright"), 0.15, -0.1
    c["push_force"][2], c["push_angle"][2], c["push_time"][2], c["push_duration"][2] = 500.0, 120.0, 0.01, 0.02
    return c


@pytest.fixture(scope="module")
def jax_run(cells):
    return jax.device_get(rollout_jax.rollout(cells, SETTINGS, keep_trace=True))


@pytest.mark.mjx
def test_backends_follow_the_same_com_trajectory(cells, jax_run):
    _, trace = jax_run
    for i in range(3):
        _, ref = rollout_cpu.episode_cpu({k: v[i] for k, v in cells.items()}, SETTINGS, keep_trace=True)
        np.testing.assert_allclose(np.asarray(trace.t[i]), ref.t, atol=1e-6)
        deviation = np.abs(np.asarray(trace.com[i]) - ref.com).max()
        assert deviation < 5e-4, f"cell {i}: COM {deviation * 1e3:.3f} mm apart"


@pytest.mark.mjx
def test_jax_metrics_are_finite_and_complete(jax_run):
    metrics, _ = jax_run
    assert set(metrics) == set(BipedSimulator.metrics)
    assert np.all(np.isfinite(metrics["min_cop_margin"]))
    assert not metrics["fell"][0]  # a small disturbance inside the foot, 40 ms in


@pytest.mark.mjx
def test_a_batch_of_static_instances_runs_its_episodes_as_a_mixed_batch_does(cells, jax_run):
    """The same compiled program on a batch with no sliding instance (its QP skipped)."""
    static = {k: np.repeat(v[1:2], 3) for k, v in cells.items()}  # the mixed batch's shape: its program
    _, trace = jax.device_get(rollout_jax.rollout(static, SETTINGS, keep_trace=True))
    np.testing.assert_array_equal(np.asarray(trace.com[0]), np.asarray(jax_run[1].com[1]))
    np.testing.assert_array_equal(np.asarray(trace.tau[1]), np.asarray(jax_run[1].tau[1]))


@pytest.mark.mjx
def test_the_mjx_start_has_the_asked_com_velocity_and_the_stance_foot_at_rest(cells):
    """rollout_jax.initial_data: MJX's own whole-body COM velocity (mjx.subtree_vel) is the cell's
    (vx, vy), the stance foot's free joint at rest, and the state is the cpu backend's start."""
    p = dataclasses.replace(BipedParams(), timestep=SETTINGS.sim_dt)
    m = model.plant_model(p)
    with jax.enable_x64(True):
        base = kinematics.chain_from_model(model.controller_model(p), jnp.float64)

        @jax.jit
        def start(cells):
            ctx = jax.tree.map(lambda x: x[2], episode.context(cells, p, base, jnp.float64))
            mx = mjx.put_model(m)
            d = rollout_jax.initial_data(mx, m, base, ctx, p)
            d = mjx.subtree_vel(mx, mjx.com_vel(mx, mjx.com_pos(mx, d)))
            return d.qpos, d.qvel, d._impl.subtree_linvel[1]

        qpos, qvel, com_velocity = jax.device_get(start(cells))
    np.testing.assert_allclose(com_velocity[:2], [cells["vx"][2], cells["vy"][2]], atol=1e-12)
    np.testing.assert_array_equal(qvel[:6], 0.0)
    log = []
    rollout_cpu.episode_cpu({k: v[2] for k, v in cells.items()}, SETTINGS, step_log=log)
    np.testing.assert_allclose(qpos, log[0].qpos, atol=1e-15)
    np.testing.assert_allclose(qvel, log[0].qvel, atol=1e-15)


@pytest.mark.slow  # compiles the batch QP call or the loop: 22-27 s of CPU
def test_the_control_step_qp_is_skipped_for_a_batch_without_sliding_instances():
    """SOLVE_BATCH under vmap: a batch with an active instance solves it as the batch solver does
    and returns the others' warm starts, solved after 0 iterations; a batch with none returns each
    warm start, unsolved after 0 iterations."""
    with jax.enable_x64(True):
        qp = controller_qps(np.random.default_rng(7), 4)
        args = (qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub)
        warm = (np.full((4, 12), 0.25), np.ones((4, 29)))
        solve = jax.jit(jax.vmap(rollout_jax.SOLVE_BATCH["fixed"]))
        some = solve(*args, *warm, np.array([False, True, False, False]))
        none = solve(*args, *warm, np.zeros(4, bool))
        direct = solve_qp_fixed(*args, warm_start=warm, **episode.FIXED_QP_OPTIONS)
    np.testing.assert_array_equal(np.asarray(some.x[1]), np.asarray(direct.x[1]))
    np.testing.assert_array_equal(np.asarray(some.x)[[0, 2, 3]], warm[0][[0, 2, 3]])
    assert np.asarray(some.converged).all() and (np.asarray(some.iterations)[[0, 2, 3]] == 0).all()
    np.testing.assert_array_equal(np.asarray(none.x), warm[0])
    np.testing.assert_array_equal(np.asarray(none.z), warm[1])
    assert not np.asarray(none.converged).any() and (np.asarray(none.iterations) == 0).all()


@pytest.mark.slow  # starts the cpu backend's worker pool: 34 s on 2 cores
def test_cpu_simulator_runs_a_batch(cells):
    out = BipedSimulator("cpu").run(cells, Settings(duration=0.01))
    assert set(out) == set(BipedSimulator.metrics) and all(len(v) == 3 for v in out.values())
    assert not out["fell"][0]


@pytest.mark.skipif(jax.default_backend() == "gpu", reason="the kernel runs there")
def test_the_pallas_qp_solver_asks_for_a_gpu(cells):
    with pytest.raises(InputError, match='qp_solver = "pallas" runs on a CUDA GPU.*set qp_solver = "fixed"'):
        rollout_jax.rollout(cells, Settings(duration=0.04, qp_solver="pallas"))


@pytest.mark.slow  # compiles the batch QP call or the loop: 22-27 s of CPU
def test_the_pallas_qp_solver_is_two_triton_kernels_in_the_loop():
    """The closed loop with qp_solver = "pallas", lowered for a CUDA GPU (built on any machine):
    the batch's QPs of a control step are the two Triton calls inside the time loop (the scaling
    and start, then the iterations)."""
    settings = Settings(duration=0.02, dtype="float32", qp_solver="pallas")
    p = dataclasses.replace(BipedParams(), timestep=settings.sim_dt)
    program = rollout_jax._program(settings, p, False)
    try:
        text = program.trace(dict(cell.defaults(4))).lower(lowering_platforms=("cuda",)).as_text()
    except RuntimeError as error:  # jaxlib after 0.10.2 compiles Triton modules while lowering
        if "Triton compilation handler" not in str(error):
            raise
        pytest.skip("this jaxlib compiles Triton modules while lowering, which needs a GPU")
    assert text.count("__gpu$xla.gpu.triton") == 2


@pytest.mark.slow  # compiles the batch QP call or the loop: 22-27 s of CPU
def test_the_qp_skip_holds_on_a_batch_sharded_over_four_devices(run_python):
    """jax.lax.cond on the whole batch (any member active) with the batch split over 4 host devices,
    as the jax backend shards a sweep's batch: the same solutions as on one device."""
    code = """
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from slidebal import devices
from slidebal.qp.random_qp import controller_qps
from slidebal.sim import rollout_jax
assert devices.device_count() == 4
qp = controller_qps(np.random.default_rng(9), 8)
args = [qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, np.full((8, 12), 0.25), np.ones((8, 29))]
solve = jax.jit(jax.vmap(rollout_jax.SOLVE_BATCH["fixed"]))
for active in (np.arange(8) == 5, np.zeros(8, bool)):
    sharded = list(devices.shard(dict(enumerate(args + [active]))).values())
    assert len(sharded[0].sharding.device_set) == 4
    np.testing.assert_allclose(np.asarray(solve(*sharded).x), np.asarray(solve(*args, active).x), rtol=1e-10, atol=1e-10)
print(int(np.asarray(solve(*sharded).iterations).max()))
"""
    result = run_python(code, env={"XLA_FLAGS": "--xla_force_host_platform_device_count=4"})
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "0"  # the last batch (none active) skipped the solve


@pytest.mark.parametrize("controllers, sliding", [("mixed", 3), ("sliding", 6), ("static", 0)])
def test_rollout_bench_batches_hold_the_controllers_asked_for(controllers, sliding):
    chosen = sim_bench.spread_cells(6, controllers)["controller"]
    assert np.sum(chosen == cell.CONTROLLERS.index("sliding")) == sliding
