"""`slidebal compare` on fake-plant runs: its areas and reaches are the report's, over the
held-out points only, inside their bootstrap intervals, per model error where one varies."""

import pandas as pd
import pytest

from slidebal import compare, engine, report, tune
from slidebal.cli import main
from slidebal.errors import InputError

GRID = {"dx": {"start": -0.1, "stop": 0.3, "num": 9}, "dy": {"start": -0.1, "stop": 0.1, "num": 5}}
SWEEP = {"name": "robust", "plant": "fake", "backend": "cpu", "batch_size": 256,
         "settings": {"duration": 3.0, "sim_dt": 0.005},
         "grid": GRID | {"controller": "sliding", "mass_error": [0.6, 1.0, 1.4], "sliding": 0.5}}
TUNE = {"name": "tuned", "plant": "fake", "backend": "cpu", "controller": "static", "generations": 1, "population": 2,
        "settings": {"duration": 3.0, "sim_dt": 0.005},
        "train": {"points": [[0.0, 0.0], [0.05, 0.05], [0.33, 0.0]]}, "held_out": GRID}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    engine.run_sweep(SWEEP, out=str(base / "robust"), progress_bar=False)
    tune.tune(tune.plan(TUNE, {"out": str(base / "tuned")}), progress_lines=False)
    return base


def _row(table, run, error="all"):
    return table[table["run"].str.endswith(f"({run})") & (table["model_error"] == error)].iloc[0]


def test_areas_and_reach_are_the_reports_with_intervals_around_them(runs, tmp_path):
    compare.compare([runs / "tuned", runs / "robust"], tmp_path)
    table = pd.read_csv(tmp_path / "comparison.csv")
    tuned = pd.read_csv(runs / "tuned" / "best" / "cells.csv")
    held = tuned[~((tuned["dx"].round(12) == 0.0) & (tuned["dy"].round(12) == 0.0))
                 & ~((tuned["dx"].round(12) == 0.05) & (tuned["dy"].round(12) == 0.05))]
    assert len(held) == 45 - 2 and _row(table, "tuned")["points"] == 43  # (0, 0) and (0.05, 0.05) trained on
    robust = pd.read_csv(runs / "robust" / "cells.csv")
    for run, cells in (("tuned", held), ("robust", robust)):
        row = _row(table, run)
        cell = 0.05 * 0.05  # [m^2] a point's cell of the grid
        assert row["area"] == pytest.approx(cells.groupby(["dx", "dy"])["success"].mean().sum() * cell)
        if run == "robust":
            assert row["area"] == pytest.approx(report.basin_areas(cells)["sliding"])
        reach = report.reach_past_edges(cells).popitem()[1]
        for edge, value in zip(compare.EDGES, reach):
            assert row[f"reach_{edge}"] == pytest.approx(value, nan_ok=True)
        for name in ["area"] + [f"reach_{e}" for e in compare.EDGES]:
            if pd.notna(row[name]):  # a low end is NaN where over 2.5 % of the resamples recover no point
                assert not row[f"{name}_low"] > row[name] + 1e-12 and row[name] <= row[f"{name}_high"] + 1e-12
    for error in (0.6, 1.0, 1.4):
        row = _row(table, "robust", f"mass_error {error:g}")
        assert row["area"] == pytest.approx(report.basin_areas(robust[robust["mass_error"] == error])["sliding"])
    assert (tmp_path / "robustness.png").exists() and (tmp_path / "compare.html").exists()


def test_a_run_of_two_controllers_is_refused(runs, tmp_path, capsys):
    engine.run_sweep(SWEEP | {"grid": GRID | {"controller": ["sliding", "static"]}}, out=str(tmp_path / "two"),
                     progress_bar=False, report=False)
    assert main(["compare", str(tmp_path / "two"), "--out", str(tmp_path / "cmp")]) == 2
    assert "holds cells of the controllers ['sliding', 'static']; give a run of one controller" in capsys.readouterr().err
    assert not (tmp_path / "cmp").exists()
    with pytest.raises(InputError, match="no such folder"):
        compare.compare([tmp_path / "nothing"], tmp_path / "cmp")
