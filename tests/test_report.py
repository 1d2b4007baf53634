import shutil

import numpy as np
import pandas as pd
import pytest

from slidebal import report
from slidebal.errors import InputError
from slidebal.engine import run_sweep


def test_report_is_rebuilt_from_the_cells_file_alone(fake_sweep, tmp_path):
    run_sweep(fake_sweep, out=str(tmp_path / "out"), progress_bar=False, report=False)
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(tmp_path / "out" / "cells.csv", alone)
    page = report.build_report(alone).read_text()
    for figure in ("basin.png", "settle_time.png"):
        assert (alone / figure).stat().st_size > 1000
        assert f'src="{figure}"' in page
    assert "basin area ratio sliding/static" in page and "success rate" in page


def test_model_error_curves_when_mass_error_varies(tmp_path):
    table = {
        "plant": "fake",
        "settings": {"duration": 1.0},
        "grid": {"dx": 0.1, "controller": "sliding", "mass_error": [0.8, 1.0, 1.5, 2.0], "sliding": [0, 1]},
    }
    run_sweep(table, out=str(tmp_path / "out"), progress_bar=False)
    assert (tmp_path / "out" / "success_vs_mass_error.png").exists()
    assert not (tmp_path / "out" / "basin.png").exists()
    assert "success_vs_mass_error.png" in (tmp_path / "out" / "report.html").read_text()


def test_cases_get_a_row_each(tmp_path):
    table = {
        "plant": "fake",
        "settings": {"duration": 1.0},
        "grid": {"controller": ["sliding", "static"]},
        "case": [{"name": "lateral", "dy": 0.07}, {"name": "forward", "dx": 0.25}],
    }
    run_sweep(table, out=str(tmp_path / "out"), progress_bar=False)
    cells, _ = report.read(tmp_path / "out")
    assert len(report.summary(cells, None, {})) == 4


def test_basin_area_is_success_times_cell_area():
    cells = pd.DataFrame(
        {
            "controller": ["a"] * 6,
            "dx": [0.0, 0.1, 0.2] * 2,
            "dy": [0.0] * 3 + [0.1] * 3,
            "success": [True, True, False, True, False, False],
        }
    )
    assert report.basin_areas(cells)["a"] == pytest.approx(3 * 0.1 * 0.1)


def test_reach_past_each_edge_and_its_share_of_the_capture_bound():
    """A panel's farthest success past each edge, read against the sole; the report's note gives it
    as a share of slidebal.capture's bound (0 % where it stops inside the edge)."""
    x_min, x_max, y_min, y_max = report.support_polygon()
    dx, dy = [x_max + 0.02, x_min - 0.01, 0.05, 0.05, 0.3], [0.0, 0.0, y_max + 0.03, y_min + 0.01, 0.0]
    cells = pd.DataFrame({"controller": ["a"] * 5, "dx": dx, "dy": dy, "success": [True, True, True, True, False]})
    reach = report.reach_past_edges(cells)["a"]
    assert reach == pytest.approx((0.02, 0.01, 0.03, -0.01))
    bound = report.capture_bound()
    note = report._reach_note("a", reach, bound)
    assert f"{0.02 / bound.toe:.0%}" in note and note.endswith("/0%")
    assert "+2.0/+1.0/+3.0/-1.0 cm" in note


def test_support_polygon_surrounds_the_ankle():
    x_min, x_max, y_min, y_max = report.support_polygon()
    assert x_min < 0 < x_max and y_min < 0 < y_max


def test_a_folder_without_cells_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="has no cells.parquet or cells.csv"):
        report.build_report(tmp_path)


def test_sampled_settings_get_a_figure_and_a_ranking(tmp_path):
    table = {
        "plant": "fake",
        "settings": {"duration": 1.0},
        "grid": {"controller": "static", "dx": [0.0, 0.3]},
        "sample": {"count": 12, "static_com_kp": {"low": 1.0, "high": 3000.0, "log": True}},
    }
    run_sweep(table, out=str(tmp_path / "out"), progress_bar=False)
    page = (tmp_path / "out" / "report.html").read_text()
    assert (tmp_path / "out" / "samples.png").stat().st_size > 1000 and 'src="samples.png"' in page
    assert "Most successful sampled settings" in page
    assert not (tmp_path / "out" / "success_vs_static_com_kp.png").exists()  # 12 values: a scatter, no curve
    cells, _ = report.read(tmp_path / "out")
    ranking = report.sample_table(cells, ["static_com_kp"])
    assert len(ranking) == 12 and ranking["cells"].eq(2).all()
    assert ranking["successes"].is_monotonic_decreasing
    assert ranking["successes"].to_dict() == cells.groupby("sample")["success"].sum().to_dict()


