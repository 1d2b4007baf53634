import sys

import pandas as pd
import pytest

from slidebal.errors import InputError
from slidebal.engine import run_sweep


def test_ray_missing_says_how_to_install(fake_sweep, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(InputError, match=r"pip install 'slidebal\[ray\]'"):
        run_sweep(fake_sweep, out=str(tmp_path / "out"), ray_address="local", progress_bar=False, report=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.filterwarnings("ignore:os.fork")  # Ray starts its processes (fork + exec) after JAX has threads
def test_ray_runs_give_the_same_rows(fake_sweep, tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed: pip install 'slidebal[ray]' to test the Ray backend")
    local = run_sweep(fake_sweep, out=str(tmp_path / "local"), progress_bar=False, report=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_sweep(fake_sweep, out=str(tmp_path / "ray"), ray_address="local", progress_bar=False, report=False)
    finally:
        ray.shutdown()
    pd.testing.assert_frame_equal(remote, local)
    assert remote.attrs["timing"]["compile_s"] is None  # batches ran in parallel
