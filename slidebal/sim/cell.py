"""The biped's per-cell parameters and how they become controller gains.

A cell of a sweep is one episode: an initial COM displacement, a controller and its gains, and the
controller model's error. Everything here is an array of shape (B,) on the jax path (traced), so
one compiled program serves every cell of a sweep.
"""

from __future__ import annotations

from typing import Mapping

import jax.numpy as jnp
import numpy as np

from slidebal.controllers.qp_problem import Limits, Weights
from slidebal.controllers.sliding import SlidingGains
from slidebal.controllers.static_jacobian import StaticGains
from slidebal import legs
from slidebal.dynamics import GRAVITY
from slidebal.model import controller_model
from slidebal.params import BipedParams
from slidebal.simulator import Parameter, follow

CONTROLLERS = ("sliding", "static")
LEANS = ("rigid", "upright")  # how the initial posture is displaced (posture.displaced)
COM_SETPOINTS = ("foot", "world")  # where the controllers hold the COM setpoint (episode.anchored)

PARAMETERS = (
    Parameter("dx", 0.0, "m", "initial forward COM displacement from the setpoint", -0.5, 0.5),
    Parameter("dy", 0.0, "m", "initial lateral COM displacement (+ toward the stance side)", -0.5, 0.5),
    Parameter("vx", 0.0, "m/s", "initial forward COM velocity (the lean in motion, stance foot at rest: plant.initial_qvel)", -2.0, 2.0),
    Parameter("vy", 0.0, "m/s", "initial lateral COM velocity (+ toward the stance side)", -2.0, 2.0),
    Parameter("push_force", 0.0, "N", "horizontal push on the trunk at its COM, unknown to the controller (episode.push_force); 0: none", 0.0, 5000.0),
    Parameter("push_angle", 0.0, "deg", "the push's direction: 0 forward (+x), 90 toward the stance side (+y)", -360.0, 360.0),
    Parameter("push_time", 0.1, "s", "when the push starts (rounded to the plant step)", 0.0, 100.0),
    Parameter("push_duration", 0.1, "s", "how long the push lasts (rounded to the plant step): impulse push_force x push_duration", 0.0, 10.0),
    Parameter("controller", 0, "", "balance controller", choices=CONTROLLERS),
    Parameter("lean", 0, "", "initial posture: whole body tilted about the ankle, or torso kept upright", choices=LEANS),
    Parameter("com_setpoint", 1, "", "COM setpoint fixed to the welded model's stance foot (the paper's model), or held at its world start point through the measured stance ankle", choices=COM_SETPOINTS),
    Parameter("mass_error", 1.0, "", "controller model link masses / true masses", 0.2, 5.0),
    Parameter("inertia_error", 1.0, "", "controller model link inertias / true inertias", 0.2, 5.0),
    Parameter("sliding", 1.0, "", "sliding term on (1) or off (0)", 0.0, 1.0),
    Parameter("sliding_k", 0.1, "rad/s^2", "switching gain k of eq. 18, times each joint's inertia", 0.0, 1e3),
    Parameter("sliding_lambda", 5.0, "1/s", "sliding surface slope lambda of eq. 20", 0.0, 1e3),
    Parameter("sliding_damping", 0.5, "1/s", "damping of the tracking error rate (eq. 18), times each joint's inertia", 0.0, 500.0),
    Parameter("sliding_phi", 0.5, "rad/s", "boundary layer of sat(s/phi); 0 -> sgn", 0.0, 100.0),
    Parameter("com_kp", 25.68, "1/s^2", "sliding controller COM x stiffness (and y where set and com_kp_y is not)", 0.0, 1e4),
    Parameter("com_kp_y", 34.74, "1/s^2", "sliding controller COM y stiffness; unset: com_kp where that is set", 0.0, 1e4, follows="com_kp"),
    Parameter("com_kd", 12.71, "1/s", "sliding controller COM x damping (and y where set and com_kd_y is not)", 0.0, 1e3),
    Parameter("com_kd_y", 18.81, "1/s", "sliding controller COM y damping; unset: com_kd where that is set", 0.0, 1e3, follows="com_kd"),
    Parameter("body_kp", 30.0, "1/s^2", "sliding controller body roll/pitch/yaw stiffness where set, each unless set below (critically damped)", 0.0, 1e4),
    Parameter("body_kp_roll", 35.3, "1/s^2", "sliding controller body roll stiffness; unset: body_kp where that is set", 0.0, 1e4, follows="body_kp"),
    Parameter("body_kp_pitch", 85.47, "1/s^2", "sliding controller body pitch stiffness; unset: body_kp where that is set", 0.0, 1e4, follows="body_kp"),
    Parameter("body_kp_yaw", 30.0, "1/s^2", "sliding controller body yaw stiffness; unset: body_kp where that is set", 0.0, 1e4, follows="body_kp"),
    Parameter("swing_kp", 114.8, "1/s^2", "sliding controller swing-foot position stiffness (critically damped)", 0.0, 1e4),
    Parameter("static_com_kp", 732.9, "N/m", "static controller COM x/y stiffness", 0.0, 1e5),
    Parameter("static_com_kd_ratio", 0.3766, "s", "static controller COM damping / stiffness", 0.0, 10.0),
    Parameter("slack_weight_com", 31350.0, "", "QP cost of the COM x/y acceleration slacks", 0.0, 1e8),
    Parameter("slack_weight_height", 78.63, "", "QP cost of the body height acceleration slack", 0.0, 1e8),
    Parameter("slack_weight_body", 10.0, "", "QP cost of the body roll/pitch/yaw acceleration slacks where set (each unless set below)", 0.0, 1e8),
    Parameter("slack_weight_roll", 1.029, "", "QP cost of the body roll acceleration slack; unset: slack_weight_body where that is set", 0.0, 1e8, follows="slack_weight_body"),
    Parameter("slack_weight_pitch", 4.795, "", "QP cost of the body pitch acceleration slack; unset: slack_weight_body where that is set", 0.0, 1e8, follows="slack_weight_body"),
    Parameter("slack_weight_yaw", 10.0, "", "QP cost of the body yaw acceleration slack; unset: slack_weight_body where that is set", 0.0, 1e8, follows="slack_weight_body"),
    Parameter("slack_weight_swing", 0.2246, "", "QP cost of the six swing-foot pose acceleration slacks", 0.0, 1e8),
    Parameter("torque_weight", 0.0002689, "", "QP cost of joint torques", 0.0, 1e3),
    Parameter("polygon_margin", 0.01402, "m", "the sliding controller's QP keeps the FRI this far inside the foot", 0.0, 0.04),
    Parameter("support_load", 0.6736, "", "least vertical ground force the sliding controller's QP allows, / body weight", 0.0, 1.0),
    Parameter("swing_clearance", 0.01795, "m", "the sliding controller's QP keeps the swing sole this high above the floor over its look-ahead (beyond the paper); negative: no such rows", -1.0, 0.3),
    Parameter("foot_friction", 0.3637, "", "friction coefficient the sliding controller's QP keeps the stance foot's ground force within (the plant's: 1); 0 -> no such rows", 0.0, 2.0),
    Parameter("leg_clearance", 0.04068, "m", "the sliding controller's QP keeps every swing-leg capsule this far from every stance-leg capsule over its look-ahead (beyond the paper); negative: no such rows", -1.0, 0.3),
)
CHOICES = {p.name for p in PARAMETERS if p.choices}  # integer-coded parameters (index into the choices)
# Each controller's tunable parameters, with the span `slidebal tune` searches where a config does
# not narrow it: name -> (low, high, log), log meaning uniform in log(value) (the spans of the
# Latin-hypercube searches sweeps/tune_sliding.toml and sweeps/tune_static.toml).
TUNABLE = {
    "sliding": {
        "com_kp": (5.0, 80.0, True), "com_kd": (4.0, 30.0, True),  # [1/s^2], [1/s]
        "com_kp_y": (5.0, 120.0, True), "com_kd_y": (4.0, 30.0, True),  # [1/s^2], [1/s]
        "body_kp_roll": (5.0, 120.0, True), "body_kp_pitch": (5.0, 150.0, True), "swing_kp": (10.0, 200.0, True),  # [1/s^2]
        "slack_weight_com": (1e2, 1e6, True), "slack_weight_height": (10.0, 1e4, True),
        "slack_weight_roll": (1.0, 1e4, True), "slack_weight_pitch": (1.0, 1e4, True),
        "slack_weight_swing": (0.1, 100.0, True), "torque_weight": (1e-6, 1e-3, True),
        "support_load": (0.6, 0.95, False), "polygon_margin": (0.005, 0.03, False),  # [/ body weight], [m]
        "swing_clearance": (0.005, 0.05, False), "leg_clearance": (0.005, 0.05, False),  # [m]
        "foot_friction": (0.3, 1.0, False),
    },
    "static": {"static_com_kp": (50.0, 1e4, True), "static_com_kd_ratio": (0.01, 3.0, True)},  # [N/m], [s]
}

