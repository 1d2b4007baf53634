"""The legs as capsules: their distances, for the plant's metrics and the controller's QP rows.

Six capsules (`model.LEG_CAPSULES`): the stance thigh, shank and foot, and the swing ones; each
swing capsule against each stance capsule is a pair (`model.LEG_PAIRS`, 9). A capsule is a segment
(two ends) and a radius; the gap of a pair is the distance between the segments less both radii
(negative: the capsules overlap by that much). The same functions read the plant's geoms (world
ends from `geom_xpos`, `geom_xmat` of mjx.Data or mujoco.MjData) and the controller model's links.
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np

from slidebal.model import LEG_CAPSULES, LEG_PAIRS, LINKS

CAPSULE_LINKS = tuple(LINKS.index(name.removesuffix("_geom")) for name in LEG_CAPSULES)  # (6,) link of each


def closest_points(p0, p1, q0, q1):
    """(a (3,), b (3,)) the closest points of the segments p0-p1 and q0-q1 (each of positive length).

    Clamp the infinite lines' solution to the segments, one parameter and then the other
    (Ericson, Real-Time Collision Detection, 5.1.9)."""
    u, v, w = p1 - p0, q1 - q0, p0 - q0
    dot = lambda a, b: jnp.sum(a * b)  # noqa: E731  (elementwise: no batched matmul kernel under vmap)
    uu, vv, uv, uw, vw = dot(u, u), dot(v, v), dot(u, v), dot(u, w), dot(v, w)
    denom = uu * vv - uv**2  # >= 0; 0 for parallel segments
    s = jnp.where(denom > 1e-12 * uu * vv, jnp.clip((uv * vw - uw * vv) / jnp.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (uv * s + vw) / vv
    s = jnp.where(t < 0, jnp.clip(-uw / uu, 0.0, 1.0), jnp.where(t > 1, jnp.clip((uv - uw) / uu, 0.0, 1.0), s))
    t = jnp.clip(t, 0.0, 1.0)
    return p0 + s * u, q0 + t * v


def gaps(ends, radius):
    """(9,) [m] each pair's gap; ends: (6, 2, 3) [m] capsule ends, radius: (6,) [m]."""
    def one(i, j):
        a, b = closest_points(ends[i, 0], ends[i, 1], ends[j, 0], ends[j, 1])
        return jnp.linalg.norm(b - a) - radius[i] - radius[j]

    return jnp.stack([one(i, j) for i, j in LEG_PAIRS])


def world_ends(xpos, xmat, half):
    """(6, 2, 3) [m] capsule ends from the geoms' centres xpos (6, 3), orientations xmat (6, 3, 3)
    and half lengths half (6,) (a capsule lies along its geom's z)."""
    axis = xmat[:, :, 2] * half[:, None]
    return jnp.stack([xpos - axis, xpos + axis], 1)


def geom_ids(m: mujoco.MjModel) -> tuple[int, ...]:
    return tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) for name in LEG_CAPSULES)


def capsules(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(ends (6, 2, 3) [m], radius (6,) [m]) of the leg capsules in their links' COM frames
    (origin at the link's COM, link axes), from a model's geoms: a point there sits in the world
    at kin.com[link] + kin.rot[link] @ point."""
    ids = geom_ids(m)
    ends = np.zeros((len(ids), 2, 3))
    for k, g in enumerate(ids):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
        axis = rot.reshape(3, 3)[:, 2] * m.geom_size[g, 1]
        ends[k] = m.geom_pos[g] + np.stack([-axis, axis]) - m.body_ipos[m.geom_bodyid[g]]
    return ends, m.geom_size[list(ids), 0].copy()