def test_sampled_settings_say_in_which_cases_they_succeeded(tmp_path):
    """With [[case]]s, each setting's row names the cases where it succeeded, in config order."""
    cells = pd.DataFrame({
        "sample": [0, 0, 1, 1, 2, 2], "case": ["lateral", "forward"] * 3, "com_kp": [10.0] * 2 + [20.0] * 2 + [30.0] * 2,
        "success": [True, True, False, True, False, False],
    })
    ranking = report.sample_table(cells, ["com_kp"])
    assert ranking[report.SUCCEEDED].to_dict() == {0: "lateral+forward", 1: "forward", 2: "none"}
    figure = report._samples_figure(ranking, {"com_kp": False}, {})
    assert sorted(t.get_text() for t in figure.legends[0].get_texts()) == ["forward (1)", "lateral+forward (1)", "none (1)"]


def test_a_parameter_that_only_followed_another_is_not_varied():
    cells = pd.DataFrame({"cell_id": list("abcd"), "com_kp": [10.0, 20.0, 10.0, 20.0],
                          "com_kp_y": [10.0, 20.0, 40.0, 40.0], "success": [True] * 4})
    resolved = {"parameters": [{"name": "com_kp"}, {"name": "com_kp_y", "follows": "com_kp"}]}
    assert report.varied(cells.iloc[:2], resolved) == ["com_kp"]  # com_kp_y equal to com_kp: it followed
    assert report.varied(cells, resolved) == ["com_kp", "com_kp_y"]  # set on its own in two cells


def test_a_damaged_cells_parquet_falls_back_to_cells_csv(fake_sweep, tmp_path):
    out = tmp_path / "out"
    run_sweep(fake_sweep, out=str(out), progress_bar=False, report=False)
    (out / "cells.parquet").write_bytes(b"PAR1 cut short")
    cells, _ = report.read(out)
    pd.testing.assert_frame_equal(cells, pd.read_csv(out / "cells.csv"))


def test_the_map_takes_dx_dy_where_both_vary_else_two_other_axes_with_three_values():
    grid = pd.MultiIndex.from_product([[0.0, 0.1, 0.2], [-0.2, 0.0, 0.2], [0.8, 1.0, 1.2], [0, 1]],
                                      names=["dx", "vx", "mass_error", "sliding"]).to_frame(index=False)
    cells = grid.assign(controller="sliding", dy=0.0)
    assert report.map_axes(cells, ["dx", "vx", "mass_error", "sliding", "controller"]) == ("dx", "vx")
    assert report.map_axes(cells.assign(dy=cells["vx"]), ["dx", "dy", "vx"]) == ("dx", "dy")
    assert report.map_axes(cells, ["mass_error", "sliding"]) is None  # sliding: 2 values, no axis


def test_a_dx_vx_report_maps_the_basin_with_the_capture_point_lines(tmp_path):
    """A position-velocity basin: its map and area in the axes' units; no reach past the sole's
    edges (a dx x dy note); the caption names the capture-point lines."""
    dx, vx = (a.ravel() for a in np.meshgrid([0.0, 0.1, 0.2], [-0.4, 0.0, 0.4]))
    success = dx + vx / report._omega() < 0.2  # [m] capture point behind the toe
    cells = pd.DataFrame({"cell_id": [f"c{i}" for i in range(9)], "controller": "sliding", "dx": dx, "vx": vx,
                          "success": success, "fell": ~success, "fall_time": np.nan, "settle_time": 1.0,
                          "min_fri_margin": 0.01})
    cells.to_csv(tmp_path / "cells.csv", index=False)
    page = report.build_report(tmp_path).read_text()
    assert (tmp_path / "basin.png").stat().st_size > 1000 and "farthest recovery" not in page
    assert report.basin_areas(cells, ("dx", "vx"))["sliding"] == pytest.approx(success.sum() * 0.1 * 0.4)
    spec = report._map_specs(cells, ("dx", "vx"), "")["basin.png"]
    ax = report._map_figure(spec, {}).axes[0]
    x_min, x_max, _, _ = report.support_polygon()
    bound = report.capture_bound()
    edges = {line.get_linestyle(): [] for line in ax.lines}
    for line in ax.lines:  # each a line vx = -omega (dx - edge): read its edge where vx = 0
        (x0, x1), (v0, v1) = line.get_data()
        edges[line.get_linestyle()].append(x0 - v0 * (x1 - x0) / (v1 - v0))
        assert (v1 - v0) / (x1 - x0) == pytest.approx(-report._omega())
    assert sorted(edges["--"]) == pytest.approx([x_min, x_max])
    assert sorted(edges[":"]) == pytest.approx([x_min - bound.heel, x_max + bound.toe])
    (_, _, _, limits), = spec.panels()  # what both the PNG and the interactive map draw
    assert [np.ravel(line.get_data()).tolist() for line in ax.lines] == [[s.x0, s.x1, s.y0, s.y1] for s in limits]
    assert page.count('"type":"line"') == 2 * len(limits)  # on the interactive basin and settle-time maps
    assert "sliding, dx 0.1, vx 0.4: success rate" in page  # a pixel's hover names its axes
