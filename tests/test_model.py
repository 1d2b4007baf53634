"""The biped MJCF against its parameter table (DESIGN.md section 4, paper section II.A)."""

import mujoco
import numpy as np
import pytest

from slidebal import model
from slidebal.model import LEG_CAPSULES, LEG_PAIRS, ASSET, CONTACTS, LINKS
from slidebal.params import JOINTS, BipedParams

P = BipedParams()


@pytest.fixture(scope="module")
def plant():
    return model.plant_model()


@pytest.fixture(scope="module")
def controller():
    return model.controller_model()


@pytest.fixture(params=["plant", "controller"])
def either(request, plant, controller):
    return {"plant": plant, "controller": controller}[request.param]


def body_id(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


def test_masses_sum_to_body_mass(either):
    assert either.body_mass[0] == 0.0
    np.testing.assert_allclose(either.body_mass.sum(), P.mass, rtol=1e-12)


def test_segment_masses_match_table(either):
    table = {"foot": P.foot, "shank": P.shank, "thigh": P.thigh, "torso": P.hat}
    for link in LINKS:
        segment = table[link.split("_")[-1]]
        np.testing.assert_allclose(either.body_mass[body_id(either, link)], segment.mass * P.mass,
                                   rtol=1e-12, err_msg=link)
    # Winter table fractions of the seven links add up to 1 (two feet, shanks, thighs + HAT).
    np.testing.assert_allclose(2 * (P.foot.mass + P.shank.mass + P.thigh.mass) + P.hat.mass, 1.0, atol=1e-12)


def test_inertias_positive_and_satisfy_triangle_inequality(either):
    for link in LINKS:
        a, b, c = either.body_inertia[body_id(either, link)]
        assert min(a, b, c) > 0, link
        assert a + b >= c and b + c >= a and a + c >= b, link


def test_support_polygon_is_the_papers():
    x0, x1, y0, y1 = P.support_polygon()
    assert abs(y1 - 0.05) < 0.005 and abs(y0 + 0.05) < 0.005
    assert abs(x1 - 0.22) < 1e-9
    assert x0 < 0 and np.isclose(x1 - x0, P.foot_length)


def test_sole_geometry_equals_support_polygon(plant):
    """The sole box in the stance foot frame spans exactly the support polygon, bottom at -ankle_z."""
    g = mujoco.mj_name2id(plant, mujoco.mjtObj.mjOBJ_GEOM, "stance_sole")
    assert plant.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    centre, half = plant.geom_pos[g], plant.geom_size[g]
    np.testing.assert_allclose(plant.geom_quat[g], [1, 0, 0, 0])
    x0, x1, y0, y1 = P.support_polygon()
    np.testing.assert_allclose([centre[0] - half[0], centre[0] + half[0], centre[1] - half[1], centre[1] + half[1]],
                               [x0, x1, y0, y1], atol=1e-12)
    np.testing.assert_allclose(centre[2] - half[2], -P.ankle_z, atol=1e-12)


def test_upright_com_height(controller):
    d = mujoco.MjData(controller)
    mujoco.mj_forward(controller, d)
    com = d.subtree_com[0]
    # stance foot welded with its ankle at ankle_z above the floor: COM height above the floor
    assert 0.54 * P.height < com[2] < 0.59 * P.height, com[2] / P.height


def test_dimensions(plant, controller):
    assert (plant.nq, plant.nv, plant.nu) == (19, 18, 12)
    assert (controller.nq, controller.nv, controller.nu) == (12, 12, 12)
    assert plant.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert plant.body(plant.jnt_bodyid[0]).name == "stance_foot"
    assert all(controller.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    assert [controller.body(b).name for b in range(1, controller.nbody)] == list(LINKS)
    assert [plant.body(b).name for b in range(1, plant.nbody)] == list(LINKS)


def test_committed_asset_is_current():
    assert ASSET.read_text() == model.mjcf(), "slidebal/assets/biped.xml is stale: run `python -m slidebal.model`"


def test_asset_loads_as_plant(plant):
    m = mujoco.MjModel.from_xml_path(str(ASSET))
    assert (m.nq, m.nv, m.nu) == (plant.nq, plant.nv, plant.nu)
    # MjSpec.to_xml writes 6 significant digits: the asset is the plant to that precision (the
    # simulations use the compiled spec, `model.plant_model`, not the file)
    for field in ("body_mass", "body_inertia", "body_ipos", "body_pos", "jnt_range", "geom_size", "geom_pos"):
        np.testing.assert_allclose(getattr(m, field), getattr(plant, field), rtol=1e-5, atol=1e-9, err_msg=field)


def test_only_soles_and_floor_collide_and_the_legs_by_pairs(plant, controller):
    colliding = {plant.geom(g).name for g in range(plant.ngeom)
                 if plant.geom_contype[g] or plant.geom_conaffinity[g]}
    assert colliding == {"floor", *CONTACTS}
    # the soles touch the floor (contype & conaffinity), not each other (the feet are excluded)
    ids = {n: mujoco.mj_name2id(plant, mujoco.mjtObj.mjOBJ_GEOM, n) for n in colliding}
    for sole in CONTACTS:
        assert plant.geom_contype[ids[sole]] & plant.geom_conaffinity[ids["floor"]]
    # the legs: each swing capsule with each stance capsule, frictionless (one constraint row each)
    pairs = {(plant.geom(plant.pair_geom1[k]).name, plant.geom(plant.pair_geom2[k]).name) for k in range(plant.npair)}
    assert pairs == {(LEG_CAPSULES[a], LEG_CAPSULES[b]) for a, b in LEG_PAIRS} and len(pairs) == 9
    assert all(name.startswith("stance") for name, _ in pairs) and all(name.startswith("swing") for _, name in pairs)
    assert set(plant.pair_dim) == {1} and controller.npair == 0
    # MJX carries every candidate pair in every step: the 8 sphere-floor pairs (24 without the
    # exclusion of the feet) and the 9 leg pairs
    from slidebal._mjx_import import mjx

    assert mjx.make_data(mjx.put_model(plant))._impl.contact.dist.shape == (len(CONTACTS) + len(LEG_PAIRS),)
    # the welded controller model has no floor and never needs contacts
    assert "floor" not in {controller.geom(g).name for g in range(controller.ngeom)}


def joint_names(m):
    return [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]


def test_joint_order_and_axes_match_table(either):
    assert joint_names(either) == [j.name for j in JOINTS]
    hinges = [j for j in range(either.njnt) if either.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    for j, spec in zip(hinges, JOINTS):
        assert either.body(either.jnt_bodyid[j]).name == spec.body, spec.name
        np.testing.assert_allclose(either.jnt_axis[j], spec.axis, err_msg=spec.name)
        assert either.jnt_limited[j], spec.name


def test_joint_ranges_in_radians(either):
    hinges = [j for j in range(either.njnt) if either.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    np.testing.assert_allclose(either.jnt_range[hinges], [j.range for j in JOINTS], rtol=1e-12)
    nominal = model.nominal_joint_angles()
    lo, hi = either.jnt_range[hinges].T
    assert np.all((lo <= nominal) & (nominal <= hi))


def test_actuators_are_torque_motors_with_table_limits(either):
    assert [either.actuator(a).name for a in range(either.nu)] == [j.name for j in JOINTS]
    np.testing.assert_allclose(either.actuator_ctrlrange, [(-j.torque, j.torque) for j in JOINTS])
    assert all(either.actuator_ctrllimited)
    assert all(either.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    np.testing.assert_allclose(either.actuator_gear[:, 0], 1.0)
    # actuator k drives hinge k: qfrc_actuator = ctrl on the hinges
    d = mujoco.MjData(either)
    d.ctrl[:] = np.linspace(-5, 5, either.nu)
    mujoco.mj_forward(either, d)
    np.testing.assert_allclose(d.qfrc_actuator[either.nv - 12:], d.ctrl, atol=1e-12)


def test_plant_and_controller_share_the_tree(plant, controller):
    np.testing.assert_array_equal(plant.body_mass, controller.body_mass)
    np.testing.assert_array_equal(plant.body_inertia, controller.body_inertia)
    np.testing.assert_array_equal(plant.body_ipos, controller.body_ipos)
    np.testing.assert_array_equal(plant.body_pos, controller.body_pos)
    np.testing.assert_array_equal(plant.jnt_axis[1:], controller.jnt_axis)
    assert plant.opt.timestep == P.timestep and plant.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


@pytest.mark.parametrize("mass_error, inertia_error", [(1.2, 0.7), (0.8, 1.0)])
def test_scaled_controller_model(controller, mass_error, inertia_error):
    m = model.scaled_controller_model(P, mass_error, inertia_error)
    np.testing.assert_allclose(m.body_mass, controller.body_mass * mass_error, rtol=1e-12)
    np.testing.assert_allclose(m.body_inertia, controller.body_inertia * inertia_error, rtol=1e-12)
    np.testing.assert_allclose(m.body_mass.sum(), P.mass * mass_error, rtol=1e-12)
    np.testing.assert_array_equal(m.body_ipos, controller.body_ipos)
    np.testing.assert_array_equal(m.jnt_range, controller.jnt_range)
    # the cached controller model is not touched
    np.testing.assert_allclose(model.controller_model().body_mass.sum(), P.mass)
