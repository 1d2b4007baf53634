"""`slidebal validate`'s checks: the JAX QP and kinematics agree with the C/Clarabel reference."""

import pytest

from slidebal import validate


def test_qp_check_passes():
    check = validate.check_qp(steps=(10,))
    assert check.passed, check


def test_kinematics_check_passes():
    check = validate.check_kinematics(n_states=3)
    assert check.passed, check


@pytest.mark.mjx
def test_episode_check_passes():
    """One 0.05 s episode on both backends (MJX compiles for a minute or more on a CPU)."""
    check = validate.check_episode(0.05)
    assert check.passed, check
