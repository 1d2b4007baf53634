"""The legs' capsules: their gaps against MuJoCo's own geom distances, and crossed legs pushing
each other apart in the plant."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import legs, model
from slidebal.sim import observe

pytestmark = pytest.mark.usefixtures("x64")


@pytest.fixture(scope="module")
def plant():
    return model.plant_model()


def _random_posture(m, d, rng, crossing):
    """Random joint angles (crossing: the swing hip turned in, toward the stance leg) and forward kinematics."""
    lo, hi = m.jnt_range[1:, 0], m.jnt_range[1:, 1]
    d.qpos[:] = 0.0
    d.qpos[3] = 1.0
    d.qpos[7:] = rng.uniform(lo, hi) * 0.6
    if crossing:
        d.qpos[7 + m.joint("swing_hip_adduction").id - 1] = rng.uniform(0.3, 0.7)
    mujoco.mj_kinematics(m, d)


def test_gaps_are_mujocos_geom_distances(plant):
    """Over 60 random postures (half with the legs crossed, some overlapping): each pair's gap is
    mj_geomDistance of its two capsules (signed: negative where they overlap)."""
    d = mujoco.MjData(plant)
    rng = np.random.default_rng(0)
    ids = observe.Ids.of(plant)
    ends_of = jax.jit(lambda xpos, xmat: legs.gaps(legs.world_ends(xpos, xmat, jnp.asarray(ids.leg_half)),
                                                  jnp.asarray(ids.leg_radius)))
    overlaps = 0
    for k in range(60):
        _random_posture(plant, d, rng, crossing=k % 2 == 1)
        gaps = np.asarray(ends_of(d.geom_xpos[list(ids.legs)], d.geom_xmat[list(ids.legs)].reshape(-1, 3, 3)))
        expected = [mujoco.mj_geomDistance(plant, d, ids.legs[a], ids.legs[b], 10.0, None) for a, b in model.LEG_PAIRS]
        np.testing.assert_allclose(gaps, expected, atol=1e-7)
        overlaps += np.sum(gaps < 0)
    assert overlaps > 5  # the check covers overlapping capsules too


def test_capsules_in_link_frames_sit_where_the_geoms_are(plant):
    """legs.capsules' ends, carried by each link's COM frame, are the plant geoms' ends."""
    d = mujoco.MjData(plant)
    _random_posture(plant, d, np.random.default_rng(1), crossing=False)
    ends, radius = legs.capsules(model.controller_model())
    ids = observe.Ids.of(plant)
    world = np.asarray(legs.world_ends(d.geom_xpos[list(ids.legs)], d.geom_xmat[list(ids.legs)].reshape(-1, 3, 3),
                                       np.asarray(ids.leg_half)))
    bodies = [plant.body(model.LINKS[link]).id for link in legs.CAPSULE_LINKS]
    carried = d.xipos[bodies][:, None] + np.einsum("kij,kej->kei", d.xmat[bodies].reshape(-1, 3, 3), ends)
    np.testing.assert_allclose(carried, world, atol=1e-12)
    np.testing.assert_allclose(radius, ids.leg_radius)


def test_crossed_legs_push_each_other_apart_on_the_cpu_plant(plant):
    """The swing thigh turned in across the stance leg: MuJoCo finds the leg contacts, and their
    constraints push the legs apart (normal forces >= 0, their sum positive)."""
    d = mujoco.MjData(plant)
    d.qpos[3] = 1.0
    d.qpos[2] = 0.5  # in the air: no floor contact
    d.qpos[7 + plant.joint("swing_hip_adduction").id - 1] = 0.6
    mujoco.mj_forward(plant, d)
    names = [(plant.geom(c.geom1).name, plant.geom(c.geom2).name) for c in d.contact[:d.ncon]]
    assert ("stance_thigh_geom", "swing_thigh_geom") in names
    forces = np.array([d.efc_force[c.efc_address] for c in d.contact[:d.ncon]])
    assert all(c.dist < 0 for c in d.contact[:d.ncon]) and np.all(forces >= 0) and forces.sum() > 100.0
