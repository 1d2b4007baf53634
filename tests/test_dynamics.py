"""Inverse dynamics of the controller model (paper eq. 1) against MuJoCo's mj_fullM / mj_rne / mj_inverse."""

import contextlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import capi, dynamics, kinematics, model
from slidebal.params import JOINTS, BipedParams

pytestmark = pytest.mark.usefixtures("x64")  # float64 throughout (tests/conftest.py)

SEEDS = range(5)
LO, HI = np.array([j.range for j in JOINTS]).T
ERRORS = [(1.0, 1.0), (1.25, 0.6)]  # (mass_error, inertia_error)


@pytest.fixture(scope="module")
def dyn_fn(x64):
    def f(chain, q, qdot):
        kin = kinematics.kinematics(chain, q, qdot)
        return dynamics.dynamics(kin, chain.mass, chain.inertia)

    return jax.jit(f)


@pytest.fixture(scope="module", params=ERRORS, ids=lambda e: f"mass{e[0]}-inertia{e[1]}")
def scaled(request, x64):
    """(MuJoCo model, JAX chain) with the same scaled masses and inertias."""
    mass_error, inertia_error = request.param
    chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
    chain = kinematics.scale_inertia(chain, mass_error, inertia_error)
    m = model.scaled_controller_model(BipedParams(), mass_error, inertia_error)
    return m, chain


@contextlib.contextmanager
def no_constraints(m):
    flags = m.opt.disableflags
    m.opt.disableflags = flags | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    try:
        yield
    finally:
        m.opt.disableflags = flags


def random_state(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(LO, HI), rng.normal(0, 1.5, 12), rng.normal(0, 5, 12)


def close(a, b, rel=1e-9):
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * max(1.0, np.abs(b).max()))


@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_and_bias_equal_mujoco(scaled, dyn_fn, seed):
    m, chain = scaled
    q, qdot, _ = random_state(seed)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(m, d)
    H = np.zeros((12, 12))
    mujoco.mj_fullM(m, d, H)
    got = dyn_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    close(got.H, H)
    close(got.bias, d.qfrc_bias)
    # the C-API backend fills the same record with the same numbers
    _, ref = capi.evaluate(m, mujoco.MjData(m), q, qdot)
    for name in dynamics.Dynamics._fields:
        close(getattr(got, name), getattr(ref, name))


@pytest.mark.parametrize("seed", SEEDS)
def test_inverse_dynamics_equals_mj_inverse(scaled, dyn_fn, seed):
    """tau = H qddot + bias is the torque MuJoCo's inverse dynamics needs for qacc = qddot."""
    m, chain = scaled
    q, qdot, qddot = random_state(seed)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.qacc[:] = q, qdot, qddot
    with no_constraints(m):  # joint limits off: pure rigid-body inverse dynamics
        mujoco.mj_inverse(m, d)
    got = dyn_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    tau = np.asarray(got.H) @ qddot + np.asarray(got.bias)
    close(tau, d.qfrc_inverse)
    # and forward: tau applied as joint forces makes MuJoCo accelerate at qddot
    d2 = mujoco.MjData(m)
    d2.qpos[:], d2.qvel[:], d2.qfrc_applied[:] = q, qdot, tau
    with no_constraints(m):
        mujoco.mj_forward(m, d2)
    close(d2.qacc, qddot, rel=1e-8)


@pytest.mark.parametrize("seed", SEEDS)
def test_gravity_is_bias_at_rest(scaled, dyn_fn, seed):
    m, chain = scaled
    q, qdot, _ = random_state(seed)
    at_rest = dyn_fn(chain, jnp.asarray(q), jnp.zeros(12))
    close(at_rest.gravity, at_rest.bias, rel=1e-12)
    moving = dyn_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    close(moving.gravity, at_rest.gravity, rel=1e-12)
    # velocity terms are quadratic in qdot: bias(2 qdot) - g = 4 (bias(qdot) - g)
    doubled = dyn_fn(chain, jnp.asarray(q), jnp.asarray(2 * qdot))
    close(np.asarray(doubled.bias) - at_rest.gravity, 4 * (np.asarray(moving.bias) - at_rest.gravity))
    assert np.abs(np.asarray(moving.bias - moving.gravity)).max() > 1.0


@pytest.mark.parametrize("seed", SEEDS)
def test_mass_matrix_symmetric_positive_definite(scaled, dyn_fn, seed):
    _, chain = scaled
    q, _, _ = random_state(seed)
    H = np.asarray(dyn_fn(chain, jnp.asarray(q), jnp.zeros(12)).H)
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())
    assert np.linalg.eigvalsh(H).min() > 1e-4
    np.linalg.cholesky(H)


def test_kinetic_energy_rate_is_power(dyn_fn):
    """Power balance d/dt (qdot^T H qdot / 2) = qdot^T (tau - g) with tau = H qddot + bias.

    Holds iff the velocity terms are a true Coriolis/centrifugal force (qdot^T (Hdot / 2 - C) qdot = 0):
    H along a trajectory and C qdot at one state are checked against each other.
    """
    chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
    q, qdot, qddot = random_state(7)
    h = 1e-5

    def energy(t):
        qt, qdt = q + qdot * t + 0.5 * qddot * t**2, qdot + qddot * t
        return 0.5 * qdt @ np.asarray(dyn_fn(chain, jnp.asarray(qt), jnp.zeros(12)).H) @ qdt

    tdot = (energy(h) - energy(-h)) / (2 * h)
    dyn = dyn_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    tau = np.asarray(dyn.H) @ qddot + np.asarray(dyn.bias)
    np.testing.assert_allclose(tdot, qdot @ (tau - np.asarray(dyn.gravity)), rtol=1e-6)


def test_gravity_torque_is_the_potential_gradient(dyn_fn):
    """g(q) = dV/dq with V = sum_i m_i g z_i."""
    chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
    q, _, _ = random_state(3)
    V = lambda q_: dynamics.GRAVITY * chain.mass @ kinematics.kinematics(chain, q_, jnp.zeros(12)).com[:, 2]  # noqa: E731
    grad = jax.jit(jax.grad(V))(jnp.asarray(q))
    close(dyn_fn(chain, jnp.asarray(q), jnp.zeros(12)).gravity, grad, rel=1e-12)
