"""The QP benchmark runs end to end on a tiny configuration and writes its records."""

import json

import numpy as np
import pytest

from slidebal.qp import bench
from slidebal.sim import qp_stress

KEYS = {"part", "device", "batch", "dtype", "rate", "compile_s", "wall_s", "iterations", "converged_fraction"}


def test_main_prints_a_table_and_writes_json_lines(tmp_path, capsys):
    out = tmp_path / "qp.jsonl"
    records = bench.measure(["--batches", "3", "--dtypes", "float64", "--repeats", "1",
                          "--reference-count", "2", "--json", str(out)])
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert lines == records and len(records) == 2
    for record in records:
        assert KEYS <= set(record) and record["part"] == "qp" and record["rate"] > 0
        assert record["converged_fraction"] == 1.0
    assert records[0]["batch"] == 3 and records[0]["dtype"] == "float64" and records[0]["solver"] == "jax-ipm"
    assert records[1]["solver"] == "clarabel"
    assert "jax-ipm" in capsys.readouterr().out


def test_a_run_cut_short_keeps_the_records_it_measured(tmp_path, monkeypatch):
    """Each record reaches the JSON file as soon as it is measured: a long GPU run stopped by a
    timeout keeps the batches it finished."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(bench, "bench_clarabel", interrupted)
    out = tmp_path / "qp.jsonl"
    with pytest.raises(KeyboardInterrupt):
        bench.measure(["--batches", "2", "3", "--dtypes", "float64", "--repeats", "1", "--reference-count", "1",
                    "--json", str(out)])
    assert [json.loads(line)["batch"] for line in out.read_text().splitlines()] == [2, 3]


@pytest.mark.slow  # cpu episodes of the three cases and the solver compiled: 15-25 s of CPU
def test_episode_problems_are_the_controllers_own_qps_with_its_options(monkeypatch):
    """--problems episode: the recorded QPs of cpu episodes, repeated in order to fill the batch,
    solved with episode.QP_OPTIONS (elastic, unscaled)."""
    from slidebal.sim import episode

    monkeypatch.setattr(bench, "EPISODE_SECONDS", 0.02)  # 10 control steps per case
    recorded = bench.episode_qps()
    assert len(recorded.q) == 10 * len(bench.EPISODE_CASES) and recorded.P.shape[1:] == (12, 12)
    batch = bench._problems("episode", 65, "float32", 0, recorded)
    assert batch.q.dtype == np.float32 and np.array_equal(batch.q[40], recorded.q[40 % 30].astype(np.float32))
    records = bench.measure(["--problems", "episode", "--batches", "7", "--dtypes", "float64", "--repeats", "1",
                          "--reference-count", "2"])
    assert [r["problems"] for r in records] == ["episode", "episode"]
    assert records[0]["options"] == episode.QP_OPTIONS and records[0]["converged_fraction"] == 1.0


@pytest.mark.slow  # the stress QPs built from short episodes and solved: 42 s of CPU
def test_state_problems_are_distinct_controller_qps_with_every_status_counted(monkeypatch):
    """--problems states (the QP stress of sim/qp_stress.py): as many distinct QPs as the largest
    batch, the controller's at perturbed states of the episodes; each JAX record counts its solves
    per status and the controller's non-finite answers (none)."""
    monkeypatch.setattr(bench, "EPISODE_SECONDS", 0.01)  # 5 control steps per case
    built = []
    state_qps = qp_stress.state_qps
    monkeypatch.setattr(qp_stress, "state_qps", lambda *args: built.append(state_qps(*args)) or built[-1])
    records = bench.measure(["--problems", "states", "--solver", "ipm", "--batches", "4", "9", "--dtypes", "float64",
                             "--repeats", "1", "--reference-count", "3"])
    assert [r["problems"] for r in records] == ["states"] * 3
    for record in records[:2]:
        assert sum(record["statuses"].values()) == record["batch"] and record["nonfinite"] == 0
        assert record["fallbacks"] == record["batch"] - record["statuses"]["SOLVED"]
    assert len(built) == 1 and len(np.unique(built[0].q, axis=0)) == 9


@pytest.mark.parametrize("flag", ["--block", "--warps"])
def test_the_kernel_layout_flags_are_refused_for_other_solvers(flag, capsys):
    with pytest.raises(SystemExit) as exit_:
        bench.measure(["--solver", "fixed", flag, "4"])
    assert exit_.value.code == 2 and "apply to --solver pallas" in capsys.readouterr().err


def test_several_kernel_layouts_are_each_a_record_on_the_same_problems(monkeypatch):
    """--block and --warps with several values: one record per (block, warps), every one solving
    the problems drawn once for its (dtype, batch)."""
    drawn = []
    real_problems, fixed = bench._problems, bench.SOLVERS["fixed"]
    monkeypatch.setattr(bench, "_problems", lambda *a: drawn.append(a) or real_problems(*a))
    # the kernel runs on a GPU only: its iterations, by solve_qp_fixed, stand in for it here
    monkeypatch.setitem(bench.SOLVERS, "pallas", lambda qp, **options: fixed(qp, iterations=options["iterations"]))
    records = bench.measure(["--solver", "pallas", "--block", "32", "128", "--warps", "1", "4", "--iterations", "3",
                          "--batches", "5", "--dtypes", "float64", "--repeats", "1", "--reference-count", "0"])
    layouts = [dict(block=b, warps=w, iterations=3) for b in (32, 128) for w in (1, 4)]
    assert [r["options"] for r in records] == layouts and len(drawn) == 1