# Stiffness of the body height and the swing foot's orientation [1/s^2] (critically damped).
HEIGHT_KP = 100.0
SWING_ANGLE_KP = 30.0
STATIC_OTHER_KP = np.array([3000.0, 600.0, 600.0, 300.0, 300.0, 300.0, 300.0, 2.0, 2.0, 2.0])  # [N/m | N m/rad]
STATIC_OTHER_KD = 0.1 * STATIC_OTHER_KP
# The sliding term (eq. 18) acts on every joint but the stance ankle's two: their torques place the
# FRI, and a correction that bypasses the QP there pushed the centre of pressure out of the foot
# (with 10-20 % mass error the lateral case fell with the term on and recovered with it off).
SLIDING_JOINTS = np.r_[0.0, 0.0, np.ones(10)]
JOINT_HORIZON = 0.1  # [s] look-ahead of the joint-limit bounds
GRIP_RADIUS = 0.03  # [m] torsional friction arm of the sole (its corners are 5-17 cm from its centre)


def defaults(batch: int) -> dict[str, np.ndarray]:
    return {p.name: np.full(batch, p.default, np.float64 if not p.choices else np.int32) for p in PARAMETERS}


def scalars(overrides: Mapping = {}) -> dict:
    """One cell, parameter name -> scalar: the defaults with `overrides`; a parameter that follows
    another (com_kp_y follows com_kp, ...) and is not overridden takes that one's value where that
    one is overridden."""
    values = {k: v[0].item() for k, v in defaults(1).items()} | dict(overrides)
    return follow(values, overrides, PARAMETERS)


