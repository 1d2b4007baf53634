"""Bad inputs, one row each: exit code 2, one message naming the key or file (and the fix), no
traceback, nothing written. Every row runs in a fresh working folder holding the fake-plant config
`tiny.toml` (conftest.FAKE_SWEEP) and what its setup adds."""

import os
import pathlib

import pytest

from conftest import FAKE_SWEEP
from slidebal.cli import main


def _files(folder: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# name -> (command line, words the message must hold, setup(folder) or None)
BAD_INPUTS = {
    "sim_dt longer than the episode": (
        "sweep tiny.toml --set settings.sim_dt=0.5 --set settings.duration=0.1",
        ["settings: sim_dt (0.5 s) is longer than duration (0.1 s)", "make sim_dt shorter"], None),
    "a control step longer than the episode": (
        "sweep tiny.toml --set settings.control_every=150 --set settings.sim_dt=0.002 --set settings.duration=0.2",
        ["settings: control_every x sim_dt (150 x 0.002 s) is longer than duration (0.2 s)", "make control_every smaller"], None),
    "run: --duration shorter than a plant step": (
        "run --dx 0 --dy 0 --backend cpu --duration 0.001 --out o",
        ["--duration 0.001: sim_dt (0.002 s) is longer than duration"], None),
    "run: a setting off its choices": (
        "run --dx 0 --dy 0 --backend cpu --set settings.dtype=float16 --out o",
        ["--set settings.dtype: must be one of 'float32' or 'float64' (got 'float16')"], None),
    "a 10^9-cell grid (a dry run too)": (
        "sweep tiny.toml --dry-run --set grid.dx={start=-0.1,stop=0.1,num=1000000000}",
        ["tiny.toml: limits.cells: the sweep has 6,000,000,000 cells (dx 1,000,000,000 x dy 3 x controller 2)",
         "more than limits.cells = 1,000,000", "--set limits.cells=6000000000"], None),
    "a value twice on an axis (a dry run too)": (
        "sweep tiny.toml --dry-run --set grid.dy=[0.0,0.06,0.0]", ["--set grid.dy: holds 0.0 twice"], None),
    "a step of 1e-12 on an axis": (
        "sweep tiny.toml --set grid.dx={start=0,stop=0.1,step=1e-12}",
        ["limits.cells: the sweep has 600,000,000,006 cells (dx 100,000,000,001 x"], None),
    "[sample] count = 10^9": (
        "sweep tiny.toml --set sample.count=1000000000 --set sample.mass_error={low=0.5,high=2.0}",
        ["limits.cells: the sweep has 30,000,000,000 cells (1,000,000,000 samples x dx 5"], None),
    "num = 1e9 (a float)": (
        "sweep tiny.toml --set grid.dx={start=-0.1,stop=0.1,num=1e9}",
        ["--set grid.dx: grid.dx.num: must be an integer (got 1000000000.0)"], None),
    "duration = 1e9": (
        "sweep tiny.toml --set settings.duration=1e9",
        ["limits.steps_per_cell: an episode of 1e+09 s at sim_dt 0.002 s is 500,000,000,000 plant steps",
         "--set limits.steps_per_cell=500000000000"], None),
    "sim_dt = 1e-12": (
        "sweep tiny.toml --set settings.sim_dt=1e-12",
        ["limits.steps_per_cell: an episode of 1 s at sim_dt 1e-12 s is 1,000,000,000,000 plant steps"], None),
    "run --case all, the config without [[case]]": (
        "run --case all --config nocase.toml --backend cpu",
        ["--case all: nocase.toml has no [[case]]; add one there, or give --dx and --dy"],
        lambda f: (f / "nocase.toml").write_text("[settings]\nduration = 0.1\n")),
    "run: an impossible initial posture (upright lean into the floor)": (
        "run --dx 0.5 --dy 0.5 --set lean=upright --backend cpu",
        ["--dx 0.5 --dy 0.5, lean = upright: impossible initial posture: the lean puts the COM above (0.5, 0.467) m, "
         "not (0.5, 0.5), and swing_foot_geom starts 819 mm inside the floor",
         "give a smaller displacement, or --set lean=rigid (which reaches it)"], None),
    "run: a rigid lean that puts the swing foot in the floor": (
        "run --dx -0.5 --dy -0.5 --backend cpu",
        ["--dx -0.5 --dy -0.5, lean = rigid: impossible initial posture: swing_foot_contact3 starts 71 mm inside the "
         "floor; give a smaller displacement"], None),
    "sweep --out ''": (["sweep", "tiny.toml", "--out", ""], ["--set out: must not be empty"], None),
    "run --out ''": (["run", "--dx", "0", "--dy", "0", "--backend", "cpu", "--out", ""],
                     ["--out '.': is the working folder or one above it"], None),
    "name = '../..' (out of results/)": (
        "sweep escape.toml", ["escape.toml: name: '../..' is not a folder name", "would leave results/"],
        lambda f: (f / "escape.toml").write_text("plant = 'fake'\nname = '../..'\n")),
    "a case named '../x' (run's subfolder)": (
        "run --case all --config cases.toml --backend cpu", ["cases.toml: case[1].name: '../x' is not a folder name"],
        lambda f: (f / "cases.toml").write_text("[[case]]\nname = 'a'\ndx = 0.0\n[[case]]\nname = '../x'\ndx = 0.01\n")),
    "run into a folder of other files": (
        "run --dx 0 --dy 0 --backend cpu --out used",
        ["used: holds notes.txt, which no earlier slidebal run wrote there; choose another --out folder, or empty this one"],
        lambda f: (f / "used").mkdir() or (f / "used" / "notes.txt").write_text("mine")),
    "report of a foreign cells.csv": (
        "report foreign", ["foreign/cells.csv: not a sweep's cells (no column cell_id, success"],
        lambda f: (f / "foreign").mkdir() or (f / "foreign" / "cells.csv").write_text("a,b\n1,2\n")),
    "report with a bad config.resolved.json": (
        "report bad", ["bad/config.resolved.json: not readable JSON", "delete it"], lambda f: _sweep_folder(f / "bad", "{oops")),
    "report of a damaged cells.parquet, no cells.csv": (
        "report broken", ["broken/cells.parquet: damaged"],
        lambda f: (f / "broken").mkdir() or (f / "broken" / "cells.parquet").write_bytes(b"PAR1 garbage")),
    "settings.seed (never read)": ("sweep tiny.toml --set settings.seed=1", ["settings.seed: unknown key"], None),
    "[sample] seeed": (
        "sweep seeed.toml", ["seeed.toml: sample.seeed: must be a table, a sampled parameter's span, as is every key of [sample] but count and seed", "(got 1)", "correct the key's spelling"],
        lambda f: (f / "seeed.toml").write_text("plant = 'fake'\n[sample]\ncount = 4\nseeed = 1\n"
                                                "mass_error = {low = 0.5, high = 2.0}\n")),
    "a config neither a file nor a shipped name": (
        "sweep quik", ["quik: no such file, nor the name of a shipped config (basin, basin_velocity, model_error, paper, push, quick,",
                       "check the path, or give one of those names"], None),
    "a config not in UTF-8": (
        "sweep latin.toml", ["latin.toml: not UTF-8 text (byte 0xe9 at offset 11); save it as UTF-8"],
        lambda f: (f / "latin.toml").write_bytes("name = 'caf\u00e9'\n".encode("latin-1"))),
    "tune: a parameter its controller does not tune": (
        "tune tune.toml --set tune=[\"com_kp\"]",
        ["--set tune: tune[0]: 'com_kp' is not a tunable parameter of the static controller (fake); use some of: "
         "static_com_kp, static_com_kd_ratio"], lambda f: (f / "tune.toml").write_text(TUNE)),
    "tune: a span outside the parameter's bounds": (
        "tune tune.toml --set span.static_com_kp={low=0.5,high=10.0}",
        ["--set span.static_com_kp: span.static_com_kp.low: static_com_kp = 0.5 is outside [1, 100000] [N/m]; use a value within"],
        lambda f: (f / "tune.toml").write_text(TUNE)),
    "tune: held-out points, not a grid": (
        "tune tune.toml --set held_out={points=[[0.1,0.0]]}",
        ["--set held_out: must be a dx x dy grid (the best setting's basin is mapped over it); give dx and dy instead of points"],
        lambda f: (f / "tune.toml").write_text(TUNE)),
    "tune: every held-out point a training point": (
        "tune tune.toml --set held_out={dx=[0.0],dy=[0.0]}",
        ["--set held_out: every held-out point is a training point; give points the training leaves out"],
        lambda f: (f / "tune.toml").write_text(TUNE)),
    "tune: a model error out of bounds": (
        "tune tune.toml --set model_error=[0.1]",
        ["--set model_error: model_error[0]: mass_error = 0.1 is outside [0.2, 5] [-]; use a value within"],
        lambda f: (f / "tune.toml").write_text(TUNE)),
    "tune: [fixed] sets a displacement": (
        "tune tune.toml --set fixed.dx=0.1",
        ["--set fixed.dx: dx is set by controller, train, held_out or model_error; remove it from [fixed]"],
        lambda f: (f / "tune.toml").write_text(TUNE)),
    "tune: a damaged study journal": (
        "tune tune.toml --out tuned",
        ["tuned/study.journal: line 1 is not an Optuna journal's (Expecting value: line 1 column 1 (char 0)); "
         "rerun with --restart to delete it and start over, or choose another --out folder"],
        lambda f: _tune_folder(f, "garbage\n")),
}

# A fake-plant tune config (slidebal tune) for the rows that need one.
TUNE = """
plant = "fake"
backend = "cpu"
controller = "static"
[train]
points = [[0.0, 0.0], [0.25, 0.0]]
[held_out]
dx = [0.1, 0.2]
dy = [0.0]
"""


def _tune_folder(folder: pathlib.Path, journal: str):
    """tune.toml (TUNE) and a folder tuned/ holding `journal` as its study.journal."""
    (folder / "tune.toml").write_text(TUNE)
    (folder / "tuned").mkdir()
    (folder / "tuned" / "study.journal").write_text(journal)


def _sweep_folder(folder: pathlib.Path, resolved: str):
    """A folder with a sweep's cells.csv (one cell) and `resolved` as its config.resolved.json."""
    folder.mkdir()
    (folder / "cells.csv").write_text("cell_id,controller,dx,dy,success,fell,fall_time,settle_time,min_fri_margin\n"
                                      "abc,sliding,0.0,0.0,True,False,,0.5,0.01\n")
    (folder / "config.resolved.json").write_text(resolved)


@pytest.mark.parametrize("name", BAD_INPUTS, ids=list(BAD_INPUTS))
def test_bad_inputs_exit_2_naming_the_key_and_write_nothing(name, tmp_path, monkeypatch, capsys):
    command, expected, setup = BAD_INPUTS[name]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(FAKE_SWEEP)
    if setup is not None:
        setup(tmp_path)
    before = _files(tmp_path)
    rc = main(command.split(" ") if isinstance(command, str) else command)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err and err.strip().count("\n") == 0, err
    for words in expected:
        assert words in err
    assert _files(tmp_path) == before, "bad input wrote or changed files"
    assert sorted(os.listdir(tmp_path)) == sorted({p.split("/")[0] for p in before}), "bad input made a folder"


def test_the_docs_table_lists_every_bad_input():
    doc = (pathlib.Path(__file__).parents[1] / "docs" / "bad_inputs.md").read_text()
    assert [name for name in BAD_INPUTS if f"\n| {name} | " not in doc] == []
