"""Roll-pitch-yaw angles and rates (paper eq. 11-13), R = Rz(alpha) Rx(gamma) Ry(beta)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal import euler

pytestmark = pytest.mark.usefixtures("x64")  # float64 throughout (tests/conftest.py)

SEEDS = range(8)


def random_angles(rng):
    """(roll, pitch, yaw) inside the principal ranges, away from the roll = +-pi/2 singularity."""
    return np.array([rng.uniform(-1.4, 1.4), rng.uniform(-3.0, 3.0), rng.uniform(-3.0, 3.0)])


def elementary(axis, t):
    c, s = np.cos(t), np.sin(t)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


def path(e, ed, edd):
    return lambda t: e + ed * t + 0.5 * edd * t**2


def omega_fd(e_of_t, t, h=1e-5):
    """World angular velocity from Rdot R^T by central differences."""
    R = lambda s: np.asarray(euler.matrix(jnp.asarray(e_of_t(s))))  # noqa: E731
    rdot = (R(t + h) - R(t - h)) / (2 * h)
    return vee(rdot @ R(t).T)


@pytest.mark.parametrize("seed", SEEDS)
def test_matrix_is_the_papers_convention(seed):
    g, b, a = e = random_angles(np.random.default_rng(seed))
    want = elementary("z", a) @ elementary("x", g) @ elementary("y", b)
    R = np.asarray(euler.matrix(jnp.asarray(e)))
    np.testing.assert_allclose(R, want, atol=1e-14)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.isclose(np.linalg.det(R), 1.0)


@pytest.mark.parametrize("seed", SEEDS)
def test_angles_inverts_matrix(seed):
    e = random_angles(np.random.default_rng(seed))
    R = euler.matrix(jnp.asarray(e))
    np.testing.assert_allclose(np.asarray(euler.angles(R)), e, atol=1e-12)
    np.testing.assert_allclose(np.asarray(euler.matrix(euler.angles(R))), np.asarray(R), atol=1e-12)


def test_angles_of_elementary_rotations():
    t = 0.3
    for axis, k in (("x", 0), ("y", 1), ("z", 2)):
        want = np.zeros(3)
        want[k] = t
        np.testing.assert_allclose(np.asarray(euler.angles(jnp.asarray(elementary(axis, t)))), want, atol=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_rate_matrix_maps_angle_rates_to_omega(seed):
    """omega^ = Rdot R^T along e(t) equals E(e) e_dot (eq. 11), and rates() inverts it."""
    rng = np.random.default_rng(seed)
    e, ed = random_angles(rng), rng.normal(0, 2, 3)
    omega = omega_fd(path(e, ed, np.zeros(3)), 0.0)
    E = np.asarray(euler.rate_matrix(jnp.asarray(e)))
    np.testing.assert_allclose(E @ ed, omega, atol=1e-8)
    np.testing.assert_allclose(np.asarray(euler.rates(jnp.asarray(e), jnp.asarray(omega))), ed, atol=1e-7)


@pytest.mark.parametrize("seed", SEEDS)
def test_phi_is_the_velocity_part_of_omega_dot(seed):
    """Eq. 12: omega_dot (differences of omega along e(t)) = Phi(e, e_dot) + E(e) e_ddot."""
    rng = np.random.default_rng(seed)
    e, ed, edd = random_angles(rng), rng.normal(0, 2, 3), rng.normal(0, 5, 3)
    e_of_t = path(e, ed, edd)
    h = 1e-4
    wdot = (omega_fd(e_of_t, h) - omega_fd(e_of_t, -h)) / (2 * h)
    want = euler.phi(jnp.asarray(e), jnp.asarray(ed)) + euler.rate_matrix(jnp.asarray(e)) @ jnp.asarray(edd)
    np.testing.assert_allclose(np.asarray(want), wdot, atol=1e-5 * max(1.0, np.abs(wdot).max()))
    # and Phi = (dE/dt) e_dot exactly (forward-mode derivative of E along e_dot)
    _, Edot = jax.jvp(euler.rate_matrix, (jnp.asarray(e),), (jnp.asarray(ed),))
    np.testing.assert_allclose(np.asarray(euler.phi(jnp.asarray(e), jnp.asarray(ed))), np.asarray(Edot @ ed), atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_accel_map_inverts_eq_12(seed):
    """e_ddot = M omega_dot + m with (M, m) = accel_map(e, omega): recovers e_ddot of a path."""
    rng = np.random.default_rng(seed)
    e, ed, edd = random_angles(rng), rng.normal(0, 2, 3), rng.normal(0, 5, 3)
    E = euler.rate_matrix(jnp.asarray(e))
    omega = E @ ed
    omega_dot = euler.phi(jnp.asarray(e), jnp.asarray(ed)) + E @ edd
    M, m = euler.accel_map(jnp.asarray(e), omega)
    np.testing.assert_allclose(np.asarray(M @ E), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.asarray(M @ omega_dot + m), edd, atol=1e-10)
    np.testing.assert_allclose(np.asarray(M @ omega), ed, atol=1e-12)


def test_rate_matrix_singular_only_at_gimbal_lock():
    for g in (-1.2, 0.0, 0.7):
        assert np.isclose(np.linalg.det(np.asarray(euler.rate_matrix(jnp.array([g, 0.4, -1.0])))), np.cos(g))
    assert abs(np.linalg.det(np.asarray(euler.rate_matrix(jnp.array([np.pi / 2, 0.4, -1.0]))))) < 1e-15


def test_jit_and_vmap():
    rng = np.random.default_rng(0)
    es = jnp.asarray(np.stack([random_angles(rng) for _ in range(5)]))
    Rs = jax.jit(jax.vmap(euler.matrix))(es)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(euler.angles))(Rs)), np.asarray(es), atol=1e-12)
    for e, R in zip(es, Rs):
        np.testing.assert_allclose(np.asarray(R), np.asarray(euler.matrix(e)), atol=1e-14)
