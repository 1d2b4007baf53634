"""slidebal.replay: the `slidebal run` command a report gives for a cell sets up that very cell.

The commands are parsed and planned as `slidebal run` plans them (nothing simulated); the episode
itself is compared in tests/test_interactive_report.py."""

import dataclasses
import shlex

import pytest

from slidebal import cli, engine, replay, runcase
from slidebal.sim import cell

# followers every way: com_kp a grid axis (com_kp_y follows it, also where com_kp is at its
# default 25.68), body_kp set with body_kp_roll at its own default (which must be named, else it
# would follow), a choice (lean), a moving and pushed start and settings the defaults lack
SWEEP = {
    "plant": "biped",
    "backend": "cpu",
    "settings": {"duration": 0.4, "dtype": "float32", "slip_tolerance": 0.02},
    "grid": {"dx": [0.0, 0.05], "dy": [0.02], "controller": ["sliding", "static"], "com_kp": [20.0, 25.68],
             "body_kp": 40.0, "body_kp_roll": 35.3, "lean": "rigid", "mass_error": 1.2,
             "vx": 0.3, "push_force": 200.0, "push_angle": 90.0},
}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """(cells with their backend, resolved config) of SWEEP, planned, not run."""
    planned = engine.plan(SWEEP, {"out": str(tmp_path_factory.mktemp("sweep"))})
    return planned.cells.assign(backend=planned.backend), engine.provenance(planned, None)


def test_each_command_plans_the_cell_and_settings_of_its_row(sweep, tmp_path):
    cells, resolved = sweep
    for i, row in cells.iterrows():
        words = shlex.split(replay.command(row, resolved))
        assert words[:2] == ["slidebal", "run"]
        args = cli._parser().parse_args([*words[1:], "--out", str(tmp_path / str(i))])
        (case,), _ = runcase.plan(args)
        planned = case.cell(row["controller"])
        expected = {p.name: p.choices.index(row[p.name]) if p.choices else row[p.name] for p in cell.PARAMETERS}
        assert planned == pytest.approx(expected, abs=1e-12)
        assert case.backend == "cpu"
        settings = dataclasses.asdict(case.settings) | {"trace_every": resolved["config"]["settings"]["trace_every"]}
        assert settings == resolved["config"]["settings"]


def test_only_what_differs_from_the_defaults_is_set(sweep):
    cells, resolved = sweep
    row = cells[(cells.dx == 0.05) & (cells.com_kp == 25.68) & (cells.controller == "static")].iloc[0]
    assert replay.command(row, resolved) == (
        "slidebal run --dx 0.05 --dy 0.02 --controller static --backend cpu --duration 0.4 --set vx=0.3 "
        "--set push_force=200.0 --set push_angle=90.0 --set mass_error=1.2 "
        "--set com_kp_y=25.68 --set body_kp=40.0 --set body_kp_pitch=40.0 --set body_kp_yaw=40.0 "
        "--set body_kp_roll=35.3 --set settings.slip_tolerance=0.02 --set settings.dtype=float32")


def test_no_command_for_the_fake_plant_a_row_short_of_a_parameter_or_no_resolved_config(sweep, fake_sweep, tmp_path):
    planned = engine.plan(fake_sweep, {"out": str(tmp_path / "out")})
    row = planned.cells.assign(backend=planned.backend).iloc[0]
    assert replay.command(row, engine.provenance(planned, None)) is None
    cells, resolved = sweep
    assert replay.command(cells.iloc[0], resolved) is not None
    assert replay.command(cells.iloc[0].drop("leg_clearance"), resolved) is None  # a parameter added since
    assert replay.command(cells.iloc[0], {}) is None
