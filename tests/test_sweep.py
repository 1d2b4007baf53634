import json
import math
import pathlib

import pandas as pd
import pytest

import slidebal
import slidebal.engine as sweep
from slidebal import fake, progress, store
from slidebal.errors import InputError

CELLS, BATCH = 30, 8  # the fake_sweep fixture's size
BASIN = pathlib.Path(__file__).resolve().parent.parent / "sweeps" / "basin.toml"


class Killed(Exception):
    """Stands for the process dying at that point."""


def run(config, out, **overrides) -> pd.DataFrame:
    return sweep.run_sweep(config, out=str(out), progress_bar=False, report=False, **overrides)


@pytest.fixture
def reference(fake_sweep, tmp_path) -> pd.DataFrame:
    return run(fake_sweep, tmp_path / "reference")


def stored_ids(folder) -> list[str]:
    return [i for p in store.ResultStore(folder).part_files() for i in pd.read_parquet(p)["cell_id"]]


def test_rows_have_the_promised_columns(fake_sweep, tmp_path):
    cells = sweep.run_sweep(fake_sweep, out=str(tmp_path / "out"), progress_bar=False)
    core = ["cell_id", "controller", "dx", "dy", "success", "fell", "fall_time", "settle_time", "min_fri_margin"]
    assert set(core + [p.name for p in fake.PARAMETERS] + list(fake.METRICS) + ["backend"]) == set(cells.columns)
    assert len(cells) == CELLS and cells["cell_id"].is_unique
    assert set(cells["controller"]) == {"sliding", "static"} and set(cells["backend"]) == {"cpu"}
    assert cells["success"].any() and not cells["success"].all()
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "out" / "cells.parquet"), cells)
    assert len(pd.read_csv(tmp_path / "out" / "cells.csv")) == CELLS
    resolved = json.loads((tmp_path / "out" / "config.resolved.json").read_text())
    assert {"config", "versions", "devices", "git_commit", "command", "timing"} <= set(resolved)
    assert {"slidebal", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "qpsolvers", "clarabel"} <= set(resolved["versions"])
    assert resolved["timing"]["cells"] == CELLS
    assert (tmp_path / "out" / "report.html").exists()


def test_the_package_function_runs_sweeps_from_mappings(tmp_path):
    table = {"plant": "fake", "settings": {"duration": 1.0}, "grid": {"dx": [0.0, 0.1], "controller": ["static"]}}
    first = slidebal.sweep(table, out=str(tmp_path / "a"), report=False, progress_bar=False)
    again = slidebal.sweep(table, out=str(tmp_path / "b"), report=False, progress_bar=False)  # after slidebal.engine is imported
    pd.testing.assert_frame_equal(first, again)
    assert list(first["dx"]) == [0.0, 0.1]


def _fail_on_call(monkeypatch, owner, name, call: int, before: bool = True):
    """Make owner.name raise Killed on its `call`-th call (before or after doing its work)."""
    original = getattr(owner, name)
    count = {"n": 0}

    def wrapped(*args, **kwargs):
        count["n"] += 1
        if count["n"] == call and before:
            raise Killed(name)
        result = original(*args, **kwargs)
        if count["n"] == call:
            raise Killed(name)
        return result

    monkeypatch.setattr(owner, name, wrapped)


def _temporary_written_then_killed(monkeypatch, filename_start: str, call: int):
    """atomic_write of files named filename_start*: on the call-th, write the temporary file, then die."""
    original = store.atomic_write
    count = {"n": 0}

    def atomic_write(path, write):
        if path.name.startswith(filename_start):
            count["n"] += 1
            if count["n"] == call:
                write(path.with_name(store._TEMPORARY + path.name))
                raise Killed(path.name)
        return original(path, write)

    monkeypatch.setattr(store, "atomic_write", atomic_write)


KILLS = {
    "in the simulator, 3rd batch": lambda m: _fail_on_call(m, fake.FakeSimulator, "run", 3),
    "part file half written": lambda m: _temporary_written_then_killed(m, "part-", 2),
    "part file renamed, not yet counted": lambda m: _fail_on_call(m, store.ResultStore, "write_batch", 2, before=False),
    "last part renamed": lambda m: _fail_on_call(m, store.ResultStore, "write_batch", 4, before=False),
    "resolved config half written": lambda m: _temporary_written_then_killed(m, "config.resolved", 1),
    "cells.parquet written, cells.csv not": lambda m: _temporary_written_then_killed(m, "cells.csv", 1),
    "final resolved config": lambda m: _fail_on_call(m, store.ResultStore, "write_resolved", 2),
    "after consolidation": lambda m: _fail_on_call(m, progress, "remember", 1),
}


