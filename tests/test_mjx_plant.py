"""The MJX plant step against C MuJoCo (DESIGN.md section 7).

One program is compiled for the whole module: a jitted `lax.scan` of N_STEPS `plant.step` calls in
float32 (tens of seconds on a 2-core CPU; the persistent cache makes later runs fast). The float64
variant compiles a second program and runs only with SLIDEBAL_TEST_MJX_X64=1.
"""

import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from slidebal import capi, fri, kinematics, model, plant, posture

pytestmark = pytest.mark.mjx

N_STEPS = 100
COMPILE_SECONDS: dict[str, float] = {}  # dtype -> seconds to lower and compile the rollout


def gravity_ctrl_and_qpos():
    """(ctrl (12,), qpos (19,)) float64: the nominal posture at rest on the floor, gravity-compensated."""
    with jax.enable_x64(True):
        chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
        q = np.asarray(jax.jit(posture.nominal)(chain))
        qpos = np.asarray(plant.initial_qpos(jnp.asarray(q)))
    cm = model.controller_model()
    _, dyn = capi.evaluate(cm, mujoco.MjData(cm), q, np.zeros(12))
    return np.asarray(dyn.gravity), qpos


def c_rollout(qpos, ctrl, n=N_STEPS):
    """C MuJoCo: qpos (n, 19) after each step and the root contact force (n, 3) before each step's integration."""
    m = model.plant_model()
    d = mujoco.MjData(m)
    d.qpos[:], d.ctrl[:] = qpos, ctrl
    qs, forces = [], []
    for _ in range(n):
        mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
        forces.append(np.array(plant.root_wrench(d)[0]))  # a copy: on MjData the force is a view of qfrc_constraint
    return np.stack(qs), np.stack(forces)


def mjx_rollout(qpos, ctrl, dtype):
    """Compile (timed) and run the MJX scan; returns (qpos (n, 19), root force (n, 3))."""
    m = plant.put_model()
    d0 = mjx.make_data(m).replace(qpos=jnp.asarray(qpos, dtype))  # made under the caller's x64 setting

    def run(d, u):
        def body(d, _):
            d = plant.step(m, d, u)
            return d, (d.qpos, plant.root_wrench(d)[0])

        return jax.lax.scan(body, d, None, length=N_STEPS)[1]

    start = time.perf_counter()
    compiled = jax.jit(run).lower(d0, jnp.asarray(ctrl, dtype)).compile()
    COMPILE_SECONDS[jnp.dtype(dtype).name] = seconds = time.perf_counter() - start
    print(f"\nMJX {N_STEPS}-step scan ({jnp.dtype(dtype).name}) compiled in {seconds:.1f} s")
    qs, forces = compiled(d0, jnp.asarray(ctrl, dtype))
    return np.asarray(qs, np.float64), np.asarray(forces, np.float64)


@pytest.fixture(scope="module")
def setup():
    ctrl, qpos = gravity_ctrl_and_qpos()
    return ctrl, qpos, c_rollout(qpos, ctrl)


@pytest.fixture(scope="module")
def float32_run(setup):
    ctrl, qpos, _ = setup
    return mjx_rollout(qpos, ctrl, jnp.float32)


def body_positions(qs):
    """(n, nbody, 3) world body positions of plant qpos rows (C forward kinematics)."""
    m = model.plant_model()
    d = mujoco.MjData(m)
    out = []
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out.append(d.xpos.copy())
    return np.stack(out)


