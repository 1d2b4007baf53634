"""The cpu backend's worker processes end with the sweep that spawned them, however it ends."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
CONFIG = """
plant = "biped"
backend = "cpu"
[settings]
duration = 3.0
[grid]
dx = [0.0, 0.02]
controller = ["sliding"]
"""


def _children(parent: int) -> list[int]:
    """Live (not zombie) processes whose parent is `parent`, from /proc."""
    found = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == parent and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _runs_episodes(pid: int) -> bool:
    """Whether process `pid` has loaded MuJoCo: a worker does once its first episode arrives, after
    the pool's initializer ran."""
    try:
        return "mujoco" in pathlib.Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _wait(condition, seconds: float, what: str):
    deadline = time.monotonic() + seconds
    while not (found := condition()):
        assert time.monotonic() < deadline, what
        time.sleep(0.1)
    return found


@pytest.mark.skipif(not pathlib.Path("/proc/self/maps").exists(), reason="reads /proc (Linux)")
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_workers_end_when_the_sweep_is_killed(tmp_path, how):
    config = tmp_path / "two.toml"
    config.write_text(CONFIG)
    code = ("import sys; from slidebal.sim import rollout_cpu; rollout_cpu.worker_count = lambda: 2; "  # a pool on any machine
            f"from slidebal.cli import main; sys.exit(main(['sweep', {str(config)!r}, '--out', {str(tmp_path / 'out')!r}]))")
    sweep = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=os.environ | {"PYTHONPATH": str(REPO)},
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def started() -> list[int]:
        children = _children(sweep.pid)
        return children if sum(map(_runs_episodes, children)) >= 2 else []

    workers = []
    try:
        workers = _wait(started, 300, "the sweep's two workers never started episodes")
        os.kill(sweep.pid, how)
        sweep.wait(30)
        _wait(lambda: not any(map(_alive, workers)), 10, f"workers {[p for p in workers if _alive(p)]} outlived the sweep")
    finally:
        sweep.kill()
        for pid in filter(_alive, workers):
            os.kill(pid, signal.SIGKILL)
