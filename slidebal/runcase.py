"""`slidebal run`: one episode per controller of each case asked for, with its traces and the
paper's panels.

    slidebal run --case lateral                    # a [[case]] of sweeps/paper.toml
    slidebal run --case all --backend cpu          # all three: the paper's Figs. 2-5
    slidebal run --dx 0.2 --dy 0.06 --controller sliding --set com_kp=60
    slidebal run --dx 0.2 --dy 0.06 --backend jax --set settings.dtype=float32
    slidebal run --case all --config my_cases.toml  # a config's cases, with its fixed parameters

--config takes the cases, the fixed parameters (one-value [grid] axes, and what a case sets
besides dx and dy) and the [settings] of a sweep config; --set (a parameter, or settings.KEY),
--duration and --controller win over it. A sweep's report gives each cell's command
(`slidebal.replay`).

Writes, for each case: trace_<controller>.csv, summary.csv (one row per controller), the
figures of `slidebal.figures` as PNG, and README.md (what ran, and notes such as a skipped film
strip); into the out folder for one case, into a subfolder named after it for several, with a
README.md there that says which file is which of the paper's figures. The out folder must be new,
empty, or an earlier run's output, which is replaced whole (`slidebal.run_output`). Every episode of the run
is simulated in one call (one batch, one compiled program, on the jax backend). A fall is a
result: the exit code is 0 once the episodes completed.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

import numpy as np
import pandas as pd

import slidebal.workers
from slidebal import config, figures, initial_state, run_output, shipped
from slidebal.config import parse_assignment
from slidebal.errors import InputError
from slidebal.outputs import NAMES
from slidebal.params import JOINTS, BipedParams
from slidebal.plants import resolve_backend
from slidebal.sim import cell
from slidebal.sim.episode import METRICS, outcome_name
from slidebal.simulator import Settings

PAPER = shipped.SWEEPS / "paper.toml"
TRACE_EVERY = 2  # plant steps between trace samples (4 ms at the default 2 ms step)
FALL_TAIL = 0.2  # [s] the panels show this much of an episode after its fall
FIXED = ("dx", "dy", "controller")  # set by --case/--dx/--dy and --controller, not by --set
SETTINGS = "settings."  # --set settings.KEY=VALUE: a simulator setting (the episode length is --duration)
QPOS_NAMES = ("root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz", *(j.name for j in JOINTS))


@dataclasses.dataclass(frozen=True)
class Case:
    """What one `slidebal run` simulates."""

    label: str  # case name, or dx<dx>_dy<dy>
    dx: float  # [m]
    dy: float  # [m]
    controllers: tuple[str, ...]
    overrides: dict  # parameter name -> value, from --config and --set
    backend: str  # "jax" | "cpu"
    settings: Settings

    def cell(self, controller: str) -> dict:
        """Parameter name -> scalar for one controller."""
        return cell.scalars(self.overrides) | {"dx": self.dx, "dy": self.dy,
                                                "controller": cell.CONTROLLERS.index(controller)}


def paper_cases() -> dict[str, tuple[float, float]]:
    """name -> (dx, dy) [m] of the [[case]] tables of sweeps/paper.toml, in its order."""
    return {c.name: (float(c.values()["dx"]), float(c.values()["dy"])) for c in sweep_config(PAPER).case}


def sweep_config(path) -> config.SweepConfig:
    """The sweep config at `path` (a path or a shipped config's name, as `config.load` takes it),
    checked as `slidebal sweep` checks it, and holding only what one episode a controller can run:
    one value a [grid] axis, no [sample]; else InputError."""
    cfg = config.load(path)
    config.check(cfg, cell.PARAMETERS, "biped")
    if cfg.sample is not None:
        raise cfg.fail("sample", "draws settings, which `slidebal run` does not; run it with `slidebal sweep`")
    for name, values in cfg.axes().items():
        if len(values) > 1 and name != "controller":
            raise cfg.fail(f"grid.{name}", f"has {len(values)} values and `slidebal run` takes one a parameter; "
                           f"run a grid with `slidebal sweep`, or give grid.{name} one value")
    return cfg


def fixed_parameters(cfg: config.SweepConfig) -> dict:
    """Parameter name -> value of the config's one-value [grid] axes, but dx, dy and controller."""
    return {name: checked(name, values[0], f"{cfg.source}: grid.{name}")
            for name, values in cfg.axes().items() if name not in FIXED}


# the paper's figures of one case's files (Fig. 5: the combined case's forward COM of both controllers)
PAPER_FIGURES = {"lateral": ("Fig. 2", "roll"), "forward": ("Fig. 3", "pitch"), "combined": ("Fig. 4", None)}


PARAMETERS = {p.name: p for p in cell.PARAMETERS}


def checked(name: str, value, where: str) -> float | int:
    """`value` as a float if it is a number within the bounds of parameter `name` (for a parameter with
    choices: the index of the named choice), else InputError."""
    p = PARAMETERS[name]
    if p.choices:
        if value not in p.choices:
            raise InputError(f"{where}: {name} must be one of {', '.join(map(repr, p.choices))}")
        return p.choices.index(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not p.low <= value <= p.high:
        raise InputError(f"{where}: {name} must be a number in [{p.low}, {p.high}] {p.unit}".rstrip())
    return float(value)


def parse_overrides(assignments: list[str] | None) -> tuple[dict, dict]:
    """--set K=V strings -> ({parameter name: float}, {"settings.KEY": value}): the parameters
    checked against `cell.PARAMETERS`, the settings left to `with_settings`."""
    settable = [name for name in PARAMETERS if name not in FIXED]
    overrides, settings = {}, {}
    for text in assignments or []:
        key, value = parse_assignment(text)
        if key.startswith(SETTINGS) and key != f"{SETTINGS}duration":
            settings[key] = value
            continue
        if key not in settable:
            raise InputError(f"--set {text}: {key!r} is not a cell parameter; valid names: {', '.join(settable)}"
                             + (" (dx, dy and controller have their own options)" if key in FIXED else "")
                             + (" (the episode length is --duration)" if key == f"{SETTINGS}duration" else ""))
        overrides[key] = checked(key, value, f"--set {text}")
    return overrides, settings


def with_settings(cfg: config.SweepConfig, assignments: dict) -> Settings:
    """The config's [settings] with --set settings.KEY=VALUE assignments applied, checked as a
    config's settings are (InputError naming the --set)."""
    return config.load({"settings": cfg.settings.model_dump()}, assignments).simulator_settings()


def _places(case_names: list[str] | None, dx, dy, cfg: config.SweepConfig) -> list[tuple[str, float, float, dict]]:
    """(label, dx, dy, the case's other parameters) of each case asked for: --case names of the
    config's cases (all: every one), or --dx/--dy."""
    if case_names is None:
        return [(f"dx{dx:g}_dy{dy:g}", dx, dy, {})]
    known = {c.name: c.values() for c in cfg.case}
    names = list(known) if "all" in case_names else list(dict.fromkeys(case_names))
    if not names:
        raise InputError(f"--case all: {cfg.source} has no [[case]]; add one there, or give --dx and --dy")
    for name in names:
        if name not in known:
            raise InputError(f"--case {name}: no such case in {cfg.source}; use one of {', '.join(known) or '(none)'}, or all")
    places = []
    for name in names:
        values = {k: v for k, v in known[name].items() if k != "controller"}  # the controllers are --controller's
        dx_, dy_ = float(values.pop("dx", 0.0)), float(values.pop("dy", 0.0))
        places.append((name, dx_, dy_, {k: checked(k, v, f"{cfg.source}: case {name!r}: {k}") for k, v in values.items()}))
    return places


def plan(args: argparse.Namespace) -> tuple[list[Case], pathlib.Path]:
    """Check every input and the out folder; writes nothing."""
    cfg = sweep_config(args.config or PAPER)
    places = _places(args.case, args.dx, args.dy, cfg)
    overrides, setting_sets = parse_overrides(args.set)
    settings = with_settings(cfg, setting_sets)
    duration = settings.duration if args.duration is None else args.duration
    if not duration > 0:
        raise InputError(f"--duration {duration}: must be positive [s]")
    controllers = tuple(dict.fromkeys(args.controller))  # in order, once each
    backend = resolve_backend(args.backend)
    settings = dataclasses.replace(settings, duration=duration, trace_every=TRACE_EVERY)
    try:
        settings.check()
    except ValueError as e:
        raise InputError(f"--duration {duration}: {e}") from None
    cases = [Case(label, checked("dx", dx, f"--dx {dx}"), checked("dy", dy, f"--dy {dy}"), controllers,
                  fixed_parameters(cfg) | own | overrides, backend, settings) for label, dx, dy, own in places]
    for case in cases:
        _check_start(case, f"--dx {case.dx:g} --dy {case.dy:g}" if args.case is None
                     else f"{cfg.source}: case {case.label!r} (dx {case.dx:g} m, dy {case.dy:g} m)")
    name = "paper" if args.case is not None and "all" in args.case else "_".join(c.label for c in cases)
    out = pathlib.Path(args.out if args.out is not None else f"results/run-{name}")
    run_output.check(out)
    return cases, out


def _check_start(case: Case, where: str) -> None:
    """InputError unless the case's initial posture is possible (initial_state.problem)."""
    lean = cell.LEANS[int(case.cell(case.controllers[0])["lean"])]
    found = initial_state.problem(case.dx, case.dy, lean == "upright")
    if found is not None:
        rigid = lean == "upright" and initial_state.problem(case.dx, case.dy, False) is None
        raise InputError(f"{where}, lean = {lean}: impossible initial posture: {found}; give a smaller displacement"
                         + (", or --set lean=rigid (which reaches it)" if rigid else ""))


def _episodes_cpu(job):
    from slidebal.sim.rollout_cpu import episodes_cpu

    cells_, settings = job
    return episodes_cpu(cells_, settings, keep_trace=True)


def simulate(cases: list[Case]) -> list[list[tuple[dict, dict]]]:
    """For each case, (metrics, trace fields as NumPy arrays) per controller in case.controllers
    order; every episode in one call (the cases share their backend and settings)."""
    cells = [case.cell(c) for case in cases for c in case.controllers]
    backend, settings = cases[0].backend, cases[0].settings
    if backend == "cpu":
        from slidebal.sim.rollout_cpu import groups, worker_count

        jobs = [(group, settings) for group in groups(cells, worker_count())]
        if len(jobs) == 1:
            results = _episodes_cpu(jobs[0])
        else:
            with slidebal.workers.pool(min(len(jobs), worker_count())) as pool:
                results = [episode for group in pool.map(_episodes_cpu, jobs) for episode in group]
        episodes = [(metrics, trace._asdict()) for metrics, trace in results]
    else:
        import jax

        from slidebal.sim.rollout_jax import rollout

        batch = {k: np.array([c[k] for c in cells], np.int32 if k in cell.CHOICES else np.float32) for k in cells[0]}
        metrics, trace = jax.device_get(rollout(batch, settings, keep_trace=True))
        episodes = [({k: np.asarray(metrics[k])[i].item() for k in METRICS},
                     {f: np.asarray(v)[i] for f, v in trace._asdict().items()}) for i in range(len(cells))]
    per_case = len(cases[0].controllers)
    return [episodes[i:i + per_case] for i in range(0, len(episodes), per_case)]


def trace_table(trace: dict) -> pd.DataFrame:
    """Trace fields ((T, ...) arrays) -> one column per scalar; see `slidebal.figures` for the names."""
    columns = {"t": trace["t"]}  # [s]
    columns |= {f"com_{a}": trace["com"][:, i] for i, a in enumerate("xyz")}  # [m] plant COM
    columns |= {f"cop_{a}": trace["cop"][:, i] for i, a in enumerate("xy")}  # [m] plant centre of pressure
    columns |= {f"fri_{a}": trace["fri"][:, i] for i, a in enumerate("xy")}  # [m] controller's predicted FRI
    columns["fz_model"] = trace["fz"]  # [N] the ground force on the welded foot that prediction divides by
    for field in ("yddot_des", "ycont", "slack", "y"):  # [m/s^2 | rad/s^2], y [m | rad]
        columns |= {f"{field}_{name}": trace[field][:, i] for i, name in enumerate(NAMES)}
    columns |= {f"tau_{j.name}": trace["tau"][:, i] for i, j in enumerate(JOINTS)}  # [N m]
    columns |= {f"qpos_{name}": trace["qpos"][:, i] for i, name in enumerate(QPOS_NAMES)}
    return pd.DataFrame(columns)


def until_fall(table: pd.DataFrame, fall_time: float) -> pd.DataFrame:
    """The trace up to FALL_TAIL after a fall (all of it without one): what follows is a body
    tumbling on the floor, whose accelerations would set the panels' scale."""
    return table if not np.isfinite(fall_time) else table[table.t <= fall_time + FALL_TAIL]


def draw(case: Case, tables: dict[str, pd.DataFrame], qpos: dict[str, np.ndarray], out: pathlib.Path,
         fall_times: dict[str, float]):
    """The panels of every controller, each cut FALL_TAIL after its fall (fall_times: controller ->
    [s], NaN if none); returns (written paths, notes)."""
    p = BipedParams()
    polygon = p.support_polygon()
    paths, notes = [], []
    tables = {c: until_fall(table, fall_times[c]) for c, table in tables.items()}
    for controller, table in tables.items():
        fell = f" (fell at {fall_times[controller]:.3g} s)" if np.isfinite(fall_times[controller]) else ""
        title = f"{case.label}, {controller}{fell}"
        fri_polygon = p.support_polygon(case.cell(controller)["polygon_margin"] if controller == "sliding" else 0.0)
        paths += [figures.com_fri(table, polygon, title, out / f"{controller}_com_fri.png"),
                  figures.com_acceleration(table, fri_polygon, title, out / f"{controller}_com_acceleration.png"),
                  figures.body_angles(table, title, out / f"{controller}_body_angles.png")]
        strip, note = figures.film_strip(table.t.to_numpy(), qpos[controller][:len(table)], title, out / f"{controller}_film.png")
        paths += [strip] if strip else []
        notes += [note] if note and note not in notes else []
    if len(tables) > 1:
        paths.append(figures.forward_com(tables, polygon, case.label, out / "forward_com.png"))
    return paths, notes


def _readme(case: Case, command_line, paths, notes) -> str:
    lines = [f"# slidebal run: {case.label}", "",
             f"Command: `{' '.join(command_line or ['slidebal', 'run'])}`", "",
             f"- dx = {case.dx} m, dy = {case.dy} m; controllers: {', '.join(case.controllers)}",
             f"- backend: {case.backend}; duration {case.settings.duration} s, plant step {case.settings.sim_dt} s, "
             f"a trace sample every {case.settings.trace_every} steps",
             f"- overrides (--config, --set): {case.overrides or 'none'}", "",
             "Files: summary.csv (one row per controller), " + ", ".join(f"trace_{c}.csv" for c in case.controllers)
             + ", " + ", ".join(p.name for p in paths)]
    lines += ["", "Notes:", *(f"- {n}" for n in notes)] if notes else []
    return "\n".join(lines) + "\n"


def _paper_index(cases: list[Case], command_line) -> str:
    """The README.md of a run of several cases: which file shows which of the paper's figures."""
    lines = ["# slidebal run: " + ", ".join(c.label for c in cases), "",
             f"Command: `{' '.join(command_line or ['slidebal', 'run'])}`", "",
             "One folder per case, each with its own README.md, summary.csv and traces."]
    figures_of = []
    for case in cases:
        if case.label in PAPER_FIGURES and "sliding" in case.controllers:
            figure, angle = PAPER_FIGURES[case.label]
            panels = [f"A {case.label}/sliding_film.png", f"B{'-C' if angle is None else ''} {case.label}/sliding_com_fri.png"]
            panels += [] if angle is None else [f"C {case.label}/sliding_com_acceleration.png",
                                                f"D ({angle}) {case.label}/sliding_body_angles.png"]
            figures_of.append(f"- {figure}: " + "; ".join(panels))
        if case.label == "combined" and len(case.controllers) > 1:
            figures_of.append("- Fig. 5: combined/forward_com.png")
    lines += ["", "The paper's figures (the film strips where an OpenGL backend rendered them):", *figures_of] if figures_of else []
    return "\n".join(lines) + "\n"


def write(case: Case, results: list[tuple[dict, dict]], out: pathlib.Path, command_line) -> None:
    """One case's files into `out` (module docstring), and its summary printed."""
    out.mkdir(parents=True, exist_ok=True)
    tables, qpos, rows = {}, {}, []
    for controller, (metrics, trace) in zip(case.controllers, results):
        tables[controller] = trace_table(trace)
        tables[controller].to_csv(out / f"trace_{controller}.csv", index=False)
        qpos[controller] = trace["qpos"]
        rows.append({"controller": controller, **{k: metrics[k] for k in METRICS},
                     "outcome": outcome_name(metrics["outcome"], metrics["fall_cause"]),
                     "dx": case.dx, "dy": case.dy, "backend": case.backend, "duration": case.settings.duration})
    summary = pd.DataFrame(rows)
    summary.to_csv(out / "summary.csv", index=False)
    paths, notes = draw(case, tables, qpos, out, {r["controller"]: float(r["fall_time"]) for r in rows})
    (out / "README.md").write_text(_readme(case, command_line, paths, notes))
    for note in notes:
        print(f"note: {note}")
    columns = ["controller", "success", "outcome", "fall_time", "settle_time", "slack_time",
               "min_fri_margin", "min_leg_distance", "max_foot_slip", "final_com_error"]
    shown = summary[columns]
    print(f"{case.label}:")
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


def main(args: argparse.Namespace) -> int:
    cases, out = plan(args)
    first = cases[0]
    print(f"slidebal run {', '.join(c.label for c in cases)}: {', '.join(first.controllers)} on {first.backend}, "
          f"{first.settings.duration} s episodes", flush=True)
    command_line = getattr(args, "command_line", None)
    results = simulate(cases)

    def write_all(folder: pathlib.Path):
        for case, episodes in zip(cases, results):
            write(case, episodes, folder if len(cases) == 1 else folder / case.label, command_line)
        if len(cases) > 1:
            (folder / "README.md").write_text(_paper_index(cases, command_line))

    run_output.replace(out, write_all, command_line or ["slidebal", "run"])
    print(f"wrote {out}")
    return 0
