"""JAX chain kinematics and the output map (paper eq. 3-14) against MuJoCo and finite differences."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import capi, euler, kinematics, model, outputs
from slidebal.params import JOINTS

pytestmark = pytest.mark.usefixtures("x64")  # float64 throughout (tests/conftest.py)

SEEDS = range(5)
LO, HI = np.array([j.range for j in JOINTS]).T


@pytest.fixture(scope="module")
def kin_fn(x64):
    return jax.jit(kinematics.kinematics)


@pytest.fixture(scope="module")
def out_fn(x64):
    return jax.jit(lambda chain, q, qdot: outputs.outputs(kinematics.kinematics(chain, q, qdot), chain.mass))


def random_state(seed, scale=None):
    """(q, qdot, qddot): q inside the joint ranges, or uniform(-scale, scale)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(LO, HI) if scale is None else rng.uniform(-scale, scale, 12)
    return q, rng.normal(0, 1.5, 12), rng.normal(0, 5, 12)


def hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def vee(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


@pytest.mark.parametrize("seed", SEEDS)
def test_kinematics_equals_capi(cmodel, chain, kin_fn, seed):
    q, qdot, _ = random_state(seed)
    ref, _ = capi.evaluate(cmodel, mujoco.MjData(cmodel), q, qdot)
    got = kin_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    for name in kinematics.Kinematics._fields:
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(ref, name))
        assert a.dtype == np.float64 and a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * max(1.0, np.abs(b).max()), err_msg=name)


def test_zero_posture_frames(chain, kin_fn):
    """At q = 0 every link is aligned with the world and stacked above the stance ankle."""
    kin = kin_fn(chain, jnp.zeros(12), jnp.zeros(12))
    np.testing.assert_allclose(kin.rot, np.broadcast_to(np.eye(3), (7, 3, 3)), atol=1e-15)
    np.testing.assert_allclose(kin.com_bias, 0, atol=1e-15)
    np.testing.assert_allclose(kin.pelvis[:2], [0, -0.5 * model.BipedParams().hip_separation], atol=1e-15)
    np.testing.assert_allclose(kin.swing_ankle[:2], [0, -model.BipedParams().hip_separation], atol=1e-15)
    np.testing.assert_allclose(kin.swing_ankle[2], model.BipedParams().ankle_z, atol=1e-12)  # level with the stance ankle


def test_jacobians_are_finite_differences(chain, kin_fn):
    """Link COM, pelvis and swing-ankle Jacobians, and angular Jacobians (omega^ = Rdot R^T)."""
    h = 1e-6
    for seed in SEEDS:
        q, _, _ = random_state(seed)
        kin = kin_fn(chain, jnp.asarray(q), jnp.zeros(12))
        for j in range(12):
            dq = np.zeros(12)
            dq[j] = h
            plus, minus = kin_fn(chain, jnp.asarray(q + dq), jnp.zeros(12)), kin_fn(chain, jnp.asarray(q - dq), jnp.zeros(12))
            for pos, jac in (("com", "com_jac"), ("pelvis", "pelvis_jac"), ("swing_ankle", "swing_jac")):
                fd = (np.asarray(getattr(plus, pos)) - np.asarray(getattr(minus, pos))) / (2 * h)
                np.testing.assert_allclose(np.asarray(getattr(kin, jac))[..., j], fd, atol=1e-8, err_msg=jac)
            rdot = (np.asarray(plus.rot) - np.asarray(minus.rot)) / (2 * h)
            omega = np.stack([vee(rd @ r.T) for rd, r in zip(rdot, np.asarray(kin.rot))])
            np.testing.assert_allclose(np.asarray(kin.ang_jac)[:, :, j], omega, atol=1e-8)


def trajectory(q, qdot, qddot, t):
    return q + qdot * t + 0.5 * qddot * t**2, qdot + qddot * t


@pytest.mark.parametrize("seed", SEEDS)
def test_bias_terms_are_accelerations_along_a_trajectory(chain, kin_fn, seed):
    """com_bias etc. = (d/dt J) qdot: link accelerations J qddot + bias from differences in time."""
    q, qdot, qddot = random_state(seed)
    h = 1e-4
    k0, kp, km = (kin_fn(chain, *map(jnp.asarray, trajectory(q, qdot, qddot, t))) for t in (0.0, h, -h))
    for pos, jac, bias in (("com", "com_jac", "com_bias"), ("pelvis", "pelvis_jac", "pelvis_bias"),
                           ("swing_ankle", "swing_jac", "swing_bias")):
        p0, pp, pm = (np.asarray(getattr(k, pos)) for k in (k0, kp, km))
        acc = (pp - 2 * p0 + pm) / h**2
        want = np.asarray(getattr(k0, jac)) @ qddot + np.asarray(getattr(k0, bias))
        np.testing.assert_allclose(want, acc, rtol=1e-5, atol=1e-5 * np.abs(acc).max(), err_msg=bias)
        # velocity: J qdot = d/dt position
        np.testing.assert_allclose(np.asarray(getattr(k0, jac)) @ qdot, (pp - pm) / (2 * h), atol=1e-6, err_msg=jac)
    omega = lambda k, t: np.asarray(k.ang_jac) @ trajectory(q, qdot, qddot, t)[1]  # noqa: E731
    wdot = (omega(kp, h) - omega(km, -h)) / (2 * h)
    want = np.asarray(k0.ang_jac) @ qddot + np.asarray(k0.ang_bias)
    np.testing.assert_allclose(want, wdot, atol=1e-6 * np.abs(wdot).max())