@pytest.mark.parametrize("kill", KILLS, ids=list(KILLS))
def test_resume_after_a_kill_gives_the_uninterrupted_rows(fake_sweep, tmp_path, reference, monkeypatch, kill):
    out = tmp_path / "out"
    with monkeypatch.context() as patched:
        KILLS[kill](patched)
        with pytest.raises(Killed):
            run(fake_sweep, out)
    before = len(stored_ids(out))
    calls = {"n": 0}
    original = fake.FakeSimulator.run
    monkeypatch.setattr(fake.FakeSimulator, "run", lambda *a: calls.update(n=calls["n"] + 1) or original(*a))
    resumed = run(fake_sweep, out)
    pd.testing.assert_frame_equal(resumed, reference)
    ids = stored_ids(out)
    assert len(ids) == CELLS == len(set(ids)), "a cell was lost or stored twice"
    assert calls["n"] == math.ceil((CELLS - before) / BATCH), "resume redid stored cells"
    assert not list(out.rglob(store._TEMPORARY + "*"))


@pytest.mark.parametrize("when", ["after_temporary", "after_rename"])
def test_resume_after_sigkill_of_a_real_process(fake_sweep, tmp_path, reference, run_python, when):
    out = tmp_path / "out"
    code = f"""
import os, signal
from slidebal import store
from slidebal.engine import run_sweep
original, count = store.atomic_write, [0]
def atomic_write(path, write):
    if path.name.startswith("part-"):
        count[0] += 1
        if count[0] == 3 and {when!r} == "after_temporary":
            write(path.with_name(store._TEMPORARY + path.name))
            os.kill(os.getpid(), signal.SIGKILL)
    original(path, write)
    if count[0] == 3:
        os.kill(os.getpid(), signal.SIGKILL)
store.atomic_write = atomic_write
run_sweep({str(fake_sweep)!r}, out={str(out)!r}, progress_bar=False)
"""
    killed = run_python(code)
    assert killed.returncode == -9, killed.stderr
    assert len(stored_ids(out)) == (2 if when == "after_temporary" else 3) * BATCH
    pd.testing.assert_frame_equal(run(fake_sweep, out), reference)
    assert sorted(stored_ids(out)) == sorted(reference["cell_id"])


def test_sharding_over_four_devices_gives_the_same_rows(fake_sweep, tmp_path, reference, run_python):
    out = tmp_path / "four"
    code = f"""
from slidebal import devices
from slidebal.engine import execute, plan
assert devices.device_count() == 4, devices.device_count()
planned = plan({str(fake_sweep)!r}, {{"out": {str(out)!r}, "batch_size": 6}})
assert planned.batch_size == 8, planned.batch_size
execute(planned, progress_bar=False, report=False)
"""
    result = run_python(code, env={"XLA_FLAGS": "--xla_force_host_platform_device_count=4"})
    assert result.returncode == 0, result.stderr
    assert len(json.loads((out / "config.resolved.json").read_text())["devices"]) == 4
    pd.testing.assert_frame_equal(pd.read_parquet(out / "cells.parquet"), reference)


def test_a_grown_grid_reuses_the_stored_cells(fake_sweep, tmp_path, reference):
    out = tmp_path / "out"
    run(fake_sweep, out, **{"grid.controller": ["static"]})
    assert sweep.plan(fake_sweep, {"out": str(out)}).todo["controller"].eq("sliding").all()
    pd.testing.assert_frame_equal(run(fake_sweep, out), reference)


@pytest.mark.parametrize("change", [{"settings.duration": 2.0}, {"backend": "jax"}, {"settings.dtype": "float32"}],
                         ids=["settings", "backend", "dtype"])
def test_resuming_with_another_origin_is_refused_whatever_files_are_gone(fake_sweep, tmp_path, reference, change):
    """Each part carries the origin of its rows: config.resolved.json gone, a run of other settings
    or another backend still does not take the stored cells for its own; --restart starts over."""
    out = tmp_path / "out"
    run(fake_sweep, out, backend="cpu", **{"grid.controller": ["static"]})
    (out / "config.resolved.json").unlink()
    key = next(iter(change))
    with pytest.raises(InputError, match=f"holds cells of another sweep .part-[0-9a-f]+.parquet: {key}.* was .*, now "
                                         ".*; choose another --out folder, or rerun with --restart"):
        run(fake_sweep, out, **{"backend": "cpu"} | change)
    restarted = sweep.run_sweep(fake_sweep, out=str(out), progress_bar=False, report=False, restart=True,
                                **{"backend": "cpu"} | change)
    assert len(restarted) == CELLS == len(stored_ids(out))
    assert set(restarted["backend"]) == {change.get("backend", "cpu")}


def _truncate(part):
    part.write_bytes(part.read_bytes()[:100])


def _garbage(part):
    part.write_bytes(b"not a parquet file")


def _duplicate(part):
    (part.parent / "part-ffffffffffffffff.parquet").write_bytes(part.read_bytes())


