"""Disturbances beyond a lean on the cpu backend (MuJoCo C): an initial COM velocity (cell vx, vy)
and a push on the trunk (push_force, push_angle, push_time, push_duration). The jax backend's are
checked against these in tests/test_backends.py."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from slidebal import kinematics, model, plant, posture
from slidebal.params import BipedParams
from slidebal.sim import cell, rollout_cpu
from slidebal.simulator import Settings

ONE_STEP = Settings(duration=0.002, dtype="float64")
PLANT = model.plant_model()
ROOT = mujoco.mj_name2id(PLANT, mujoco.mjtObj.mjOBJ_BODY, "stance_foot")  # the tree's root: subtree = body
TRUNK = mujoco.mj_name2id(PLANT, mujoco.mjtObj.mjOBJ_BODY, "torso")
MASS = float(PLANT.body_subtreemass[ROOT])  # [kg]
P = dataclasses.replace(BipedParams(), timestep=ONE_STEP.sim_dt)  # as episode_cpu runs ONE_STEP


def start(values: dict, settings: Settings = ONE_STEP) -> rollout_cpu.Step:
    """The plant state a cpu episode of the cell `values` starts from (its first logged step)."""
    log = []
    rollout_cpu.episode_cpu(cell.scalars(values), settings, step_log=log)
    return log[0]


def com_velocity(qpos, qvel) -> np.ndarray:
    """(3,) [m/s] the whole-body COM velocity, MuJoCo C's mj_subtreeVel."""
    d = mujoco.MjData(PLANT)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(PLANT, d)
    mujoco.mj_subtreeVel(PLANT, d)
    return d.subtree_linvel[ROOT].copy()


def test_a_cell_without_velocity_or_push_starts_as_before_at_rest():
    """vx = vy = 0: the start is plant.initial_qpos of the displaced posture with qvel exactly zero,
    whatever the push's direction and timing when its force is zero."""
    values = dict(dx=0.05, dy=0.03, push_angle=40.0, push_time=0.0, push_duration=1.0)
    s = start(values)
    with jax.enable_x64(True):
        ctx = jax.tree.map(lambda x: x[0], rollout_cpu.episode_functions(P).context(
            {k: np.asarray([v]) for k, v in cell.scalars(values).items()}))
        qpos = plant.initial_qpos(ctx.q0, P, ctx.cop0)
    np.testing.assert_allclose(s.qpos, np.asarray(qpos), rtol=0, atol=1e-15)  # eager vs jitted: an ulp
    np.testing.assert_array_equal(s.qvel, np.zeros(PLANT.nv))


def test_a_zero_push_leaves_the_episode_bit_for_bit():
    settings = Settings(duration=0.03, trace_every=1, dtype="float64")
    quiet = rollout_cpu.episode_cpu(cell.scalars(dict(dy=0.05)), settings, keep_trace=True)[1]
    unpushed = rollout_cpu.episode_cpu(cell.scalars(dict(dy=0.05, push_time=0.0, push_duration=1.0, push_angle=90.0)),
                                       settings, keep_trace=True)[1]
    for field in quiet._fields:
        np.testing.assert_array_equal(getattr(quiet, field), getattr(unpushed, field))


@pytest.mark.parametrize("lean", cell.LEANS)
@pytest.mark.parametrize("dx, dy, vx, vy", [(0.05, 0.03, 0.2, -0.1), (-0.02, -0.04, -0.3, 0.25), (0.0, 0.0, 0.0, 0.4)])
def test_the_start_has_the_asked_com_velocity_and_the_stance_foot_at_rest(lean, dx, dy, vx, vy):
    s = start(dict(dx=dx, dy=dy, vx=vx, vy=vy, lean=cell.LEANS.index(lean)))
    np.testing.assert_allclose(com_velocity(s.qpos, s.qvel)[:2], [vx, vy], atol=1e-12)
    np.testing.assert_array_equal(s.qvel[:plant.N_FREE_V], 0.0)  # the stance foot's free joint


@pytest.mark.parametrize("lean", cell.LEANS)
def test_the_start_moves_along_the_lean(lean):
    """The body moves as posture.displaced does when (dx, dy) moves at (vx, vy): the plant's hinge
    rates are the central difference of the displaced posture along v (to the fraction of a degree
    the foot is tilted by, plant.initial_qpos, which turns the hinge axes a little)."""
    dx, dy, vx, vy = 0.06, -0.02, 0.25, 0.15
    s = start(dict(dx=dx, dy=dy, vx=vx, vy=vy, lean=cell.LEANS.index(lean)))
    with jax.enable_x64(True):
        chain = kinematics.chain_from_model(model.controller_model(), jnp.float64)
        q_nom = posture.nominal(chain)

        def at(t):  # (12,) [rad] the displaced posture at time t [s] of the moving displacement
            return np.asarray(posture.displaced(chain, q_nom, dx + vx * t, dy + vy * t, lean == "upright"))

        h = 1e-5  # [s]
        rates = (at(h) - at(-h)) / (2 * h)  # (12,) [rad/s]
    np.testing.assert_allclose(s.qvel[plant.N_FREE_V:], rates, atol=5e-3 * np.abs(rates).max())
    moving = np.flatnonzero(rates)
    assert set(moving) == set(np.flatnonzero(s.qvel[plant.N_FREE_V:]))  # the same joints move, no other


def test_the_push_is_the_trunk_force_whose_impulse_shows_in_the_momentum():
    """A cpu episode with a push, replayed step by step in MuJoCo C with the test's own force on the
    trunk (its logged torques, the force on the steps push_time / sim_dt ... + push_duration / sim_dt):
    the replay reproduces the episode exactly, and over it the body's horizontal momentum changes by
    the push's impulse plus the floor's horizontal force integrated (MuJoCo's, from the free joint's
    constraint force), to the Euler step's discretisation."""
    settings = Settings(duration=0.06, trace_every=1, dtype="float64")
    force, angle, first, count = 400.0, 30.0, 5, 10  # [N], [deg], plant steps
    values = dict(dx=0.02, dy=0.02, push_force=force, push_angle=angle,
                  push_time=first * settings.sim_dt, push_duration=count * settings.sim_dt)
    log = []
    _, trace = rollout_cpu.episode_cpu(cell.scalars(values), settings, keep_trace=True, step_log=log)
    push = force * np.array([np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle)), 0.0])  # [N]
    d = mujoco.MjData(PLANT)
    d.qpos[:], d.qvel[:] = log[0].qpos, log[0].qvel
    mujoco.mj_forward(PLANT, d)
    momentum0, floor = MASS * com_velocity(d.qpos, d.qvel), np.zeros(3)  # [N s]
    for k in range(len(log) - 1):
        d.ctrl[:] = trace.tau[k]
        d.xfrc_applied[TRUNK, :3] = push if first <= k < first + count else 0.0
        mujoco.mj_step(PLANT, d)
        floor += settings.sim_dt * plant.root_wrench(d)[0]  # the floor's force over the step
        np.testing.assert_array_equal(d.qpos, log[k + 1].qpos)
        np.testing.assert_array_equal(d.qvel, log[k + 1].qvel)
    gained = MASS * com_velocity(d.qpos, d.qvel) - momentum0 - floor  # [N s]
    impulse = push * count * settings.sim_dt  # 8 N s: one plant step more or less is 0.8 N s
    # Euler's momentum is not conserved exactly: P(q, qvel) changes by dt dP/dq (qvel_k+1 - qvel_k)
    # more than the forces say each step (0.06 N s in all here, the light foot's chatter).
    np.testing.assert_allclose(gained[:2], impulse[:2], atol=0.1)
