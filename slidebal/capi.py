"""The controller's kinematic and dynamic quantities from MuJoCo's C API (the cpu backend).

Fills the same `Kinematics` and `Dynamics` records as the JAX path, with NumPy arrays, from
`mj_forward`, `mj_jacBodyCom`, `mj_jacBody`, `mj_jac`, `mj_jacDot`, `mj_fullM` and `qfrc_bias`
(`mj_rne`) on the welded controller model, and NumPy (the static load and the world-axis
inertias from them). It is both the reference the JAX path is tested
against and the cpu backend's source of controller quantities.
"""

from __future__ import annotations

import mujoco
import numpy as np

from slidebal.dynamics import GRAVITY, Dynamics
from slidebal.kinematics import N_LINKS, Kinematics
from slidebal.model import LINKS


def _jacobians(m, d, point, body):
    """Linear and angular Jacobians (3, nv) of a world point on a body, and their (d/dt J) qdot."""
    jp, jr, jpd, jrd = (np.zeros((3, m.nv)) for _ in range(4))
    mujoco.mj_jac(m, d, jp, jr, point, body)
    mujoco.mj_jacDot(m, d, jpd, jrd, point, body)
    return jp, jr, jpd @ d.qvel, jrd @ d.qvel


def evaluate(m: mujoco.MjModel, d: mujoco.MjData, q, qdot) -> tuple[Kinematics, Dynamics]:
    """Set the controller model to (q, qdot) (n,) and read its kinematics and dynamics."""
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(m, d)
    links = [_jacobians(m, d, d.xipos[b].copy(), b) for b in range(1, N_LINKS + 1)]
    com_jac, ang_jac, com_bias, ang_bias = (np.stack(x) for x in zip(*links))
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    swing = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "swing_foot")
    pelvis = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pelvis")].copy()
    pj, _, pb, _ = _jacobians(m, d, pelvis, torso)
    sj, _, sb, _ = _jacobians(m, d, d.xpos[swing].copy(), swing)
    kin = Kinematics(
        rot=d.xmat[1:].reshape(N_LINKS, 3, 3).copy(), com=d.xipos[1:].copy(),
        com_jac=com_jac, com_bias=com_bias, ang_jac=ang_jac, ang_bias=ang_bias,
        pelvis=pelvis, pelvis_jac=pj, pelvis_bias=pb,
        swing_ankle=d.xpos[swing].copy(), swing_jac=sj, swing_bias=sb, qdot=np.array(qdot, float),
    )
    H = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, H)
    mass = m.body_mass[1:]
    rot = d.ximat[1:].reshape(N_LINKS, 3, 3)
    inertia = rot @ (m.body_inertia[1:, :, None] * np.eye(3)) @ rot.transpose(0, 2, 1)
    gravity = GRAVITY * mass @ com_jac[:, 2, :]  # (n,) [N m] sum_i Jv_i^T m_i g ez (dynamics.gravity_torque)
    dyn = Dynamics(H=H, bias=d.qfrc_bias.copy(), gravity=gravity, inertia=inertia)
    assert LINKS[0] == m.body(1).name
    return kin, dyn
