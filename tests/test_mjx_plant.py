"""The MJX plant step against C MuJoCo (DESIGN.md section 7).

One program is compiled for the whole module: `slidebal.validate`'s jitted, vmapped `lax.scan` of
PLANT_STEPS `plant.step` calls from the PLANT_CELLS postures, in float32 (tens of seconds on a
2-core CPU; the persistent cache makes later runs fast). The float64 variant compiles a second
program and runs only with SLIDEBAL_TEST_MJX_X64=1.
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import fri, kinematics, legs, model, plant, posture, validate

pytestmark = pytest.mark.mjx


@pytest.fixture(scope="module")
def starts():
    """[(qpos (19,), ctrl (12,))] per validate.PLANT_CELLS, with C MuJoCo's (qpos (n, 19), force (n, 3)) run."""
    return [(qpos, ctrl, validate.c_plant_run(qpos, ctrl)) for qpos, ctrl in map(lambda c: validate.plant_start(*c), validate.PLANT_CELLS)]


def mjx_runs(starts, dtype):
    qpos, ctrl = (np.stack([s[k] for s in starts]) for k in (0, 1))
    qs, forces, seconds = validate.mjx_plant_run(qpos, ctrl, dtype)
    print(f"\nMJX {validate.PLANT_STEPS}-step scan x {len(starts)} ({jnp.dtype(dtype).name}) compiled in {seconds:.1f} s")
    return qs, forces


def check_tracks_c(mjx_qs, mjx_forces, c_qs, c_forces, tol_m, standing):
    w = validate.loaded_steps(c_forces)  # beyond, the foot is in the air: free flight and impacts
    assert w > 150 and np.all(np.isfinite(mjx_qs)) and np.all(np.isfinite(mjx_forces))
    mjx_qs, mjx_forces, c_qs, c_forces = mjx_qs[:w], mjx_forces[:w], c_qs[:w], c_forces[:w]
    deviation = np.linalg.norm(validate.body_positions(mjx_qs) - validate.body_positions(c_qs), axis=-1).max(axis=-1)  # (n,) [m]
    print(f"MJX vs C: max body position deviation {1e3 * deviation.max():.3f} mm over {len(c_qs)} steps "
          f"({1e3 * deviation[-1]:.3f} mm at the last)")
    assert deviation.max() < tol_m, deviation
    # the plant really moves over the window (so the comparison is not of two frozen states)
    moved = np.linalg.norm(validate.body_positions(c_qs[-1:]) - validate.body_positions(c_qs[:1]), axis=-1).max()
    assert moved > 1e-4
    # the floor carries the body: the root contact force tracks C MuJoCo's step by step, and on average
    weight = model.BipedParams().mass * 9.81
    np.testing.assert_allclose(mjx_forces[:10, 2], c_forces[:10, 2], rtol=1e-3)
    np.testing.assert_allclose(mjx_forces[:, 2].mean(), c_forces[:, 2].mean(), rtol=0.01)
    if standing:  # the nominal posture stands for the first 0.2 s (then, open loop, it tips); the lean one tips at once
        assert abs(c_forces[:100, 2].mean() - weight) < 0.1 * weight
    jumps = np.nonzero(np.abs(mjx_forces[:, 2] - c_forces[:, 2]) > 0.2 * weight)[0]
    print(f"MJX vs C: steps where the normal force differs by > 20% of the weight: {jumps.tolist()}")


def _leg_gaps(qs):
    """(n,) [m] the least leg gap (MuJoCo's geom distances) of plant qpos rows (n, 19)."""
    m = model.plant_model()
    d, ids = mujoco.MjData(m), legs.geom_ids(m)
    out = []
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out.append(min(mujoco.mj_geomDistance(m, d, ids[a], ids[b], 10.0, None) for a, b in model.LEG_PAIRS))
    return np.array(out)


def test_float32_scan_tracks_c_mujoco(starts):
    qs, forces = mjx_runs(starts, jnp.float32)
    for k, (_, _, (c_qs, c_forces)) in enumerate(starts):
        check_tracks_c(qs[k], forces[k], c_qs, c_forces, 1e-3 * validate.PLANT_TOLERANCE_MM["float32"], standing=k == 0)
    # the crossed start: the swing foot sinks into the stance shank, and in MJX as in C the legs'
    # contact pushes them apart within 40 steps (0.08 s)
    crossed = [k for k, c in enumerate(validate.PLANT_CELLS) if c[2] > 0]
    assert crossed
    for k in crossed:
        for run in (qs[k], starts[k][2][0]):
            gaps = _leg_gaps(run[[0, 40]])
            assert gaps[0] < -0.002 and gaps[1] > 0.0, gaps


@pytest.mark.skipif(os.environ.get("SLIDEBAL_TEST_MJX_X64") != "1", reason="set SLIDEBAL_TEST_MJX_X64=1 (compiles a second program)")
def test_float64_scan_tracks_c_mujoco(starts):
    with jax.enable_x64(True):
        qs, forces = mjx_runs(starts, jnp.float64)
    for k, (_, _, (c_qs, c_forces)) in enumerate(starts):
        check_tracks_c(qs[k], forces[k], c_qs, c_forces, 1e-3 * validate.PLANT_TOLERANCE_MM["float64"], standing=k == 0)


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
