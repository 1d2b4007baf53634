"""`slidebal run` on the cpu backend: files written, bad input refused before anything is written."""

import numpy as np
import pandas as pd
import pytest

from slidebal import cli, figures, runcase
from slidebal.figures import AXES
from slidebal.sim.episode import METRICS

CONTROLLERS = ("sliding", "static")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """One short run of both controllers (0.2 s); returns (exit code, out folder)."""
    out = tmp_path_factory.mktemp("run") / "case"
    code = cli.main(["run", "--dx", "0.0", "--dy", "0.02", "--controller", *CONTROLLERS,
                     "--backend", "cpu", "--duration", "0.2", "--out", str(out)])
    return code, out


@pytest.mark.slow  # a cpu run of both controllers, figures drawn: 40 s of CPU
def test_run_writes_summary_traces_and_figures(run_folder):
    code, out = run_folder
    assert code == 0
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.controller) == list(CONTROLLERS)
    assert {"controller", *METRICS, "dx", "dy", "backend"} <= set(summary.columns)
    assert (summary.backend == "cpu").all() and (summary.dy == 0.02).all()
    for controller in CONTROLLERS:
        trace = pd.read_csv(out / f"trace_{controller}.csv")
        assert {"t", "com_x", "com_y", "cop_x", "fri_y", "yddot_des_com_x", "ycont_com_y", "slack_com_x",
                "y_body_roll", "y_body_pitch", "tau_stance_knee", "qpos_root_z"} <= set(trace.columns)
        assert len(trace) == 50 and trace.t.iloc[-1] == pytest.approx(0.2)  # a sample every 2 steps of 2 ms
        for panel in ("com_fri", "com_acceleration", "body_angles"):
            assert (out / f"{controller}_{panel}.png").stat().st_size > 0
    assert (out / "forward_com.png").stat().st_size > 0
    readme = (out / "README.md").read_text()
    assert all(f"{c}_film.png" in readme for c in CONTROLLERS) or "film strip not rendered" in readme


@pytest.mark.slow  # cpu episodes of several cases: 37-75 s of CPU
def test_all_paper_cases_run_in_one_command_a_folder_each(tmp_path):
    out = tmp_path / "paper"
    assert cli.main(["run", "--case", "all", "--backend", "cpu", "--duration", "0.05", "--out", str(out)]) == 0
    for case in runcase.paper_cases():
        summary = pd.read_csv(out / case / "summary.csv")
        assert list(summary.controller) == list(CONTROLLERS)
        assert set(zip(summary.dx, summary.dy)) == {runcase.paper_cases()[case]}
        assert (out / case / "sliding_com_acceleration.png").stat().st_size > 0
    index = (out / "README.md").read_text()
    for figure in ("Fig. 2: A lateral/sliding_film.png", "Fig. 3:", "D (pitch) forward/sliding_body_angles.png",
                   "Fig. 4:", "B-C combined/sliding_com_fri.png", "Fig. 5: combined/forward_com.png"):
        assert figure in index
    assert (out / "combined" / "forward_com.png").stat().st_size > 0
    assert not (out / "summary.csv").exists()
    # a run into its own earlier output replaces it whole: none of the paper run's files stays beside it
    assert cli.main(["run", "--dx", "0.0", "--dy", "0.02", "--controller", "static", "--backend", "cpu",
                     "--duration", "0.05", "--out", str(out)]) == 0
    assert not any((out / case).exists() for case in runcase.paper_cases())
    assert (out / "trace_static.csv").exists() and not (out / "trace_sliding.csv").exists()
    assert not list(out.parent.glob(".tmp-*")), "the staging folder was left behind"


def test_a_list_of_cases_with_an_unknown_one_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["run", "--case", "lateral", "sideways", "--backend", "cpu", "--out", str(out)]) == 2
    assert "sideways" in capsys.readouterr().err and not out.exists()


def test_panels_stop_shortly_after_a_fall():
    table = pd.DataFrame({"t": np.arange(1, 751) * 0.004})
    assert runcase.until_fall(table, 0.062).t.max() == pytest.approx(0.26)
    assert len(runcase.until_fall(table, np.nan)) == 750


def test_unknown_parameter_is_refused_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["run", "--dx", "0", "--dy", "0", "--backend", "cpu", "--set", "nokey=1", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "'nokey'" in error and "com_kp" in error
    assert not out.exists()


def test_episode_length_through_set_points_to_duration(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["run", "--case", "lateral", "--backend", "cpu", "--set", "settings.duration=0.2", "--out", str(out)]) == 2
    assert "--duration" in capsys.readouterr().err
    assert not out.exists()


def test_out_of_range_parameter_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["run", "--dx", "0", "--dy", "0", "--backend", "cpu", "--set", "com_kp=-1", "--out", str(out)]) == 2
    assert "com_kp must be a number in" in capsys.readouterr().err
    assert not out.exists()


