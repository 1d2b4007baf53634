"""The `slidebal` command line. Exit codes: 0 ok, 1 the run failed, 2 bad input.

    slidebal sweep CONFIG [--out DIR] [--backend B] [--set K=V ...] [--dry-run] [--ray ADDRESS]
    slidebal tune CONFIG [--out DIR] [--backend B] [--set K=V ...] [--dry-run] [--restart]
    slidebal compare DIR DIR ... [--out OUT]
    slidebal configs
    slidebal report DIR
    slidebal bench {qp,rollout,cpu,sweep} ...
    slidebal run (--case NAME | --dx X --dy Y) [--controller C ...] ...
    slidebal validate [--backend B] [--quick]
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pathlib
import sys
import tempfile
import tomllib
import traceback

from slidebal import shipped
from slidebal.errors import InputError
from slidebal.plants import BACKENDS

CONTROLLERS = ("sliding", "static")


def _paper_cases() -> list[str]:
    try:
        return [case["name"] for case in tomllib.loads((shipped.SWEEPS / "paper.toml").read_text()).get("case", [])]
    except (OSError, tomllib.TOMLDecodeError, KeyError, TypeError):
        return []


def _overrides(args: argparse.Namespace) -> dict:
    """--set K=V pairs, then the explicit options (which win)."""
    from slidebal.config import parse_assignment

    overrides = dict(parse_assignment(text) for text in args.set)
    for key in ("out", "backend"):
        if getattr(args, key, None) is not None:
            overrides[key] = getattr(args, key)
    return overrides


def _sweep(args: argparse.Namespace) -> int:
    from slidebal.engine import describe, execute, plan

    planned = plan(args.config, _overrides(args), restart=args.restart, repair=args.repair, dry_run=args.dry_run)
    if args.dry_run:
        print(describe(planned))
        return 0
    cells = execute(planned, ray_address=args.ray, command=args.command_line)
    print(f"{len(cells)} cells in {planned.store.folder} (report: {planned.store.folder / 'report.html'})")
    return 0


def _tune(args: argparse.Namespace) -> int:
    from slidebal.tune import describe, plan, tune

    planned = plan(args.config, _overrides(args), restart=args.restart)
    if args.dry_run:
        print(describe(planned))
        return 0
    report = tune(planned, command=args.command_line)
    print(f"tuned in {planned.folder} (best setting: {planned.folder / 'best.toml'}, report: {report})")
    return 0


def _configs(args: argparse.Namespace) -> int:
    configs = shipped.configs()
    width = max(map(len, configs))
    for name, file in configs.items():
        print(f"{name:<{width}}  {shipped.description(file)}")
    print(f"(slidebal sweep NAME runs one; the files are in {shipped.SWEEPS}: copy one to change it)")
    return 0


def _report(args: argparse.Namespace) -> int:
    from slidebal.report import build_report

    if not pathlib.Path(args.dir).is_dir():
        raise InputError(f"{args.dir}: no such folder; give a sweep's output folder, e.g. results/quick")
    print(build_report(args.dir))
    return 0


def _bench_sweep(args: argparse.Namespace) -> int:
    """Run a whole sweep `repeat` times into fresh temporary folders; one JSON line per run."""
    import jax

    from slidebal import devices
    from slidebal.store import check_writable
    from slidebal.engine import execute, plan

    if args.json is not None:
        check_writable(args.json.parent)
    overrides = _overrides(args)
    for repeat in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="slidebal-bench-") as folder:
            planned = plan(args.config, overrides | {"out": folder})
            timing = execute(planned, progress_bar=False, report=False, command=args.command_line).attrs["timing"]
        record = {
            "part": "sweep",
            "gpus": devices.device_count(),
            "device": jax.local_devices()[0].device_kind,
            "backend": planned.backend,
            "config": planned.config.name,
            "repeat": repeat,
            "cells": timing["cells"],
            "rate": timing["rate"],
            "wall_s": timing["wall_s"],
            "compile_s": timing["compile_s"],
        }
        line = json.dumps(record)
        print(line)
        if args.json is not None:
            with open(args.json, "a") as f:
                f.write(line + "\n")
    return 0


def _delegate(module: str, *arguments) -> int:
    """Call `module.main(*arguments)`, a command implemented elsewhere in slidebal."""
    try:
        implementation = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name is None or not module.startswith(e.name):
            raise
        print(f"slidebal: {module} is not available in this installation ({e})", file=sys.stderr)
        return 1
    return int(implementation.main(*arguments) or 0)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="slidebal", description="Batched single-leg humanoid balance sweeps.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add_set(p, help="override a config key (dotted; VALUE is a TOML literal), e.g. --set settings.duration=2.0"):
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=help)

    sweep = commands.add_parser("sweep", help="run or resume a sweep config", description="Run (or resume) a sweep.")
    sweep.add_argument("config", help="a sweep config file, or a shipped config's name (slidebal configs), e.g. quick")
    sweep.add_argument("--out", help="output folder (default: the config's out, else results/<name>)")
    sweep.add_argument("--backend", choices=BACKENDS, help="simulator backend (default: the config's)")
    add_set(sweep)
    sweep.add_argument("--dry-run", action="store_true", help="print cells, batches, devices and a time estimate; write nothing")
    sweep.add_argument("--restart", action="store_true", help="delete the cells stored in the output folder first and run them all")
    sweep.add_argument("--repair", action="store_true", help="move damaged part files to DIR/damaged/ first; their cells run again")
    sweep.add_argument("--ray", metavar="ADDRESS", help="run batches on a Ray cluster ('auto', 'ray://host:10001', or 'local')")
    sweep.set_defaults(handler=_sweep)

    tune = commands.add_parser("tune", help="tune a controller's parameters for its basin (Optuna)",
                               description="Tune (or resume tuning) a controller's parameters: docs/tune.md.")
    tune.add_argument("config", help="a tune config, e.g. sweeps/tune_sliding_cmaes.toml")
    tune.add_argument("--out", help="output folder (default: the config's out, else results/<name>)")
    tune.add_argument("--backend", choices=BACKENDS, help="simulator backend (default: the config's)")
    add_set(tune, help="override a config key (dotted; VALUE is a TOML literal), e.g. --set generations=10")
    tune.add_argument("--dry-run", action="store_true", help="print what is tuned, the cells per generation and a time estimate; write nothing")
    tune.add_argument("--restart", action="store_true", help="delete the folder's study and outputs first and start over")
    tune.set_defaults(handler=_tune)

    compare = commands.add_parser("compare", help="compare the held-out basins of tuned settings",
                                  description="Compare held-out basins: area, reach past each edge, robustness (slidebal/compare.py).")
    compare.add_argument("dirs", nargs="+", metavar="DIR", help="tuning folders (slidebal tune) or sweep folders of one controller")
    compare.add_argument("--out", default="results/compare", help="output folder (default results/compare)")
    compare.set_defaults(handler=lambda args: _delegate("slidebal.compare", args))

    configs = commands.add_parser("configs", help="list the shipped sweep configs", description="List the shipped sweep configs, each with its description.")
    configs.set_defaults(handler=_configs)

    report = commands.add_parser("report", help="rebuild a sweep folder's report", description="Rebuild the report from a sweep folder's files.")
    report.add_argument("dir", help="a sweep's output folder, e.g. results/quick")
    report.set_defaults(handler=_report)

    bench = commands.add_parser("bench", help="benchmarks", description="Benchmarks.")
    parts = bench.add_subparsers(dest="part", required=True, metavar="PART")
    for part, module in (("qp", "slidebal.qp.bench"), ("rollout", "slidebal.sim.bench"), ("cpu", "slidebal.sim.bench_cpu")):
        p = parts.add_parser(part, help=f"{module}; arguments pass through", add_help=False)
        p.add_argument("rest", nargs=argparse.REMAINDER, help=f"arguments of {module}")
        p.set_defaults(handler=lambda args, module=module: _delegate(module, args.rest), passthrough=True)
    bench_sweep = parts.add_parser("sweep", help="time whole sweeps", description="Run a sweep N times into temporary folders and record JSON lines.")
    bench_sweep.add_argument("config", help="a sweep config file or a shipped config's name, e.g. basin")
    bench_sweep.add_argument("--repeat", type=int, default=1, metavar="N", help="number of runs (default 1)")
    bench_sweep.add_argument("--json", type=pathlib.Path, metavar="FILE", help="append the JSON lines to FILE")
    bench_sweep.add_argument("--backend", choices=BACKENDS, help="simulator backend (default: the config's)")
    add_set(bench_sweep)
    bench_sweep.set_defaults(handler=_bench_sweep)

    cases = ", ".join(_paper_cases()) or "see slidebal/sweeps/paper.toml"
    run = commands.add_parser("run", help="simulate single cases", description="Simulate single cases and write their traces.")
    where = run.add_mutually_exclusive_group(required=True)
    where.add_argument("--case", nargs="+", metavar="NAME",
                       help=f"cases of the shipped config paper ({cases}) or of --config, or all: the paper's Figs. 2-5, a folder a case")
    where.add_argument("--dx", type=float, metavar="M", help="initial COM displacement forward [m] (with --dy)")
    run.add_argument("--dy", type=float, metavar="M", help="initial COM displacement left [m] (with --dx)")
    run.add_argument("--controller", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS), help="controllers to run (default both)")
    run.add_argument("--backend", choices=BACKENDS, default="auto", help="simulator backend (default auto)")
    run.add_argument("--duration", type=float, metavar="S", help="episode length [s]")
    run.add_argument("--out", help="output folder")
    run.add_argument("--config", metavar="FILE", help="a sweep config whose cases (for --case), one-value [grid] "
                     "parameters and [settings] to run with, a file or a shipped config's name (default: paper's cases, the defaults)")
    add_set(run, help="set a cell parameter or a setting (VALUE is a TOML literal), e.g. --set com_kp=20 --set settings.dtype=float32")
    run.set_defaults(handler=lambda args: _delegate("slidebal.runcase", args))

    validate = commands.add_parser("validate", help="check the jax backend against the cpu reference", description="Validate the backends against each other.")
    validate.add_argument("--backend", choices=BACKENDS, default="auto", help="backend to validate (default auto)")
    validate.add_argument("--quick", action="store_true", help="a short check")
    validate.set_defaults(handler=lambda args: _delegate("slidebal.validate", args))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser()
    try:
        args, unknown = parser.parse_known_args(argv)
        if unknown and not getattr(args, "passthrough", False):
            parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    except SystemExit as e:  # --help (0) or a usage error, already printed (2)
        return e.code if isinstance(e.code, int) else 0
    if getattr(args, "passthrough", False):  # bench qp|rollout: all after the part goes to its implementation
        args.rest = argv[argv.index(args.part) + 1 :]
    if args.command == "run" and (args.dx is None) != (args.dy is None):
        print("slidebal run: error: give --dx and --dy together, or --case NAME", file=sys.stderr)
        return 2
    args.command_line = ["slidebal", *argv]
    try:
        return args.handler(args)
    except InputError as e:
        print(f"slidebal: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout went away (`slidebal sweep --dry-run | head`): nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so that the exit's flush fails silently
        return 0
    except KeyboardInterrupt:
        resume = "; run the same command (without --restart) again to resume" if args.command in ("sweep", "tune") else ""
        print(f"slidebal {args.command}: interrupted{resume}", file=sys.stderr)
        return 1
    except Exception:
        traceback.print_exc()
        resume = {"sweep": "; stored batches are kept, rerun to resume", "tune": "; told trials are kept, rerun to resume"}.get(args.command, "")
        print(f"slidebal {args.command}: the run failed (above){resume}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
