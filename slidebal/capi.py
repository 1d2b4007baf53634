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


def _jacobians(m, d, points, bodies):
    """Linear and angular Jacobians (k, 3, nv) of world points (k, 3), each on its body of bodies
    (k,), and their (d/dt J) qdot (k, 3)."""
    jac, jac_dot = np.zeros((2, len(bodies), 3, m.nv)), np.zeros((2, len(bodies), 3, m.nv))
    for i, (point, body) in enumerate(zip(points, bodies)):
        mujoco.mj_jac(m, d, jac[0, i], jac[1, i], point, body)
        mujoco.mj_jacDot(m, d, jac_dot[0, i], jac_dot[1, i], point, body)
    return jac[0], jac[1], jac_dot[0] @ d.qvel, jac_dot[1] @ d.qvel


def evaluate(m: mujoco.MjModel, d: mujoco.MjData, q, qdot) -> tuple[Kinematics, Dynamics]:
    """Set the controller model to (q, qdot) (n,) and read its kinematics and dynamics."""
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    swing = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "swing_foot")
    pelvis = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "pelvis")].copy()
    links = np.arange(1, N_LINKS + 1)
    # each link's COM, then the pelvis (on the torso) and the swing ankle
    lin, ang, lin_bias, ang_bias = _jacobians(m, d, [*d.xipos[links], pelvis, d.xpos[swing]], [*links, torso, swing])
    com_jac = lin[:N_LINKS]
    kin = Kinematics(
        rot=d.xmat[1:].reshape(N_LINKS, 3, 3).copy(), com=d.xipos[1:].copy(),
        com_jac=com_jac, com_bias=lin_bias[:N_LINKS], ang_jac=ang[:N_LINKS], ang_bias=ang_bias[:N_LINKS],
        pelvis=pelvis, pelvis_jac=lin[N_LINKS], pelvis_bias=lin_bias[N_LINKS],
        swing_ankle=d.xpos[swing].copy(), swing_jac=lin[N_LINKS + 1], swing_bias=lin_bias[N_LINKS + 1],
        qdot=np.array(qdot, float),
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
