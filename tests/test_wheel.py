"""The wheel carries what slidebal reads at run time: built with `python -m build` (the sdist, then
the wheel from it) from a copy of the checkout, installed into a fresh virtual environment, and
run from an empty folder.

The environment sees the system's site-packages, so that the dependencies (JAX, MuJoCo, ...) need
no download; slidebal itself comes from the wheel alone: the test checks that the environment's
python imports it from the environment, and slidebal reads its MJCF and configs next to the module
it imports (slidebal/shipped.py), so a wheel without them fails the commands below.
"""

import os
import pathlib
import shutil
import subprocess
import sys

import pandas as pd
import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
SKIP = shutil.ignore_patterns(".git", "results", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache")


def _run(command: list, cwd: pathlib.Path, env: dict) -> str:
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(map(str, command))}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow
def test_the_wheel_installs_and_runs_from_an_empty_folder(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    source = tmp_path / "source"
    shutil.copytree(REPO, source, symlinks=True, ignore=SKIP)
    _run([sys.executable, "-m", "build", "--outdir", tmp_path / "dist", source], tmp_path, env)
    (wheel,) = (tmp_path / "dist").glob("slidebal-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", venv], tmp_path, env)
    _run([venv / "bin" / "python", "-m", "pip", "install", "-q", wheel], tmp_path, env)
    empty = tmp_path / "empty"
    empty.mkdir()
    imported = _run([venv / "bin" / "python", "-c", "import slidebal; print(slidebal.__file__)"], empty, env)
    assert pathlib.Path(imported.strip()).is_relative_to(venv), f"slidebal came from {imported}, not the wheel"
    slidebal = venv / "bin" / "slidebal"

    assert "quick" in _run([slidebal, "configs"], empty, env)
    _run([slidebal, "run", "--case", "all", "--backend", "cpu", "--duration", "0.5"], empty, env)
    for case in ("lateral", "forward", "combined"):
        assert len(pd.read_csv(empty / "results" / "run-paper" / case / "summary.csv")) == 2  # both controllers
    _run([slidebal, "sweep", "quick", "--set", "settings.duration=0.5"], empty, env)
    assert len(pd.read_csv(empty / "results" / "quick" / "cells.csv")) == 18
