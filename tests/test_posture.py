"""Nominal and displaced postures (paper section III) and the output setpoint."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import euler, kinematics, model, outputs, posture
from slidebal.params import JOINTS, BipedParams

pytestmark = pytest.mark.usefixtures("x64")  # float64 throughout (tests/conftest.py)

P = BipedParams()
ANKLE = [posture.ROLL, posture.PITCH]
X0, X1, Y0, Y1 = P.support_polygon()
DISPLACEMENTS = [(0.0, 0.0), (0.15, 0.0), (-0.04, 0.03), (0.2, -0.045), (0.08, 0.045)]


@pytest.fixture(scope="module")
def q_nom(chain):
    return np.asarray(jax.jit(posture.nominal)(chain))


@pytest.fixture(scope="module")
def displaced_fn(x64):
    return jax.jit(posture.displaced)


_kin = jax.jit(lambda chain, q: kinematics.kinematics(chain, q, jnp.zeros_like(q)))


def kin(chain, q):
    return _kin(chain, jnp.asarray(q))


def com(chain, q):
    return np.asarray(outputs.whole_com(kin(chain, q), chain.mass))


def mj_frames(q):
    """MuJoCo's welded model at q: (MjModel, MjData) after mj_kinematics."""
    m = model.controller_model()
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    return m, d


def sole_corners(m, d, geom):
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, geom)
    half = m.geom_size[g]
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    return d.geom_xpos[g] + (signs * half) @ d.geom_xmat[g].reshape(3, 3).T


def test_nominal_balanced_upright_and_lifted(chain, q_nom):
    np.testing.assert_allclose(com(chain, q_nom)[:2], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(euler.angles(kin(chain, q_nom).rot[outputs.TORSO])), 0.0, atol=1e-9)
    # MuJoCo agrees on the COM and the torso (independent of the JAX kinematics)
    m, d = mj_frames(q_nom)
    np.testing.assert_allclose(d.subtree_com[0][:2], 0.0, atol=1e-6)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    np.testing.assert_allclose(d.xmat[torso].reshape(3, 3), np.eye(3), atol=1e-9)
    # swing sole clear of the floor, with margin; stance sole flat on it
    assert sole_corners(m, d, "swing_sole")[:, 2].min() > 0.05
    np.testing.assert_allclose(sole_corners(m, d, "stance_sole")[:, 2].min(), 0.0, atol=1e-12)


def test_nominal_keeps_the_table_angles(q_nom):
    """Only the balancing joints (stance ankle roll/pitch, hip flexion/adduction) leave the table."""
    table = model.nominal_joint_angles()
    solved = [posture.ROLL, posture.PITCH, posture.HIP_FLEX, posture.HIP_ADD]
    keep = np.setdiff1d(np.arange(12), solved)
    np.testing.assert_array_equal(q_nom[keep], table[keep])
    np.testing.assert_allclose(q_nom[posture.HIP_ADD], -q_nom[posture.ROLL], atol=1e-15)
    np.testing.assert_allclose(q_nom[posture.HIP_FLEX], -(q_nom[posture.PITCH] + q_nom[posture.KNEE]), atol=1e-15)
    lo, hi = np.array([j.range for j in JOINTS]).T
    assert np.all((lo < q_nom) & (q_nom < hi))


@pytest.mark.parametrize("dx, dy", DISPLACEMENTS)
def test_displaced_moves_the_com_by_ankle_angles_only(chain, q_nom, displaced_fn, dx, dy):
    q = np.asarray(displaced_fn(chain, jnp.asarray(q_nom), jnp.float64(dx), jnp.float64(dy)))
    np.testing.assert_allclose(com(chain, q)[:2], [dx, dy], atol=1e-9)
    others = np.setdiff1d(np.arange(12), ANKLE)
    np.testing.assert_array_equal(q[others], q_nom[others])
    if (dx, dy) != (0.0, 0.0):
        assert np.abs(q[ANKLE] - q_nom[ANKLE]).max() > 1e-3
    # a rigid lean about the stance ankle: every link above the foot turns by the same rotation
    k0, k1 = kin(chain, q_nom), kin(chain, q)
    turn = np.asarray(k1.rot[1] @ k0.rot[1].T)
    for link in range(1, 7):
        np.testing.assert_allclose(np.asarray(k1.rot[link] @ k0.rot[link].T), turn, atol=1e-12)
    # the stance foot (link 0) does not move
    np.testing.assert_allclose(np.asarray(k1.rot[0]), np.eye(3), atol=1e-15)
    np.testing.assert_allclose(np.asarray(k1.com[0]), np.asarray(k0.com[0]), atol=1e-15)
    # and MuJoCo agrees on the COM
    _, d = mj_frames(q)
    np.testing.assert_allclose(d.subtree_com[0][:2], [dx, dy], atol=1e-9)