@pytest.mark.parametrize("damage", [_truncate, _garbage, _duplicate], ids=["truncated", "garbage", "duplicated"])
def test_a_damaged_part_is_named_and_repair_reruns_just_its_cells(fake_sweep, tmp_path, reference, damage, monkeypatch):
    out = tmp_path / "out"
    run(fake_sweep, out)
    part = store.ResultStore(out).part_files()[1]
    damage(part)
    damaged = store.ResultStore(out).part_files()[-1] if damage is _duplicate else part
    with pytest.raises(InputError, match=f"^{damaged}: damaged, .*; rerun with --repair"):
        run(fake_sweep, out)
    calls = {"n": 0}
    original = fake.FakeSimulator.run
    monkeypatch.setattr(fake.FakeSimulator, "run", lambda *a: calls.update(n=calls["n"] + 1) or original(*a))
    repaired = sweep.run_sweep(fake_sweep, out=str(out), progress_bar=False, report=False, repair=True)
    pd.testing.assert_frame_equal(repaired, reference)
    assert calls["n"] == (0 if damage is _duplicate else 1), "repair ran more than the damaged part's cells"
    assert [p.name for p in (out / "damaged").iterdir()] == [damaged.name]


def test_cells_stored_between_planning_and_running_are_not_run_again(fake_sweep, tmp_path, reference):
    """The stored cells are read again under the folder's lock: a run planned while another one
    stores the same cells (here in other batches) reruns none of them."""
    out = tmp_path / "out"
    planned = sweep.plan(fake_sweep, {"out": str(out)})
    run(fake_sweep, out, batch_size=5)
    calls = {"n": 0}
    original = fake.FakeSimulator.run
    planned.simulator.run = lambda *a: calls.update(n=calls["n"] + 1) or original(planned.simulator, *a)
    cells = sweep.execute(planned, progress_bar=False, report=False)
    assert calls["n"] == 0 and cells.attrs["timing"]["cells"] == 0
    pd.testing.assert_frame_equal(cells, reference)


def test_compile_time_is_the_first_batch_over_later_batches_of_its_choices():
    sliding, static = (("sliding",),), (("static",),)
    stored = [(10.0, sliding), (1.0, static), (3.0, sliding), (1.2, static), (3.4, sliding)]
    timing = sweep._timing(50, stored, sequential=True)
    assert timing["compile_s"] == pytest.approx(10.0 - 3.2) and timing["wall_s"] == pytest.approx(18.6)
    assert sweep._timing(20, [(10.0, sliding), (1.0, static)], sequential=True)["compile_s"] == pytest.approx(9.0)
    assert sweep._timing(10, [(10.0, sliding)], sequential=True)["compile_s"] is None
    assert sweep._timing(30, [(1.0, sliding), (5.0, sliding), (6.0, sliding)], sequential=True)["compile_s"] == 0.0
    assert sweep._timing(30, stored[:3], sequential=False)["compile_s"] is None


@pytest.mark.parametrize("backend", ["cpu", "jax"])
def test_the_cpu_backend_keeps_its_calls_small_and_jax_takes_the_configs_batch(tmp_path, monkeypatch, backend):
    """A GPU-sized batch on the cpu backend is cut to 4 cells per core, so a killed run loses one
    small call; the jax backend takes the config's batch."""
    from slidebal.sim import rollout_cpu

    monkeypatch.setattr(rollout_cpu, "worker_count", lambda: 3)
    planned = sweep.plan(BASIN, {"out": str(tmp_path / "out"), "backend": backend})
    assert planned.batch_size == (12 if backend == "cpu" else 3362)


def test_the_dry_run_counts_the_steps_that_run(fake_sweep, tmp_path):
    """0.5 s at 2 ms a plant step and 200 a control step: one control step of 200 plant steps runs
    (0.4 s), not 250."""
    planned = sweep.plan(fake_sweep, {"out": str(tmp_path / "out"), "settings.sim_dt": 0.002,
                                      "settings.control_every": 200, "settings.duration": 0.5})
    settings = planned.config.simulator_settings()
    assert settings.control_steps == 1 and planned.steps_per_cell == 200
    assert "steps: 200 plant steps per cell (0.5 s: 1 control steps of 200 at 0.002 s)" in sweep.describe(planned)


def test_a_sweep_estimated_over_limits_hours_is_refused(fake_sweep, tmp_path):
    progress.remember(progress.machine_key("fake", "cpu"), cell_steps=1, wall_s=3600.0, compile_s=0.0)  # 1 h a step
    overrides = {"out": str(tmp_path / "out"), "backend": "cpu"}
    with pytest.raises(InputError, match=r"limits.hours: the sweep would take about 15,000.0 h on this machine .*"
                                         r"more than limits.hours = 24; .* --set limits.hours=15000$"):
        sweep.plan(fake_sweep, overrides)  # 30 cells x 500 steps
    assert len(sweep.plan(fake_sweep, overrides | {"limits.hours": 15000.0}).todo) == CELLS
