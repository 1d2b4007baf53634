"""`slidebal tune` on the fake plant: it finds the optimum a brute-force grid finds, a killed and
restarted run tells the trials an uninterrupted one tells, best.toml sweeps to the held-out rate
the tuner reported."""

import itertools
import pathlib

import numpy as np
import optuna
import pandas as pd
import pytest

from slidebal import fake, tune
from slidebal.simulator import Settings

# The fake plant's static controller on 7 x 3 training displacements (over the foot and past its
# edges) and a 9 x 5 held-out grid; 3 s episodes.
CONFIG = {
    "name": "fake_tune",
    "plant": "fake",
    "backend": "cpu",
    "controller": "static",
    "generations": 8,
    "population": 12,
    "seed": 0,
    "batch_size": 512,
    "settings": {"duration": 3.0, "sim_dt": 0.005},
    "train": {"dx": {"start": -0.06, "stop": 0.24, "num": 7}, "dy": [-0.06, 0.0, 0.06]},
    "held_out": {"dx": {"start": -0.1, "stop": 0.3, "num": 9}, "dy": {"start": -0.1, "stop": 0.1, "num": 5}},
}


class Killed(Exception):
    """Stands for the process dying at that point."""


def run(out, **overrides) -> pd.DataFrame:
    tune.tune(tune.plan(CONFIG, {"out": str(out)} | overrides), progress_lines=False)
    return pd.read_csv(out / "trials.csv")


@pytest.fixture(scope="module")
def straight_folder(tmp_path_factory):
    """The folder of an uninterrupted run."""
    out = tmp_path_factory.mktemp("straight")
    run(out)
    return out


@pytest.fixture
def straight(straight_folder) -> pd.DataFrame:
    """The trials of an uninterrupted run."""
    return pd.read_csv(straight_folder / "trials.csv")


def test_score_counts_successes_first_then_settle_time():
    assert tune.score([True, True, False], [0.5, 1.5, np.nan], 3.0) == pytest.approx((2 - 0.5 * (1 / 6 + 1 / 2 + 1) / 3) / 3)
    one_more_late = tune.score([True, True], [2.99, 2.99], 3.0)
    fewer_quick = tune.score([True, False], [0.0, np.nan], 3.0)
    assert one_more_late > fewer_quick
    assert tune.score([False], [np.nan], 1.0) == -0.5


def brute_force(n: int = 40) -> np.ndarray:
    """The score of each of n x n settings (static_com_kp, static_com_kd_ratio), log-spaced over the
    tunable spans, on CONFIG's training points: the planted answer."""
    (kp_low, kp_high, _), (kd_low, kd_high, _) = fake.TUNABLE["static"].values()
    settings = list(itertools.product(np.geomspace(kp_low, kp_high, n), np.geomspace(kd_low, kd_high, n)))
    points = list(itertools.product(np.linspace(-0.06, 0.24, 7), [-0.06, 0.0, 0.06]))
    rows = np.array([(kp, kd, x, y) for kp, kd in settings for x, y in points])
    cells = {p.name: np.full(len(rows), p.default) for p in fake.PARAMETERS}
    cells["controller"] = np.full(len(rows), fake.CONTROLLERS.index("static"), np.int32)
    cells["static_com_kp"], cells["static_com_kd_ratio"], cells["dx"], cells["dy"] = rows.T
    metrics = fake.FakeSimulator().run(cells, Settings(duration=3.0, sim_dt=0.005))
    success, settle = (metrics[k].reshape(len(settings), len(points)) for k in ("success", "settle_time"))
    return np.array([tune.score(s, t, 3.0) for s, t in zip(success, settle)])


def test_finds_the_brute_force_optimum(straight):
    """96 trials reach the best 0.5 % of a 1600-setting grid, and beat the random first generation."""
    grid = brute_force()
    assert straight["train_score"].max() >= np.quantile(grid, 0.995)
    assert straight["train_score"].max() > straight[straight["generation"] == 0]["train_score"].max()
    assert straight["train_success"].max() == pytest.approx(0.2381, abs=1e-4)  # 5 of the 21: the grid's most
    assert np.max(grid) < 6 / 21


