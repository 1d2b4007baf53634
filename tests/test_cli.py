import json
import pathlib
import sys
import types

import pytest

from slidebal.cli import main


def sweep_args(config, out, *more):
    return ["sweep", str(config), "--out", str(out), *more]


BAD_CONFIGS = {
    "unknown key": ("bogus = 1\n", "bogus: unknown key"),
    "wrong type": ("batch_size = 'x'\n", "batch_size: must be an integer"),
    "inverted range": ("[grid]\ndx = {start = 0.2, stop = 0.1, num = 3}\n", "grid.dx: stop (0.1) is below start (0.2)"),
    "empty range": ("[grid]\ndx = {start = 0.0, stop = 0.1, num = 0}\n", "grid.dx.num: must be >= 1"),
    "non-finite number": ("[grid]\ndx = [0.0, nan]\n", "grid.dx: dx must be a finite number"),
    "out of bounds": ("[grid]\ndx = [2.0]\n", "grid.dx: dx = 2 is outside"),
    "unknown choice": ("[grid]\ncontroller = ['pid']\n", "grid.controller: 'pid' is not a controller"),
}


def assert_clean_failure(rc, err, expected, out):
    assert rc == 2
    assert "Traceback" not in err
    assert err.strip().count("\n") <= 1 and expected in err  # one message (argparse adds a usage line)
    assert not out.exists(), "bad input left output behind"


@pytest.mark.parametrize("case", BAD_CONFIGS, ids=list(BAD_CONFIGS))
def test_bad_configs_exit_2_with_one_message(write_config, tmp_path, capsys, case):
    text, expected = BAD_CONFIGS[case]
    config = write_config("plant = 'fake'\n" + text)
    rc = main(sweep_args(config, tmp_path / "out"))
    err = capsys.readouterr().err
    assert_clean_failure(rc, err, expected, tmp_path / "out")
    assert err.startswith(f"slidebal: error: {config}: ")


def test_missing_file_exits_2(tmp_path, capsys):
    rc = main(sweep_args(tmp_path / "nope.toml", tmp_path / "out"))
    assert_clean_failure(rc, capsys.readouterr().err, "nope.toml: no such file", tmp_path / "out")


def test_unwritable_output_folder_exits_2(fake_sweep, tmp_path, capsys):
    (tmp_path / "file").write_text("")
    rc = main(sweep_args(fake_sweep, tmp_path / "file" / "out"))
    assert_clean_failure(rc, capsys.readouterr().err, "is a file; choose another --out folder", tmp_path / "file" / "out")


def test_unknown_backend_exits_2(fake_sweep, tmp_path, capsys):
    rc = main(sweep_args(fake_sweep, tmp_path / "out", "--backend", "gpu"))
    assert_clean_failure(rc, capsys.readouterr().err, "invalid choice: 'gpu'", tmp_path / "out")


def test_bad_override_exits_2(fake_sweep, tmp_path, capsys):
    rc = main(sweep_args(fake_sweep, tmp_path / "out", "--set", "settings.duration=-1"))
    assert_clean_failure(rc, capsys.readouterr().err, "--set settings.duration: must be > 0", tmp_path / "out")


def test_unknown_plant_exits_2_in_a_real_process(fake_sweep, tmp_path, run_python):
    out = tmp_path / "out"
    code = f"import sys; from slidebal.cli import main; sys.exit(main(['sweep', {str(fake_sweep)!r}, '--out', {str(out)!r}, '--set', 'plant=robot']))"
    result = run_python(code)
    assert_clean_failure(result.returncode, result.stderr, "plant: must be one of 'biped' or 'fake' (got 'robot')", out)


def test_importing_the_mjx_path_prints_nothing(run_python):
    """mujoco.mjx prints "Failed to import warp" to stdout where warp is absent; a command's
    output must not start with that."""
    result = run_python("import slidebal.sim.rollout_jax, slidebal.validate")
    assert result.returncode == 0, result.stderr
    assert result.stdout == ""


def test_dry_run_prints_the_plan_and_writes_nothing(fake_sweep, tmp_path, capsys):
    assert main(sweep_args(fake_sweep, tmp_path / "out", "--dry-run")) == 0
    printed = capsys.readouterr().out
    for part in ["cells: 30 = grid dx x5, dy x3, controller x2", "batches: 4 of 8 cells (2 padding rows)", "devices: cpu:0", "time estimate"]:
        assert part in printed
    assert not (tmp_path / "out").exists()


def test_a_dry_run_counts_the_cells_without_building_them(fake_sweep, tmp_path, capsys, monkeypatch):
    from slidebal import grid

    def built(*args):
        raise AssertionError("the dry run built the grid")

    monkeypatch.setattr(grid, "expand", built)
    assert main(sweep_args(fake_sweep, tmp_path / "out", "--dry-run", "--set", "grid.dx={start=-0.1,stop=0.3,num=100000}")) == 0
    printed = capsys.readouterr().out
    assert "cells: 600000 = grid dx x100000, dy x3, controller x2; 0 already stored, 600000 to run" in printed
    assert "... and 599980 more cells" in printed


