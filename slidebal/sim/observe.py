"""What the metrics read from the plant, for mjx.Data and mujoco.MjData alike (same field names)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import mujoco

from slidebal import fri, plant
from slidebal.sim.episode import Observation, sole_min_z


@dataclasses.dataclass(frozen=True)
class Ids:
    """Indices of the plant's named elements (static)."""

    stance_sole: int
    swing_sole: int
    pelvis: int
    half: tuple[float, float, float]  # sole box half sizes [m]

    @staticmethod
    def of(m: mujoco.MjModel) -> "Ids":
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        swing = gid("swing_sole")
        return Ids(gid("stance_sole"), swing, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pelvis"),
                   tuple(float(x) for x in m.geom_size[swing]))


def observation(d, ids: Ids) -> Observation:
    rot = jnp.reshape(jnp.asarray(d.geom_xmat), (-1, 3, 3))
    force, torque, origin = plant.root_wrench(d)
    fz_safe = jnp.where(jnp.abs(force[2]) > 1e-6, force, jnp.array([0.0, 0.0, 1e-6], force.dtype))
    return Observation(
        com=jnp.asarray(d.subtree_com[1]),
        pelvis_z=jnp.asarray(d.site_xpos[ids.pelvis, 2]),
        foot_tilt_cos=rot[ids.stance_sole, 2, 2],
        ankle_z=jnp.asarray(d.qpos[2]),
        ankle_xy=jnp.asarray(d.qpos[:2]),
        foot_heading=rot[ids.stance_sole, :2, 0],
        swing_min_z=sole_min_z(jnp.asarray(d.geom_xpos[ids.swing_sole]), rot[ids.swing_sole], jnp.asarray(ids.half)),
        cop=fri.cop_from_wrench(fz_safe, torque, origin),
    )
