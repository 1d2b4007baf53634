"""Whether an episode's initial state is possible: the lean of posture.displaced reaches the COM
displacement asked for, and no part of the body but the stance foot starts inside the floor.

Both backends start an episode at plant.initial_qpos(posture.displaced(...)); a displacement the
lean cannot reach leaves the Newton solve short of it, and one it reaches by pushing a part through
the floor (the upright lean's swing foot, say) starts the plant in an overlap it resolves with a
kick. Either would run as an ordinary episode whose start is not the one asked for.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from slidebal import kinematics, model, plant, posture
from slidebal.params import BipedParams

REACH_TOLERANCE = 1e-6  # [m] COM ground projection from (dx, dy)


@functools.lru_cache(maxsize=4)
def _start(p: BipedParams):
    """Jitted (dx, dy, upright) -> (COM ground projection (2,) [m], plant qpos (19,)), float64."""
    with jax.enable_x64(True):
        base = kinematics.chain_from_model(model.controller_model(p), jnp.float64)
        q_nom = posture.nominal(base, p)

    def start(dx, dy, upright):
        q0 = posture.displaced(base, q_nom, dx, dy, upright)
        return posture.com_xy(base, q0), plant.initial_qpos(q0, p, jnp.stack([dx, dy]))

    return jax.jit(start)


def problem(dx: float, dy: float, upright: bool, p: BipedParams = BipedParams()) -> str | None:
    """What makes the start at COM displacement (dx, dy) [m] with the lean `upright` (else rigid)
    impossible, in words, or None."""
    with jax.enable_x64(True):
        com, qpos = (np.asarray(a) for a in _start(p)(jnp.float64(dx), jnp.float64(dy), jnp.bool_(upright)))
    found = []
    if not np.linalg.norm(com - [dx, dy]) <= REACH_TOLERANCE:
        found.append(f"the lean puts the COM above ({com[0]:.3g}, {com[1]:.3g}) m, not ({dx:g}, {dy:g})")
    m = model.plant_model(p)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    floor = int(np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)[0])
    stance = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "stance_foot")
    gaps = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g): mujoco.mj_geomDistance(m, d, floor, g, 1.0, None)
            for g in range(m.ngeom) if g != floor and m.geom_bodyid[g] != stance}  # [m] negative: inside
    deepest = min(gaps, key=gaps.get)
    if not gaps[deepest] >= 0:
        found.append(f"{deepest} starts {-1e3 * gaps[deepest]:.0f} mm inside the floor")
    return ", and ".join(found) or None