def _rows(com_x, com_y, other):
    """(B, 12) per-output values in output order: COM x, y from com_x, com_y (B,), the other ten
    outputs (body z; body roll, pitch, yaw; swing foot x, y, z; swing roll, pitch, yaw) from other (..., 10)."""
    com = jnp.stack(jnp.broadcast_arrays(jnp.asarray(com_x), jnp.asarray(com_y)), -1)  # (B, 2)
    other = jnp.broadcast_to(jnp.asarray(other, com.dtype), com.shape[:-1] + (10,))
    return jnp.concatenate([com, other], -1)


def _others(height, body, swing, swing_angle):
    """(..., 10) the other ten outputs' values from (B,) arrays or scalars: one for the body height,
    body = (roll, pitch, yaw), one for the swing foot's position and one for its orientation."""
    values = (height, *body, swing, swing, swing, swing_angle, swing_angle, swing_angle)
    return jnp.stack(jnp.broadcast_arrays(*[jnp.asarray(v) for v in values]), -1)


def sliding_gains(cells: Mapping, p: BipedParams, dtype, joint_inertia) -> SlidingGains:
    """joint_inertia: (n,) [kg m^2] diagonal of H at the nominal posture; it scales the sliding
    term per joint (k, damping are accelerations), so one setting suits a 1 kg foot and the trunk."""
    c = {k: jnp.asarray(v, dtype) for k, v in cells.items() if k != "controller"}
    B = c["dx"].shape
    n = len(p.joints)
    full = lambda x: jnp.broadcast_to(jnp.asarray(x, dtype), B + np.shape(x))  # noqa: E731
    polygon = jnp.stack(p.support_polygon(jnp.asarray(c["polygon_margin"], dtype)), -1)  # (B, 4) [m]
    leg_ends, leg_radius = legs.capsules(controller_model(p))
    limits = Limits(
        torque=full(np.array([j.torque for j in p.joints])),
        q_min=full(np.array([j.range[0] for j in p.joints])), q_max=full(np.array([j.range[1] for j in p.joints])),
        polygon=polygon, horizon=full(JOINT_HORIZON), fz_min=c["support_load"] * p.mass * GRAVITY, friction=c["foot_friction"],
        grip_radius=full(GRIP_RADIUS), swing_spheres=full(np.array(p.contact_centres())),
        swing_floor=jnp.where(c["swing_clearance"] >= 0, c["swing_clearance"] + p.contact_radius, -jnp.inf),
        leg_ends=full(leg_ends), leg_radius=full(leg_radius),
        leg_gap=jnp.where(c["leg_clearance"] >= 0, c["leg_clearance"], -jnp.inf),
    )
    body_weights = (c["slack_weight_roll"], c["slack_weight_pitch"], c["slack_weight_yaw"])
    slack = _rows(c["slack_weight_com"], c["slack_weight_com"],
                  _others(c["slack_weight_height"], body_weights, c["slack_weight_swing"], c["slack_weight_swing"]))
    body_kp = (c["body_kp_roll"], c["body_kp_pitch"], c["body_kp_yaw"])
    other_kp = _others(HEIGHT_KP, body_kp, c["swing_kp"], SWING_ANGLE_KP)  # (B, 10) [1/s^2]
    kp = _rows(c["com_kp"], c["com_kp_y"], other_kp)
    kd = _rows(c["com_kd"], c["com_kd_y"], 2.0 * jnp.sqrt(other_kp))
    weights = Weights(slack=slack,
                      torque=jnp.broadcast_to(c["torque_weight"][..., None], B + (n,)),
                      regularization=full(1e-6))
    scale = jnp.asarray(joint_inertia, dtype) * jnp.asarray(SLIDING_JOINTS, dtype)  # (n,) [kg m^2]
    per_joint = lambda x: x[..., None] * scale  # noqa: E731
    return SlidingGains(
        kp=kp, kd=kd, weights=weights, limits=limits,
        on=c["sliding"], k=per_joint(c["sliding_k"]), slope=jnp.broadcast_to(c["sliding_lambda"][..., None], B + (n,)),
        damping=per_joint(c["sliding_damping"]), phi=c["sliding_phi"],
    )


def static_gains(cells: Mapping, dtype) -> StaticGains:
    kp = jnp.asarray(cells["static_com_kp"], dtype)
    kd = kp * jnp.asarray(cells["static_com_kd_ratio"], dtype)
    return StaticGains(kp=_rows(kp, kp, STATIC_OTHER_KP), kd=_rows(kd, kd, STATIC_OTHER_KD))
