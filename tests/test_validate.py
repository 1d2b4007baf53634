"""`slidebal validate`'s checks: the JAX QP and kinematics agree with the C/Clarabel reference."""

import subprocess
import sys

import pytest

from slidebal import validate


def test_qp_check_passes():
    check = validate.check_qp("float64", steps=(10,))
    assert check.passed, check


def test_float32_qp_check_passes_where_the_weights_suit_float32():
    """float32 solves the QP with slidebal 0.1's weights to Clarabel's objective; with the shipped
    weights it stops at MAX_ITER, and the check says so (a FAIL, not a number)."""
    check = validate.check_qp("float32", steps=(10,), cell_values=validate.QP_CELL | validate.FLOAT32_WEIGHTS)
    assert check.passed, check
    shipped = validate.check_qp("float32", steps=(10,))
    assert not shipped.passed and "MAX_ITER" in shipped.detail, shipped


def test_kinematics_check_passes():
    check = validate.check_kinematics(n_states=3)
    assert check.passed, check


@pytest.mark.mjx
def test_episode_check_passes():
    """The paper's six episodes, 0.05 s, on both backends (MJX compiles for minutes on a CPU), in a fresh
    interpreter: at the end of the whole suite's process (hundreds of programs compiled before) the
    compile of this program crashed the process (SIGSEGV/SIGABRT, 2026-12-12); alone it passes."""
    code = "from slidebal import validate; c = validate.check_episode(0.05); print(c); raise SystemExit(0 if c.passed else 1)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]


def test_the_verdict_is_no_plain_pass_when_checks_were_skipped():
    passed, failed = (validate.Check("qp", 0.0, 1.0, "-", ok, "") for ok in (True, False))
    assert validate.verdict([passed], []) == "PASS"
    assert validate.verdict([passed], ["episode"]) == "PASS of the 1 checks run; not run: episode"
    assert validate.verdict([passed, failed], ["episode"]) == "FAIL"