def _compare(resumed: pd.DataFrame, straight: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(resumed, straight)


def test_killed_before_telling_resumes_to_the_same_trials(straight, tmp_path, monkeypatch):
    """Killed in generation 4's sweep (its trials asked, none told): the restart evaluates them."""
    calls = {"n": 0}
    sweep = tune._sweep

    def dying(*args):
        calls["n"] += 1
        if calls["n"] == 4:
            raise Killed
        return sweep(*args)

    monkeypatch.setattr(tune, "_sweep", dying)
    with pytest.raises(Killed):
        run(tmp_path)
    states = [t.state for t in tune._study(tune.plan(CONFIG, {"out": str(tmp_path)})).trials]
    assert states.count(optuna.trial.TrialState.RUNNING) == CONFIG["population"]
    monkeypatch.setattr(tune, "_sweep", sweep)
    _compare(run(tmp_path), straight)


def test_killed_while_asking_resumes_to_the_same_trials(straight, tmp_path, monkeypatch):
    """Killed after 5 of generation 3's 12 asks: the restart asks the other 7 as the straight run did."""
    calls = {"n": 0}
    ask = optuna.Study.ask

    def dying(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2 * CONFIG["population"] + 6:
            raise Killed
        return ask(self, *args, **kwargs)

    monkeypatch.setattr(optuna.Study, "ask", dying)
    with pytest.raises(Killed):
        run(tmp_path)
    monkeypatch.setattr(optuna.Study, "ask", ask)
    _compare(run(tmp_path), straight)


@pytest.mark.parametrize("suggestions", [1, 2 * (2 * CONFIG["population"] + 5) + 1], ids=["generation 1", "generation 3"])
def test_killed_inside_an_ask_resumes_to_the_same_trials(straight, tmp_path, monkeypatch, suggestions):
    """Killed after a trial's first of its two parameters was stored (in the first, drawn,
    generation, and in a CMA-ES one): the restart completes that trial as the straight run asked it."""
    calls = {"n": 0}
    suggest = optuna.trial.Trial._suggest

    def dying(self, *args):
        if calls["n"] == suggestions:
            raise Killed
        calls["n"] += 1
        return suggest(self, *args)

    monkeypatch.setattr(optuna.trial.Trial, "_suggest", dying)
    with pytest.raises(Killed):
        run(tmp_path)
    cut = tune._study(tune.plan(CONFIG, {"out": str(tmp_path)})).trials[-1]
    assert len(cut.params) == 1 and cut.state == optuna.trial.TrialState.RUNNING
    monkeypatch.setattr(optuna.trial.Trial, "_suggest", suggest)
    _compare(run(tmp_path), straight)


def test_a_part_line_at_the_journal_end_is_dropped(straight, tmp_path):
    """A kill while the journal was appended to leaves a part line; the restart goes on."""
    run(tmp_path, generations=2)
    with open(tmp_path / tune.STUDY, "ab") as f:
        f.write(b'{"op_code": 4, "worker_id": "x", "trial_id"')
    _compare(run(tmp_path), straight)


def test_stopped_and_continued_with_more_generations(straight, tmp_path):
    first = run(tmp_path, generations=3)
    assert first["generation"].max() == 2
    _compare(run(tmp_path), straight)


def test_tpe_resumes_too(tmp_path):
    whole = run(tmp_path / "whole", sampler="tpe", generations=3)
    run(tmp_path / "parts", sampler="tpe", generations=2)
    _compare(run(tmp_path / "parts", sampler="tpe", generations=3), whole)


def test_outputs(straight, straight_folder):
    """best.toml sweeps (into best/) to the held-out rate the tuner reports; the curve is each
    generation's best so far."""
    out = straight_folder
    curve = pd.read_csv(out / "curve.csv")
    assert list(curve["generation"]) == list(range(CONFIG["generations"]))
    assert (np.diff(curve["train_score"]) >= 0).all() and curve["held_out"].notna().all()
    for row in curve.itertuples():
        so_far = straight[straight["generation"] <= row.generation]
        assert row.train_score == so_far["train_score"].max()
    best = straight[straight["number"] == curve["best"].iloc[-1]].iloc[0]
    cells = pd.read_csv(out / "best" / "cells.csv")
    assert len(cells) == 45 and set(cells["controller"]) == {"static"}
    assert cells["static_com_kp"].unique() == pytest.approx([best["static_com_kp"]], rel=1e-12)
    train = set(itertools.product(np.round(np.linspace(-0.06, 0.24, 7), 12), [-0.06, 0.0, 0.06]))
    held = cells[[(x, y) not in train for x, y in zip(cells["dx"].round(12), cells["dy"])]]
    assert held["success"].mean() == pytest.approx(best["held_out"])
    assert (out / "report.html").exists() and (out / "curve.png").exists()
    assert "best/basin.png" in (out / "report.html").read_text()


def test_another_config_in_the_folder_is_refused(straight_folder):
    with pytest.raises(tune.InputError, match="holds a study of another tune config .*seed.*--restart"):
        tune.plan(CONFIG, {"out": str(straight_folder), "seed": 5})


def test_a_setting_makes_the_cells_its_best_toml_sweeps(tmp_path):
    """The tuner's cells of a biped setting are those a sweep of its best.toml builds: the same ids
    (every parameter, followers included: a tuned com_kp leads an untuned com_kp_y)."""
    from slidebal import config, grid
    from slidebal.sim import cell

    biped = {"plant": "biped", "backend": "cpu", "controller": "sliding", "tune": ["com_kp", "swing_kp"],
             "model_error": [0.9, 1.1], "fixed": {"sliding": 0.0}, "train": {"points": [[0.05, 0.0]]},
             "held_out": {"dx": [0.0, 0.1], "dy": [0.0]}}
    tuning = tune.plan(biped, {"out": str(tmp_path)})
    setting = {"com_kp": 40.0, "swing_kp": 50.0}
    cells = tune._cells(tuning, [setting], tuning.config.held_out_points())
    assert (cells["com_kp_y"] == 40.0).all() and (cells["com_kd_y"] == cell.scalars()["com_kd_y"]).all()
    assert sorted(cells["inertia_error"]) == sorted(cells["mass_error"]) == [0.9, 0.9, 1.1, 1.1]
    best = pd.Series({"generation": 0, "train_score": 0.5, "train_success": 0.5, **setting})
    (tmp_path / "best.toml").write_text(tune.best_config(tuning, best, 3, 4))
    swept = grid.expand(config.load(tmp_path / "best.toml"), tuning.simulator.parameters)
    assert sorted(swept["cell_id"]) == sorted(cells["cell_id"])


@pytest.mark.parametrize("controller", ["sliding", "static"])
def test_the_shipped_tunings_are_valid_and_alike(controller, tmp_path):
    """sweeps/tune_<controller>_cmaes.toml: valid for the biped; the same protocol and budget for
    both controllers (all of each one's tunable parameters), training and held-out points apart."""
    from slidebal.sim import cell

    path = pathlib.Path(__file__).resolve().parent.parent / "sweeps" / f"tune_{controller}_cmaes.toml"
    tuning = tune.plan(path, {"out": str(tmp_path / "out")})
    c = tuning.config
    assert (c.controller, c.generations, c.population, c.sampler, c.settings.dtype) == (controller, 30, 64, "cmaes", "float64")
    assert list(tuning.spans) == list(cell.TUNABLE[controller])
    assert len(c.train.values()) == 16 and len(c.held_out_points()) == 41 * 41
    other = tune.plan(path.with_name(f"tune_{'static' if controller == 'sliding' else 'sliding'}_cmaes.toml"),
                      {"out": str(tmp_path / "other")}).config
    assert c.model_dump(exclude={"controller", "name", "out"}) == other.model_dump(exclude={"controller", "name", "out"})
