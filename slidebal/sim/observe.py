"""What the metrics read from the plant, for mjx.Data and mujoco.MjData alike (same field names).

`observation` is a pure function of the few arrays it reads (`Fields`), so the cpu backend jits it
once as the jax backend does, instead of dispatching its primitives one by one from Python.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np

from slidebal import fri, legs, plant
from slidebal.sim.episode import Observation, sole_min_z


@dataclasses.dataclass(frozen=True)
class Ids:
    """Indices of the plant's named elements (static)."""

    stance_sole: int
    swing_sole: int
    pelvis: int
    trunk: int  # the body pushed (episode.Push)
    half: tuple[float, float, float]  # sole box half sizes [m]
    legs: tuple[int, ...]  # the leg capsules' geoms (model.LEG_CAPSULES order)
    leg_half: tuple[float, ...]  # their half lengths [m]
    leg_radius: tuple[float, ...]  # their radii [m]

    @staticmethod
    def of(m: mujoco.MjModel) -> "Ids":
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        swing, capsules = gid("swing_sole"), legs.geom_ids(m)
        return Ids(gid("stance_sole"), swing, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pelvis"),
                   mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso"),
                   tuple(float(x) for x in m.geom_size[swing]), capsules,
                   tuple(float(m.geom_size[g, 1]) for g in capsules), tuple(float(m.geom_size[g, 0]) for g in capsules))


class Fields(NamedTuple):
    """The plant's arrays the observation reads (the names of mjx.Data's and mujoco.MjData's fields)."""

    qpos: object  # (19,)
    qfrc_constraint: object  # (18,)
    subtree_com: object  # (nbody, 3)
    site_xpos: object  # (nsite, 3)
    geom_xpos: object  # (ngeom, 3)
    geom_xmat: object  # (ngeom, 9) or (ngeom, 3, 3)


def fields(d) -> Fields:
    return Fields(*(getattr(d, name) for name in Fields._fields))


def observation(d: Fields, ids: Ids) -> Observation:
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
        leg_gap=jnp.min(legs.gaps(legs.world_ends(jnp.asarray(d.geom_xpos)[np.array(ids.legs)], rot[np.array(ids.legs)],
                                                  jnp.asarray(ids.leg_half)), jnp.asarray(ids.leg_radius))),
    )
