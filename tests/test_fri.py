"""The foot rotation indicator (paper eq. 16), its support-polygon margin and the CoP of contact wrenches."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import capi, dynamics, fri, kinematics, model, outputs, plant, posture
from slidebal.params import JOINTS, BipedParams

pytestmark = pytest.mark.usefixtures("x64")  # float64 throughout (tests/conftest.py)

P = BipedParams()
POLYGON = P.support_polygon()
SEEDS = range(5)
LO, HI = np.array([j.range for j in JOINTS]).T
G = dynamics.GRAVITY
# [m] (dx, dy) COM displacements inside the support polygon (x in [-0.046, 0.22], y in [-0.048, 0.048])
DISPLACEMENTS = [(0.0, 0.0), (0.1, 0.0), (-0.03, 0.0), (0.0, 0.02), (-0.04, 0.03), (0.18, -0.04)]
T0_DISCREPANCY_MM: dict[tuple[float, float], float] = {}  # measured |CoP - FRI| at the plant's start


@pytest.fixture(scope="module")
def fri_fn(x64):
    """(chain, q, qdot) -> (Kinematics, world inertias, Affine), jitted once."""

    def f(chain, q, qdot):
        kin = kinematics.kinematics(chain, q, qdot)
        inertia = dynamics.world_inertia(kin, chain.inertia)
        return kin, inertia, fri.affine(kin, chain.mass, inertia)

    return jax.jit(f)


@pytest.fixture(scope="module")
def q_nom(chain):
    return jax.jit(posture.nominal)(chain)


def random_state(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(LO, HI), rng.normal(0, 1.5, 12), rng.normal(0, 5, 12)


def eq16(kin, mass, inertia, qddot):
    """Eq. 16 written out link by link (links 2..7 above the stance foot, + the foot's weight)."""
    kin = jax.tree.map(np.asarray, kin)
    mass, inertia = np.asarray(mass), np.asarray(inertia)
    num_x = num_y = fz = 0.0
    for i in range(1, 7):
        x, y, z = kin.com[i]
        xdd, ydd, zdd = kin.com_jac[i] @ qddot + kin.com_bias[i]
        w = kin.ang_jac[i] @ kin.qdot
        wdot = kin.ang_jac[i] @ qddot + kin.ang_bias[i]
        hdot = inertia[i] @ wdot + np.cross(w, inertia[i] @ w)  # rate of angular momentum about the COM
        num_x += mass[i] * x * (zdd + G) - mass[i] * z * xdd - hdot[1]
        num_y += mass[i] * y * (zdd + G) - mass[i] * z * ydd + hdot[0]
        fz += mass[i] * (zdd + G)
    xf, yf, _ = kin.com[0]
    num_x += mass[0] * xf * G
    num_y += mass[0] * yf * G
    fz += mass[0] * G
    return np.array([num_x / fz, num_y / fz]), fz


@pytest.mark.parametrize("seed", SEEDS)
def test_affine_map_is_eq16(chain, fri_fn, seed):
    q, qdot, qddot = random_state(seed)
    kin, inertia, aff = fri_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    xy, fz = fri.point(aff, jnp.asarray(qddot))
    want_xy, want_fz = eq16(kin, chain.mass, inertia, qddot)
    np.testing.assert_allclose(np.asarray(fz), want_fz, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(xy), want_xy, rtol=0, atol=1e-11)
    # affine in qddot: the rows are the derivative of [Fz FRI, Fz] with respect to qddot
    lin = jax.jacfwd(lambda a: aff.rows @ a + aff.const)(jnp.asarray(qddot))
    np.testing.assert_allclose(np.asarray(lin), np.asarray(aff.rows), atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_fri_is_the_cop_of_the_ground_reaction_on_a_static_foot(cmodel, chain, fri_fn, seed):
    """MuJoCo's own reaction of the welded stance foot (cfrc_int, after mj_rnePostConstraint) at any
    (q, qdot, qddot) acts at the FRI with vertical force F_z: eq. 16 is the CoP of a static foot."""
    q, qdot, qddot = random_state(seed)
    d = mujoco.MjData(cmodel)
    d.qpos[:], d.qvel[:], d.qacc[:] = q, qdot, qddot
    mujoco.mj_inverse(cmodel, d)
    mujoco.mj_rnePostConstraint(cmodel, d)
    torque, force = d.cfrc_int[1, :3], d.cfrc_int[1, 3:]  # world on the stance foot, about subtree_com[1]
    cop = np.asarray(fri.cop_from_wrench(force, torque, d.subtree_com[1]))
    _, _, aff = fri_fn(chain, jnp.asarray(q), jnp.asarray(qdot))
    xy, fz = fri.point(aff, jnp.asarray(qddot))
    np.testing.assert_allclose(np.asarray(fz), force[2], rtol=1e-10)
    np.testing.assert_allclose(np.asarray(xy), cop, rtol=0, atol=1e-9)
    assert abs(float(fz) - P.mass * G) > 1.0  # a dynamic state, not the static load


@pytest.mark.parametrize("seed", SEEDS)
def test_yaw_moment_is_the_ground_reactions_on_a_static_foot(cmodel, chain, seed):
    """The same welded-foot reaction (cfrc_int): its vertical moment about the foot's COM line."""
    q, qdot, qddot = random_state(seed)
    d = mujoco.MjData(cmodel)
    d.qpos[:], d.qvel[:], d.qacc[:] = q, qdot, qddot
    mujoco.mj_inverse(cmodel, d)
    mujoco.mj_rnePostConstraint(cmodel, d)
    torque, force, origin = d.cfrc_int[1, :3], d.cfrc_int[1, 3:], d.subtree_com[1]
    kin = kinematics.kinematics(chain, jnp.asarray(q), jnp.asarray(qdot))
    rows, const = fri.yaw_moment(kin, chain.mass, dynamics.world_inertia(kin, chain.inertia))
    foot = np.asarray(kin.com[0])
    want = torque[2] + (origin - foot)[0] * force[1] - (origin - foot)[1] * force[0]  # moved to the foot's COM
    np.testing.assert_allclose(float(rows @ jnp.asarray(qddot) + const), want, rtol=1e-10, atol=1e-9)
    assert abs(want) > 1.0  # a state with a yaw moment to get right


def test_cop_from_wrench_of_a_point_force():
    rng = np.random.default_rng(0)
    for _ in range(5):
        c = np.array([*rng.uniform(-0.2, 0.2, 2), 0.0])  # where a force acts on the floor
        f = np.array([*rng.normal(0, 50, 2), rng.uniform(100, 900)])
        o = rng.normal(0, 0.5, 3)
        torque = np.cross(c - o, f) + np.array([0, 0, rng.normal()])  # a free yaw moment does not move it
        np.testing.assert_allclose(np.asarray(fri.cop_from_wrench(f, torque, o)), c[:2], atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_static_fri_is_the_com_projection(chain, fri_fn, seed):
    q, _, _ = random_state(seed)
    kin, _, aff = fri_fn(chain, jnp.asarray(q), jnp.zeros(12))
    xy, fz = fri.point(aff, jnp.zeros(12))
    np.testing.assert_allclose(np.asarray(xy), np.asarray(outputs.whole_com(kin, chain.mass))[:2], atol=1e-12)
    np.testing.assert_allclose(np.asarray(fz), P.mass * G, rtol=1e-12)


def test_margin_sign():
    rng = np.random.default_rng(1)
    x0, x1, y0, y1 = POLYGON
    for _ in range(50):
        xy = rng.uniform([x0 - 0.1, y0 - 0.1], [x1 + 0.1, y1 + 0.1])
        inside = x0 < xy[0] < x1 and y0 < xy[1] < y1
        m = float(fri.margin(jnp.asarray(xy), POLYGON))
        assert (m > 0) == inside, (xy, m)
        if inside:  # the distance to the nearest edge
            assert np.isclose(m, min(xy[0] - x0, x1 - xy[0], xy[1] - y0, y1 - xy[1]))
    np.testing.assert_allclose(float(fri.margin(jnp.array([x1, 0.0]), POLYGON)), 0.0, atol=1e-15)
    np.testing.assert_allclose(float(fri.margin(jnp.array([0.0, y0 - 0.01]), POLYGON)), -0.01, atol=1e-12)
    centre = jnp.array([(x0 + x1) / 2, (y0 + y1) / 2])
    np.testing.assert_allclose(float(fri.margin(centre, POLYGON)), (y1 - y0) / 2, atol=1e-12)


def contact_wrench(m, d):
    """Net contact force and moment about the stance ankle from mj_contactForce, world frame."""
    force, torque, origin = np.zeros(3), np.zeros(3), d.qpos[:3].copy()
    for i in range(d.ncon):
        c = d.contact[i]
        f6 = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, f6)
        frame = c.frame.reshape(3, 3)  # rows: normal, tangents
        sign = 1.0 if m.geom_bodyid[c.geom2] != 0 else -1.0  # f6 acts on geom2; we want it on the biped
        f = sign * frame.T @ f6[:3]
        force += f
        torque += np.cross(c.pos - origin, f) + sign * frame.T @ f6[3:]
    return force, torque, origin


@pytest.mark.parametrize("dx, dy", DISPLACEMENTS)
def test_plant_contact_cop_at_the_start_of_an_episode(cmodel, chain, fri_fn, q_nom, dx, dy):
    """The plant at rest on the floor (plant.initial_qpos), joints loaded with the gravity torque.

    The CoP from the contacts (mj_contactForce) and from the free joint's constraint force
    (plant.root_wrench) agree exactly. Against the static FRI (= COM projection) they differ:
    MuJoCo's soft contact does not start in equilibrium (every corner sphere sunk by SOLE_SINK, so
    the normal force is 0.85-1.2 of the weight and the foot starts to rock; with the sphere
    contacts the gap is up to ~30 mm at the polygon's edge); the measured gap is recorded in
    T0_DISCREPANCY_MM and bounded here.
    """
    q = np.asarray(posture.displaced(chain, q_nom, dx, dy))
    _, dyn = capi.evaluate(cmodel, mujoco.MjData(cmodel), q, np.zeros(12))
    m = model.plant_model()
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(plant.initial_qpos(jnp.asarray(q)))
    d.ctrl[:] = dyn.gravity
    mujoco.mj_forward(m, d)
    assert d.ncon == 4  # the four sole corners, swing foot clear
    force, torque, origin = contact_wrench(m, d)
    cop = np.asarray(fri.cop_from_wrench(force, torque, origin))
    rf, rt, ro = (np.array(x, np.float64) for x in plant.root_wrench(d))
    np.testing.assert_allclose(np.asarray(fri.cop_from_wrench(rf, rt, ro)), cop, atol=1e-6)
    np.testing.assert_allclose(rf, force, atol=1e-6)

    _, _, aff = fri_fn(chain, jnp.asarray(q), jnp.zeros(12))
    xy, fz = fri.point(aff, jnp.zeros(12))
    np.testing.assert_allclose(np.asarray(xy), [dx, dy], atol=1e-9)
    gap = np.linalg.norm(cop - np.asarray(xy))
    T0_DISCREPANCY_MM[(dx, dy)] = 1e3 * gap
    print(f"\n(dx, dy) = ({dx}, {dy}): contact CoP - FRI = {1e3 * (cop - np.asarray(xy))} mm, "
          f"Fz / weight = {force[2] / float(fz):.3f}")
    assert 0.8 < force[2] / float(fz) < 1.2
    assert fri.margin(jnp.asarray(cop), POLYGON) > 0
    assert gap < (2e-3 if (dx, dy) == (0.0, 0.0) else 3e-2)


@pytest.mark.parametrize("dx, dy", [(0.2, 0.06), (0.0, 0.07), (0.05, -0.01)])
def test_tilted_start_centres_the_sole_pressure(chain, q_nom, dx, dy):
    """plant.initial_qpos with a target CoP: the corner sinks (mean SOLE_SINK) centre on the target
    (pulled into the reachable diamond; at its edge the sink profile is planar only to first order
    in the tilt, so a corner may float by up to 0.15 mm), the controller still reads q0, and the
    links above the ankle keep their world orientation."""
    q = posture.displaced(chain, jnp.asarray(q_nom), jnp.float64(dx), jnp.float64(dy))
    qpos = plant.initial_qpos(q, P, jnp.array([dx, dy]))
    xy, sink = plant._corner_sinks(qpos[:7], P)
    want = np.asarray(plant.reachable_cop(jnp.array([dx, dy]), P))
    np.testing.assert_allclose(np.asarray(sink @ xy / jnp.sum(sink)), want, atol=1e-9)
    if abs(dx - 0.087) / 0.133 + abs(dy) / 0.048 < plant.PRESSURE_REACH:  # inside the diamond: the target itself
        np.testing.assert_allclose(want, [dx, dy], atol=1e-12)
    np.testing.assert_allclose(float(jnp.mean(sink)), plant.SOLE_SINK, atol=1e-12)
    assert float(jnp.min(sink)) >= -1.5e-4
    q_seen, _ = plant.controller_joints(qpos, jnp.zeros(18))
    np.testing.assert_allclose(np.asarray(q_seen), np.asarray(q), atol=1e-12)
    m = model.plant_model()
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(qpos)
    mujoco.mj_kinematics(m, d)
    flat = mujoco.MjData(m)
    flat.qpos[:] = np.asarray(plant.initial_qpos(q, P))
    mujoco.mj_kinematics(m, flat)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    np.testing.assert_allclose(d.xmat[torso], flat.xmat[torso], atol=1e-12)
