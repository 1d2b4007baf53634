"""The jax backend (MJX + JAX QP) and the cpu reference (MuJoCo C + Clarabel) on the same episodes."""

import dataclasses

import jax
import numpy as np
import pytest

import slidebal  # noqa: F401
from slidebal.errors import InputError
from slidebal.params import BipedParams
from slidebal.sim import cell, rollout_cpu, rollout_jax
from slidebal.sim.simulator import BipedSimulator
from slidebal.simulator import Settings

# 20 plant steps (MJX compiles slowly on CPUs), float64 as the reference (in float32 5-15 % of the
# QPs stay unsolved: docs/benchmarks.md).
SETTINGS = Settings(duration=0.04, trace_every=2, dtype="float64")


@pytest.fixture(scope="module")
def cells():
    c = cell.defaults(2)
    c["dx"][:], c["dy"][:] = [0.05, 0.0], [0.0, 0.07]
    c["controller"][:] = [0, 1]
    return c


@pytest.fixture(scope="module")
def jax_run(cells):
    return jax.device_get(rollout_jax.rollout(cells, SETTINGS, keep_trace=True))


@pytest.mark.mjx
def test_backends_follow_the_same_com_trajectory(cells, jax_run):
    _, trace = jax_run
    for i in range(2):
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


def test_cpu_simulator_runs_a_batch(cells):
    out = BipedSimulator("cpu").run(cells, Settings(duration=0.01))
    assert set(out) == set(BipedSimulator.metrics) and all(len(v) == 2 for v in out.values())
    assert not out["fell"][0]


@pytest.mark.skipif(jax.default_backend() == "gpu", reason="the kernel runs there")
def test_the_pallas_qp_solver_asks_for_a_gpu(cells):
    with pytest.raises(InputError, match='qp_solver = "pallas" runs on a CUDA GPU.*set qp_solver = "fixed"'):
        rollout_jax.rollout(cells, Settings(duration=0.04, qp_solver="pallas"))


def test_the_pallas_qp_solver_is_one_triton_kernel_in_the_loop():
    """The closed loop with qp_solver = "pallas", lowered for a CUDA GPU (built on any machine):
    the batch's QPs of a control step are the one Triton call inside the time loop."""
    settings = Settings(duration=0.02, dtype="float32", qp_solver="pallas")
    p = dataclasses.replace(BipedParams(), timestep=settings.sim_dt)
    program = rollout_jax._program(settings, p, False)
    try:
        text = program.trace(dict(cell.defaults(4))).lower(lowering_platforms=("cuda",)).as_text()
    except RuntimeError as error:  # jaxlib after 0.10.2 compiles Triton modules while lowering
        if "Triton compilation handler" not in str(error):
            raise
        pytest.skip("this jaxlib compiles Triton modules while lowering, which needs a GPU")
    assert text.count("__gpu$xla.gpu.triton") == 1