@pytest.mark.parametrize("dx, dy", DISPLACEMENTS[1:])
def test_upright_lean_keeps_torso_and_swing_leg(chain, q_nom, dx, dy):
    """The upright lean tilts the stance leg only: COM at (dx, dy), torso and swing leg orientations
    unchanged, and (traced flag) the same function gives the rigid lean for False."""
    lean = jax.jit(posture.displaced)
    q = np.asarray(lean(chain, jnp.asarray(q_nom), jnp.float64(dx), jnp.float64(dy), True))
    np.testing.assert_allclose(com(chain, q)[:2], [dx, dy], atol=1e-9)
    k0, k1 = kin(chain, q_nom), kin(chain, q)
    for link in range(outputs.TORSO, 7):  # torso and the swing leg's links
        np.testing.assert_allclose(np.asarray(k1.rot[link]), np.asarray(k0.rot[link]), atol=1e-12)
    assert np.abs(q[ANKLE] - q_nom[ANKLE]).max() > 1e-3
    rigid = np.asarray(lean(chain, jnp.asarray(q_nom), jnp.float64(dx), jnp.float64(dy), False))
    np.testing.assert_array_equal(rigid, np.asarray(lean(chain, jnp.asarray(q_nom), jnp.float64(dx), jnp.float64(dy))))
    assert np.abs(rigid - q).max() > 1e-3


def test_displaced_monotone_in_the_ankle(chain, q_nom, displaced_fn):
    """Forward displacement pitches the stance ankle forward (positive pitch about y moves the COM to +x)."""
    fwd = np.asarray(displaced_fn(chain, jnp.asarray(q_nom), jnp.float64(0.1), jnp.float64(0.0)))
    back = np.asarray(displaced_fn(chain, jnp.asarray(q_nom), jnp.float64(-0.05), jnp.float64(0.0)))
    assert fwd[posture.PITCH] > q_nom[posture.PITCH] > back[posture.PITCH]


def test_vmap_over_a_grid(chain, q_nom, displaced_fn):
    dx, dy = np.meshgrid(np.linspace(X0 + 0.02, X1 - 0.02, 4), np.linspace(Y0 + 0.01, Y1 - 0.01, 3))
    dx, dy = dx.ravel(), dy.ravel()
    batch = jax.jit(jax.vmap(posture.displaced, in_axes=(None, None, 0, 0)))(chain, jnp.asarray(q_nom),
                                                                            jnp.asarray(dx), jnp.asarray(dy))
    coms = np.stack([com(chain, q) for q in np.asarray(batch)])
    np.testing.assert_allclose(coms[:, :2], np.stack([dx, dy], 1), atol=1e-9)
    for i in (0, len(dx) - 1):
        one = displaced_fn(chain, jnp.asarray(q_nom), jnp.float64(dx[i]), jnp.float64(dy[i]))
        np.testing.assert_allclose(np.asarray(batch[i]), np.asarray(one), atol=1e-12)


def test_setpoint_is_the_nominal_output(chain, q_nom):
    y = np.asarray(jax.jit(posture.setpoint)(chain, jnp.asarray(q_nom)))
    np.testing.assert_allclose(y[:2], 0.0, atol=1e-6)  # COM above the stance ankle
    np.testing.assert_allclose(y[3:6], 0.0, atol=1e-9)  # torso upright
    _, d = mj_frames(q_nom)
    pelvis = d.site_xpos[0]
    np.testing.assert_allclose(y[2], pelvis[2], atol=1e-12)
    swing = mujoco.mj_name2id(model.controller_model(), mujoco.mjtObj.mjOBJ_BODY, "swing_foot")
    np.testing.assert_allclose(y[6:9], d.xpos[swing], atol=1e-12)
    np.testing.assert_allclose(y[9:12], euler.angles(d.xmat[swing].reshape(3, 3)), atol=1e-12)


def test_float32_nominal_matches_float64(q_nom):
    with jax.enable_x64(False):
        chain32 = kinematics.chain_from_model(model.controller_model())
        q32 = posture.nominal(chain32)
        assert q32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(q32), q_nom, atol=1e-5)
