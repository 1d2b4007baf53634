"""The capture bound of slidebal.capture: its arithmetic by hand, its claim by integrating the
pendulum, and the biped's numbers."""

import numpy as np
import pytest

from slidebal import capture
from slidebal.params import BipedParams


def test_flywheel_reach_by_hand():
    """tau 100 N m, I 2 kg m^2, theta 0.5 rad, m 50 kg, z 1 m: t1 = sqrt(0.5 * 2 / 100) = 0.1 s,
    omega = sqrt(9.81) = 3.1321 1/s, 100 / 490.5 * (1 - exp(-0.31321))^2 = 0.20387 * 0.26892^2."""
    assert capture.flywheel_reach(100.0, 2.0, 0.5, 50.0, 1.0) == pytest.approx(0.0147419, rel=1e-5)


def _capture_point_after_flywheel(x0, torque, inertia, angle, mass, z, dt=1e-5):
    """Integrate xddot = omega^2 x - tau / (m z) (RK4, pivot at 0) from rest at x0 through the
    bang-bang torque; returns the capture point x + xdot / omega when the flywheel has stopped and
    the turn the flywheel made."""
    omega = np.sqrt(capture.GRAVITY / z)
    t1 = np.sqrt(angle * inertia / torque)
    steps = int(round(t1 / dt))
    h = t1 / steps
    state, spin, turn = np.array([x0, 0.0]), 0.0, 0.0
    for tau in (torque, -torque):
        f = lambda s: np.array([s[1], omega**2 * s[0] - tau / (mass * z)])  # noqa: E731
        for _ in range(steps):
            k1 = f(state)
            k2 = f(state + h / 2 * k1)
            k3 = f(state + h / 2 * k2)
            k4 = f(state + h * k3)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            turn += h * spin + h * h / 2 * tau / inertia
            spin += h * tau / inertia
    return state[0] + state[1] / omega, turn, spin


def test_the_reach_is_where_the_pendulum_is_just_captured():
    """From rest 1 mm inside the reach the capture point ends behind the pivot (the COM comes back),
    1 mm beyond it ahead (it falls); the flywheel ends at rest, turned by its angle."""
    args = (150.0, 8.0, 1.0, 75.0, 1.03)
    reach = capture.flywheel_reach(*args)
    inside, turn, spin = _capture_point_after_flywheel(reach - 1e-3, *args)
    beyond, _, _ = _capture_point_after_flywheel(reach + 1e-3, *args)
    assert inside < 0 < beyond
    assert turn == pytest.approx(1.0, rel=1e-6) and spin == pytest.approx(0.0, abs=1e-9)
    exact, _, _ = _capture_point_after_flywheel(reach, *args)
    assert abs(exact) < 1e-6


def test_biped_bound_from_its_own_parameters():
    """The trunk alone turned 0.5 rad reaches about 1.5 cm past the sides and heel; trunk and swing
    leg 3.3-5.9 cm at 0.5-1 rad, sideways no more than at the stance hip's 0.7 rad of adduction. Ahead
    of the toe the ankle's 150 N m hold the COM 0.204 m out, 1.6 cm short of the toe, so the bound
    there is the heel's less that."""
    p = BipedParams()
    trunk = capture.bound(p, capture.TRUNK, 0.5)
    assert 0.014 < trunk.heel < 0.017 and 0.014 < trunk.stance < 0.017
    for angle in (0.5, 1.0):
        both = capture.bound(p, capture.TRUNK_AND_SWING_LEG, angle)
        assert all(0.03 < v < 0.06 for v in (both.heel, both.stance, both.swing))
        short = p.toe - 150.0 / (p.mass * capture.GRAVITY)
        assert both.toe == pytest.approx(both.heel - short, abs=1e-9)
        assert both.stance == pytest.approx(both.swing)
    assert capture.bound(p, angle=1.0).heel > capture.bound(p, angle=0.5).heel > trunk.heel
    assert capture.bound(p, angle=1.0).stance == pytest.approx(capture.bound(p, angle=0.7).stance)