def test_unknown_case_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["run", "--case", "sideways", "--backend", "cpu", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "sideways" in error and "lateral" in error
    assert not out.exists()


@pytest.mark.parametrize("axis, edge", [("x", 1), ("y", 2)])
def test_pendulum_range_edge_is_the_inverted_pendulum_on_that_edge(axis, edge):
    """A point mass at constant height with its centre of pressure held on one polygon edge moves
    as com(t) = p + (com0 - p) cosh(w t), w^2 = g / z: its acceleration is that edge's bound."""
    polygon, z, com0 = (-0.03, 0.2, -0.02, 0.02), 0.95, (0.23, 0.05)[AXES.index(axis)]
    t = np.linspace(0.0, 0.3, 301)
    p, w = polygon[edge], np.sqrt(figures.GRAVITY / z)
    com = p + (com0 - p) * np.cosh(w * t)
    trace = pd.DataFrame({"t": t, "com_z": z, f"com_{axis}": com})
    low, high = figures.pendulum_range(trace, polygon, axis)
    bound = (low, high)[1 - edge % 2]  # the upper edge (x_max, y_max) gives the lowest acceleration
    np.testing.assert_allclose(bound, w**2 * (com0 - p) * np.cosh(w * t), rtol=1e-12)
    assert np.all(low < high)


def _config(tmp_path, text):
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.slow  # cpu episodes of several cases: 37-75 s of CPU
def test_a_config_gives_the_cases_and_fixed_parameters_and_set_wins(tmp_path, capsys):
    """--config: its [[case]]s are what --case names, its one-value [grid] axes and a case's own
    parameters are fixed in every episode, its [settings] apply; --set and --duration win."""
    path = _config(tmp_path, """
[settings]
duration = 0.05
sim_dt = 0.001
[grid]
controller = ["sliding", "static"]
com_kp = 12.5
slack_weight_com = [2e5]
[[case]]
name = "near"
dx = 0.01
dy = 0.02
mass_error = 1.1
[[case]]
name = "far"
dx = 0.05
dy = 0.0
""")
    out = tmp_path / "out"
    assert cli.main(["run", "--case", "all", "--config", path, "--backend", "cpu", "--controller", "sliding",
                     "--set", "com_kp=14", "--out", str(out)]) == 0
    for name, (dx, dy) in {"near": (0.01, 0.02), "far": (0.05, 0.0)}.items():
        summary = pd.read_csv(out / name / "summary.csv")
        assert list(summary.controller) == ["sliding"] and (summary.dx.iloc[0], summary.dy.iloc[0]) == (dx, dy)
        assert summary.duration.iloc[0] == pytest.approx(0.05)
        readme = (out / name / "README.md").read_text()
        assert "plant step 0.001 s" in readme and "'com_kp': 14.0" in readme and "'slack_weight_com': 200000.0" in readme
        assert ("'mass_error': 1.1" in readme) == (name == "near")
        assert len(pd.read_csv(out / name / "trace_sliding.csv")) == 25  # 50 steps of 1 ms, a sample every 2


@pytest.mark.parametrize("text, key", [
    ("[grid]\ncom_kp = [10.0, 20.0]\n[[case]]\nname = 'a'\ndx = 0.0\n", "grid.com_kp"),
    ("[sample]\ncount = 2\ncom_kp = {low = 10.0, high = 20.0}\n[[case]]\nname = 'a'\ndx = 0.0\n", "sample"),
    ("[grid]\ncom_kp = -1.0\n[[case]]\nname = 'a'\ndx = 0.0\n", "grid.com_kp"),
])
def test_a_config_run_cannot_take_is_refused_with_its_key(tmp_path, capsys, text, key):
    out = tmp_path / "never"
    assert cli.main(["run", "--case", "a", "--config", _config(tmp_path, text), "--backend", "cpu", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert key in error and "cfg.toml" in error and not out.exists()


def test_a_case_the_config_lacks_is_refused_naming_the_config(tmp_path, capsys):
    path = _config(tmp_path, "[[case]]\nname = 'a'\ndx = 0.0\n")
    assert cli.main(["run", "--case", "lateral", "--config", path, "--backend", "cpu", "--out", str(tmp_path / "x")]) == 2
    error = capsys.readouterr().err
    assert "lateral" in error and "cfg.toml" in error and "use one of a" in error
