"""Anthropometric parameters of the biped (paper section II.A, DESIGN.md section 4).

One frozen object holds everything the model is built from: body height and mass, segment
fractions (Winter, Biomechanics and Motor Control of Human Movement, Table 4.1; Drillis-Contini
segment lengths), joint ranges and torque limits. `slidebal.model` turns it into MJCF.

Joint order is the order of the kinematic tree rooted at the stance (left) foot; the plant's qpos
is [free joint (7), these 12], the controller model's qpos is these 12.
"""

from __future__ import annotations

import dataclasses

_POLYGON_INWARD = (1.0, -1.0, 1.0, -1.0)  # the sign that moves each of (x_min, x_max, y_min, y_max) inward


@dataclasses.dataclass(frozen=True)
class Segment:
    """Winter-table row: fractions of body mass M and height H."""

    mass: float  # / M
    length: float  # / H
    com: float  # COM distance from the proximal end / length
    gyration: float  # radius of gyration about the COM, transverse axes / length
    radius: float  # capsule radius [m] (shape only; sets the longitudinal inertia)


@dataclasses.dataclass(frozen=True)
class Joint:
    """One hinge: name, axis in its body frame, range [rad], torque limit [N m], nominal angle."""

    name: str
    body: str
    axis: tuple[float, float, float]
    range: tuple[float, float]
    torque: float
    nominal: float = 0.0


# Hinges in tree order from the stance foot. Stance leg joints are the child-to-parent mirror of
# the swing leg's (the tree is rooted at the stance foot): ankle roll before pitch, hip flexion
# before ab/adduction before rotation, so that hip = -(ankle + knee) keeps the trunk upright.
JOINTS: tuple[Joint, ...] = (
    Joint("stance_ankle_roll", "stance_shank", (1, 0, 0), (-0.6, 0.6), 80.0),
    Joint("stance_ankle_pitch", "stance_shank", (0, 1, 0), (-0.8, 0.8), 150.0),
    Joint("stance_knee", "stance_thigh", (0, 1, 0), (-0.05, 2.4), 200.0, 0.10),
    Joint("stance_hip_flexion", "torso", (0, 1, 0), (-2.0, 1.2), 200.0, -0.10),
    Joint("stance_hip_adduction", "torso", (1, 0, 0), (-0.7, 0.7), 150.0),
    Joint("stance_hip_rotation", "torso", (0, 0, 1), (-0.7, 0.7), 60.0),
    Joint("swing_hip_flexion", "swing_thigh", (0, 1, 0), (-2.0, 0.6), 200.0, -0.50),
    Joint("swing_hip_adduction", "swing_thigh", (1, 0, 0), (-0.7, 0.7), 150.0),
    Joint("swing_hip_rotation", "swing_thigh", (0, 0, 1), (-0.7, 0.7), 60.0),
    Joint("swing_knee", "swing_shank", (0, 1, 0), (0.0, 2.4), 200.0, 1.00),
    Joint("swing_ankle_pitch", "swing_foot", (0, 1, 0), (-0.8, 0.8), 150.0, -0.50),
    Joint("swing_ankle_roll", "swing_foot", (1, 0, 0), (-0.6, 0.6), 80.0),
)


@dataclasses.dataclass(frozen=True)
class BipedParams:
    height: float = 1.75  # H [m]
    mass: float = 75.0  # M [kg]
    foot: Segment = Segment(0.0145, 0.152, 0.50, 0.475, 0.0)
    shank: Segment = Segment(0.0465, 0.246, 0.433, 0.302, 0.05)
    thigh: Segment = Segment(0.100, 0.245, 0.433, 0.323, 0.07)
    hat: Segment = Segment(0.678, 0.288, 0.626, 0.496, 0.15)  # hip joints to shoulder
    foot_width: float = 0.055  # / H
    ankle_height: float = 0.039  # / H
    toe: float = 0.22  # [m] front edge of the foot ahead of the ankle (paper section III)
    hip_width: float = 0.191  # / H, between the hip joints
    joints: tuple[Joint, ...] = JOINTS
    friction: float = 1.0  # foot-floor sliding friction coefficient
    contact_radius: float = 0.005  # [m] the sole's corner contact spheres
    contact_timeconst: float = 0.02  # [s] sole contact stiffness (MuJoCo solref time constant)
    timestep: float = 0.002  # [s] plant time step
    solver_iterations: int = 4  # MuJoCo constraint solver (Newton) iterations
    ls_iterations: int = 8

    # Derived lengths [m].
    def length(self, segment: Segment) -> float:
        return segment.length * self.height

    @property
    def foot_length(self) -> float:
        return self.foot.length * self.height

    @property
    def heel(self) -> float:
        """[m] rear edge of the foot behind the ankle."""
        return self.foot_length - self.toe

    @property
    def foot_half_width(self) -> float:
        return 0.5 * self.foot_width * self.height

    @property
    def ankle_z(self) -> float:
        return self.ankle_height * self.height

    @property
    def hip_separation(self) -> float:
        return self.hip_width * self.height

    def contact_centres(self) -> tuple[tuple[float, float, float], ...]:
        """[m] centres of a foot's four corner contact spheres in the foot (ankle) frame: toe left,
        toe right, heel left, heel right; their lowest points are the sole's corners."""
        z = -self.ankle_z + self.contact_radius
        return tuple((x, y * self.foot_half_width, z) for x, y in
                     [(self.toe, 1), (self.toe, -1), (-self.heel, 1), (-self.heel, -1)])

    def support_polygon(self, margin=0.0) -> tuple:
        """(x_min, x_max, y_min, y_max) [m] of the stance foot sole, stance ankle at the origin,
        each edge moved `margin` [m] inward (a float, or an array: then each edge is one like it)."""
        return tuple(edge + margin * inward for edge, inward in
                     zip((-self.heel, self.toe, -self.foot_half_width, self.foot_half_width), _POLYGON_INWARD))