def test_sweep_then_report_from_the_files(fake_sweep, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(sweep_args(fake_sweep, out)) == 0
    assert "30 cells" in capsys.readouterr().out
    resolved = json.loads((out / "config.resolved.json").read_text())
    assert resolved["command"] == ["slidebal", *sweep_args(fake_sweep, out)]
    (out / "report.html").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").exists()
    assert main(["report", str(tmp_path / "none")]) == 2


def test_a_failing_run_exits_1(fake_sweep, tmp_path, capsys, monkeypatch):
    from slidebal import fake

    def broken(*args):
        raise FloatingPointError("boom")

    monkeypatch.setattr(fake.FakeSimulator, "run", broken)
    assert main(sweep_args(fake_sweep, tmp_path / "out")) == 1
    assert "rerun to resume" in capsys.readouterr().err


def test_a_failing_benchmark_exits_1_without_a_word_of_resuming(monkeypatch, capsys):
    qp = fake_module(monkeypatch, "slidebal.qp.bench")
    qp.main = lambda args: 1 / 0
    assert main(["bench", "qp", "--batches", "2"]) == 1
    err = capsys.readouterr().err
    assert "ZeroDivisionError" in err and "slidebal bench: the run failed" in err and "resume" not in err


def test_bench_sweep_records_json_lines(fake_sweep, tmp_path, capsys):
    record = tmp_path / "bench.jsonl"
    assert main(["bench", "sweep", str(fake_sweep), "--repeat", "2", "--json", str(record)]) == 0
    lines = [json.loads(line) for line in record.read_text().splitlines()]
    assert len(lines) == 2 and capsys.readouterr().out.count('"part": "sweep"') == 2
    for line in lines:
        assert line["part"] == "sweep" and line["gpus"] == 1 and line["cells"] == 30
        assert line["rate"] > 0 and line["wall_s"] > 0 and isinstance(line["device"], str)
    assert not list(tmp_path.glob("results*"))


@pytest.mark.parametrize("command", [[], ["sweep"], ["report"], ["bench"], ["bench", "sweep"], ["run"], ["validate"]])
def test_help_everywhere(command, capsys):
    assert main([*command, "--help"]) == 0
    assert "usage: slidebal" in capsys.readouterr().out


def fake_module(monkeypatch, name):
    module = types.ModuleType(name)
    module.calls = []
    module.main = lambda args: module.calls.append(args) or 0
    monkeypatch.setitem(sys.modules, name, module)
    return module


def test_run_and_validate_parse_and_delegate(monkeypatch):
    runcase, validate = fake_module(monkeypatch, "slidebal.runcase"), fake_module(monkeypatch, "slidebal.validate")
    assert main(["run", "--case", "lateral", "--controller", "static", "--duration", "1.5", "--set", "a=1"]) == 0
    args = runcase.calls[0]
    assert (args.case, args.dx, args.controller, args.duration, args.set) == (["lateral"], None, ["static"], 1.5, ["a=1"])
    assert main(["run", "--dx", "0.1", "--dy", "0.02", "--backend", "cpu", "--out", "o"]) == 0
    args = runcase.calls[1]
    assert (args.dx, args.dy, args.controller, args.backend, args.out) == (0.1, 0.02, ["sliding", "static"], "cpu", "o")
    assert main(["validate", "--quick"]) == 0 and validate.calls[0].quick
    assert main(["run", "--dx", "0.1"]) == 2
    assert main(["run", "--case", "lateral", "--dx", "0.1", "--dy", "0"]) == 2


def test_bench_parts_pass_their_arguments_through(monkeypatch):
    qp = fake_module(monkeypatch, "slidebal.qp.bench")
    assert main(["bench", "qp", "--batch", "64", "--json", "x"]) == 0
    assert qp.calls == [["--batch", "64", "--json", "x"]]


def test_a_reader_that_stops_early_gets_no_traceback(fake_sweep, tmp_path):
    """`slidebal sweep --dry-run | head`: the pipe is closed before the plan is printed."""
    import os
    import subprocess

    from conftest import REPO

    command = [sys.executable, "-m", "slidebal", "sweep", str(fake_sweep), "--out", str(tmp_path / "out"), "--dry-run"]
    process = subprocess.Popen(command, cwd=REPO, env=os.environ | {"PYTHONPATH": str(REPO)},
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    process.stdout.close()  # long before the plan is printed: the interpreter is still starting
    err = process.stderr.read()
    assert process.wait() == 0 and err == "", err


def test_shipped_configs_are_listed_and_run_by_name(tmp_path, monkeypatch, capsys):
    """`slidebal configs` names every file of slidebal/sweeps with its comment's first line, and
    `slidebal sweep NAME` from any folder plans that file (a file of the name in the folder wins)."""
    from slidebal import shipped

    assert main(["configs"]) == 0
    listed = capsys.readouterr().out.splitlines()
    names = sorted(p.stem for p in pathlib.Path(str(shipped.SWEEPS)).glob("*.toml"))
    assert [line.split()[0] for line in listed[:-1]] == names and {"quick", "basin", "paper"} <= set(names)
    quick = next(line for line in listed if line.startswith("quick "))
    assert quick.split(None, 1)[1] == (shipped.SWEEPS / "quick.toml").read_text().splitlines()[0].lstrip("# ")
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "quick", "--dry-run", "--backend", "cpu"]) == 0
    assert "cells: 18 = grid dx x3, dy x3, controller x2" in capsys.readouterr().out
    (tmp_path / "quick").write_text("plant = 'fake'\n[grid]\ndx = [0.0, 0.1]\n")
    assert main(["sweep", "quick", "--dry-run"]) == 0
    assert "cells: 2 = grid dx x2" in capsys.readouterr().out
