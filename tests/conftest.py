"""Shared fixtures."""

import gc
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent

# A small fake-plant sweep: 5 x 3 x 2 = 30 cells in 4 batches of 8 (the last padded).
FAKE_SWEEP = """
name = "tiny"
plant = "fake"
batch_size = 8
[settings]
duration = 1.0
[grid]
dx = {start = -0.1, stop = 0.3, step = 0.1}
dy = [-0.06, 0.0, 0.06]
controller = ["sliding", "static"]
"""


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects
def pytest_collection_modifyitems(items):
    """Every test that compiles MJX is in the slow tier (pyproject.toml: addopts deselects it)."""
    for item in items:
        if item.get_closest_marker("mjx"):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    """Measured rates (slidebal.progress) go to a temporary cache, not the user's."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("cache")))


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs after each test module. XLA:CPU maps memory for every
    program it keeps (measured: ~2,700 maps for the Pallas interpreter's QP program, ~700 for
    solve_qp_fixed's), and a process may hold 65,530 (vm.max_map_count): the whole suite in one
    process crashed (SIGSEGV while writing a program to the compilation cache, 2026-12-16) once
    it had compiled enough. Programs a later module needs come back from the persistent cache."""
    yield
    jax.clear_caches()
    gc.collect()


@pytest.fixture
def fake_sweep(tmp_path) -> pathlib.Path:
    """Path of a small fake-plant sweep config (FAKE_SWEEP) in a temporary folder."""
    path = tmp_path / "tiny.toml"
    path.write_text(FAKE_SWEEP)
    return path


@pytest.fixture
def write_config(tmp_path):
    """write_config(text, name='x.toml') -> path of a config file holding `text`."""

    def write(text: str, name: str = "x.toml") -> pathlib.Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.fixture
def run_python():
    """run_python(code, env=...) -> CompletedProcess of `python -c code` run from the repo root."""

    def run(code: str, env: dict | None = None, **kwargs) -> subprocess.CompletedProcess:
        environment = os.environ | {"PYTHONPATH": str(REPO)} | (env or {})
        return subprocess.run(
            [sys.executable, "-c", code], cwd=REPO, env=environment, capture_output=True, text=True, **kwargs
        )

    return run


@pytest.fixture(scope="module")
def x64():
    """Float64 JAX for a whole module (modules opt in with pytestmark = usefixtures("x64"))."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def cmodel():
    """The welded 12-DOF controller model (MuJoCo)."""
    from slidebal import model

    return model.controller_model()


@pytest.fixture(scope="module")
def chain(cmodel, x64):
    """The controller model as JAX arrays, float64."""
    from slidebal import kinematics

    return kinematics.chain_from_model(cmodel, jnp.float64)