def check_tracks_c(mjx_qs, mjx_forces, c_qs, c_forces, tol_m):
    assert np.all(np.isfinite(mjx_qs)) and np.all(np.isfinite(mjx_forces))
    deviation = np.linalg.norm(body_positions(mjx_qs) - body_positions(c_qs), axis=-1).max(axis=-1)  # (n,) [m]
    print(f"MJX vs C: max body position deviation {1e3 * deviation.max():.3f} mm over {len(c_qs)} steps "
          f"({1e3 * deviation[-1]:.3f} mm at the last)")
    assert deviation.max() < tol_m, deviation
    # the plant really moves over the window (so the comparison is not of two frozen states)
    moved = np.linalg.norm(body_positions(c_qs[-1:]) - body_positions(c_qs[:1]), axis=-1).max()
    assert moved > 1e-4
    # the floor carries the body: the root contact force tracks C MuJoCo's. Step by step only at the
    # start: MJX's normal force drops by ~450 N for one step every 18 steps here (steps 15, 33, ...,
    # in float32 and float64 alike) and recovers over the next ones, while C MuJoCo's stays smooth;
    # the impulse over the window and the positions agree.
    weight = model.BipedParams().mass * 9.81
    np.testing.assert_allclose(mjx_forces[:10, 2], c_forces[:10, 2], rtol=1e-3)
    np.testing.assert_allclose(mjx_forces[:, 2].mean(), c_forces[:, 2].mean(), rtol=0.01)
    assert abs(c_forces[:, 2].mean() - weight) < 0.1 * weight
    jumps = np.nonzero(np.abs(mjx_forces[:, 2] - c_forces[:, 2]) > 0.2 * weight)[0]
    print(f"MJX vs C: steps where the normal force differs by > 20% of the weight: {jumps.tolist()}")
    return deviation


def test_float32_scan_tracks_c_mujoco(setup, float32_run):
    _, _, (c_qs, c_forces) = setup
    check_tracks_c(*float32_run, c_qs, c_forces, tol_m=3e-3)
    assert COMPILE_SECONDS["float32"] > 0


@pytest.mark.skipif(os.environ.get("SLIDEBAL_TEST_MJX_X64") != "1", reason="set SLIDEBAL_TEST_MJX_X64=1 (compiles a second program)")
def test_float64_scan_tracks_c_mujoco(setup):
    ctrl, qpos, (c_qs, c_forces) = setup
    with jax.enable_x64(True):
        qs, forces = mjx_rollout(qpos, ctrl, jnp.float64)
    check_tracks_c(qs, forces, c_qs, c_forces, tol_m=1e-3)


@pytest.mark.parametrize("dx, dy", [(0.0, 0.0), (0.12, -0.03)])
def test_root_wrench_is_the_contact_force_sum(dx, dy):
    """plant.root_wrench (free-joint constraint force) = sum over contacts of mj_contactForce."""
    with jax.enable_x64(True):  # root_wrench rotates the torque with jax.numpy: float64 for a 1e-9 check
        _check_root_wrench(dx, dy)


def _check_root_wrench(dx, dy):
    chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
    q = np.asarray(posture.displaced(chain, jax.jit(posture.nominal)(chain), dx, dy))
    qpos = np.asarray(plant.initial_qpos(jnp.asarray(q)))
    m = model.plant_model()
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.qvel[:] = np.random.default_rng(0).normal(0, 0.05, m.nv)  # sliding a little: friction rows active
    d.qpos[3:7] = [np.cos(0.002), np.sin(0.002), 0, 0]  # tilted: not all corners touch equally
    mujoco.mj_forward(m, d)
    assert d.ncon >= 2
    force, torque = np.zeros(3), np.zeros(3)
    origin = d.qpos[:3]
    for i in range(d.ncon):
        c = d.contact[i]
        f6 = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, f6)
        frame = c.frame.reshape(3, 3)
        sign = 1.0 if m.geom_bodyid[c.geom2] != 0 else -1.0  # the force on the biped
        f, t = sign * frame.T @ f6[:3], sign * frame.T @ f6[3:]
        force += f
        torque += np.cross(c.pos - origin, f) + t
    got_force, got_torque, got_origin = (np.asarray(x) for x in plant.root_wrench(d))
    np.testing.assert_allclose(got_origin, origin)
    np.testing.assert_allclose(got_force, force, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got_torque, torque, rtol=1e-9, atol=1e-9)
    assert force[2] > 100.0
    np.testing.assert_allclose(np.asarray(fri.cop_from_wrench(got_force, got_torque, got_origin)),
                               np.asarray(fri.cop_from_wrench(force, torque, origin)), atol=1e-9)
