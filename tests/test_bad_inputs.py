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
}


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