@pytest.mark.parametrize("seed", SEEDS)
def test_psi_is_the_jacobian_of_the_outputs(chain, out_fn, seed):
    q, _, _ = random_state(seed, scale=0.4)  # small: Euler angles stay far from wrapping
    h = 1e-6
    psi = np.asarray(out_fn(chain, jnp.asarray(q), jnp.zeros(12)).Psi)
    fd = np.zeros((12, 12))
    for j in range(12):
        dq = np.zeros(12)
        dq[j] = h
        yp = np.asarray(out_fn(chain, jnp.asarray(q + dq), jnp.zeros(12)).y)
        ym = np.asarray(out_fn(chain, jnp.asarray(q - dq), jnp.zeros(12)).y)
        fd[:, j] = (yp - ym) / (2 * h)
    np.testing.assert_allclose(psi, fd, atol=1e-8)
    assert np.linalg.matrix_rank(psi) == 12  # the outputs are a local coordinate system


@pytest.mark.parametrize("seed", SEEDS)
def test_psi_const_is_the_output_acceleration_at_zero_qddot(chain, out_fn, seed):
    """yddot of y(q(t)), q(t) = q + qdot t + qddot t^2 / 2, equals Psi qddot + Psi_const; ydot = dy/dt."""
    q, qdot, qddot = random_state(seed, scale=0.4)
    h = 1e-4
    o0, op, om = (out_fn(chain, *map(jnp.asarray, trajectory(q, qdot, qddot, t))) for t in (0.0, h, -h))
    y0, yp, ym = (np.asarray(o.y) for o in (o0, op, om))
    yddot = (yp - 2 * y0 + ym) / h**2
    want = np.asarray(o0.Psi) @ qddot + np.asarray(o0.Psi_const)
    np.testing.assert_allclose(want, yddot, rtol=1e-5, atol=1e-5 * np.abs(yddot).max())
    ydot = (yp - ym) / (2 * h)  # O(h^2 y''') ~ 1e-7 accurate
    np.testing.assert_allclose(np.asarray(o0.ydot), ydot, rtol=0, atol=1e-6 * np.abs(ydot).max())
    # the velocity-product part is not negligible here (so the check above can fail)
    assert np.abs(np.asarray(o0.Psi_const)).max() > 0.1


def test_outputs_at_zero_posture(chain, out_fn):
    p = model.BipedParams()
    o = out_fn(chain, jnp.zeros(12), jnp.zeros(12))
    y = np.asarray(o.y)
    np.testing.assert_allclose(y[3:6], 0, atol=1e-15)  # torso aligned with the world
    np.testing.assert_allclose(y[9:12], 0, atol=1e-15)  # swing foot too
    np.testing.assert_allclose(y[2], p.ankle_z + p.length(p.shank) + p.length(p.thigh), atol=1e-12)  # pelvis z
    np.testing.assert_allclose(y[6:9], [0, -p.hip_separation, p.ankle_z], atol=1e-12)  # swing ankle
    np.testing.assert_allclose(np.asarray(o.ydot), 0, atol=1e-15)


def test_outputs_from_capi_kinematics_match(cmodel, chain, out_fn):
    """outputs() works on either backend's Kinematics and gives the same numbers."""
    q, qdot, _ = random_state(11, scale=0.4)
    kin, _ = capi.evaluate(cmodel, mujoco.MjData(cmodel), q, qdot)
    ref = outputs.outputs(jax.tree.map(jnp.asarray, kin), jnp.asarray(cmodel.body_mass[1:]))
    got = out_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    for a, b, name in zip(got, ref, outputs.Outputs._fields):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-10, err_msg=name)
    # the orientation rows are the torso's Euler angles
    np.testing.assert_allclose(np.asarray(got.y[3:6]), np.asarray(euler.angles(kin.rot[outputs.TORSO])), atol=1e-12)


def test_vmap_equals_loop(chain, out_fn):
    qs = np.stack([random_state(s, scale=0.4)[0] for s in range(6)])
    qds = np.stack([random_state(s, scale=0.4)[1] for s in range(6)])
    batched = jax.jit(jax.vmap(lambda q, qd: outputs.outputs(kinematics.kinematics(chain, q, qd), chain.mass)))
    got = batched(jnp.asarray(qs), jnp.asarray(qds))
    for i in range(len(qs)):
        one = out_fn(chain, jnp.asarray(qs[i]), jnp.asarray(qds[i]))
        for a, b in zip(got, one):
            np.testing.assert_allclose(np.asarray(a)[i], np.asarray(b), rtol=1e-12, atol=1e-12)


def test_float32_chain_tracks_float64(cmodel, chain):
    """The default float32 chain is the same model to float32 precision."""
    q, qdot, _ = random_state(3)
    want = kinematics.kinematics(chain, jnp.asarray(q), jnp.asarray(qdot))
    with jax.enable_x64(False):
        chain32 = kinematics.chain_from_model(cmodel)
        got = jax.jit(kinematics.kinematics)(chain32, jnp.asarray(q, jnp.float32), jnp.asarray(qdot, jnp.float32))
        assert got.com.dtype == jnp.float32
    for name in ("com", "com_jac", "com_bias", "ang_bias", "rot"):
        b = np.asarray(getattr(want, name))
        np.testing.assert_allclose(np.asarray(getattr(got, name)), b, atol=2e-5 * max(1.0, np.abs(b).max()), err_msg=name)
