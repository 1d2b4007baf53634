"""`slidebal tune CONFIG`: a controller's parameters optimized for its basin on training displacements.

Optuna (CMA-ES, or TPE) proposes the settings; per generation the whole population is asked at
once and scored as one batched sweep through the engine's simulator (every parameter traced: one
compiled program), together with the held-out displacements of the best setting so far, then told.

Score of a setting (maximized): with n = training points x model-error variants cells, s of them
successes (quiet standing, `success`) and t the mean over the n cells of settle_time / duration
(1 for a cell that did not succeed), score = (s - t / 2) / n: the basin measure s / n, ties broken
towards settling sooner, an extra success always counting more than any settle time.

Resume and determinism. The study lives in the output folder (Optuna's JournalStorage file
study.journal). Generation g is trials g * population .. (g + 1) * population - 1. The first
generation is drawn here (uniform in the spans, seeded from (seed, trial number)); each later
trial is sampled by a sampler made for it alone, seeded from (seed, trial number), which reads
only the study's stored trials and draws all the trial's parameters at once: so trial k is the
same whether the run went straight through or was killed and restarted, even inside its ask. A
restart asks what its generation still lacks and evaluates every trial asked but not told (its
parameters are stored; the simulation is deterministic), so it tells what the uninterrupted run
would have told. The held-out points are evaluated for the best trial among the
generations before (the best of generation g is scored on them in generation g + 1's sweep; the
last best, in the closing sweep of best.toml into best/).

Outputs (the folder): study.journal, trials.csv/.parquet (a row per trial: its parameters, training
score and success rate, held-out success rate where evaluated), curve.csv (per generation the best
trial so far, its training score and held-out success rate), best.toml (a sweep config of the best
setting over the held-out grid), best/ (that sweep run), report.html with curve.png.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import sys
import warnings
from typing import Any, Mapping

import numpy as np
import pandas as pd

from slidebal import devices, engine, grid, plants, progress, store
from slidebal.config import DECIMALS, Range, Span
from slidebal.errors import InputError, first_line
from slidebal.simulator import Simulator, follow
from slidebal.tune_config import ERROR_SUFFIX, MAP, TuneConfig, check, load

STUDY = "study.journal"  # Optuna's JournalStorage file
STUDY_NAME = "tune"
ORIGIN = "origin"  # study user attribute: TuneConfig.origin() of the run that created it
HELD_OUT = "held_out:{}"  # study user attribute per trial number: its held-out success rate
TRIALS = "trials"  # trials.csv, trials.parquet
CURVE = "curve.csv"
BEST = "best.toml"
BEST_SWEEP = "best"  # the folder best.toml is swept into
RESOLVED = "config.resolved.json"  # the resolved config, backend, devices, command
MADE = (STUDY, RESOLVED, f"{TRIALS}.csv", f"{TRIALS}.parquet", CURVE, BEST, BEST_SWEEP, "report.html", "curve.png")


@dataclasses.dataclass(frozen=True)
class Tuning:
    """A validated tuning run; nothing has been written yet."""

    config: TuneConfig
    simulator: Simulator
    backend: str  # resolved: jax | cpu
    batch_size: int  # cells per simulator call: batch_size, at most a generation's cells, a multiple of the local device count
    spans: dict[str, Span]  # the tuned parameters -> their spans
    restart: bool = False  # delete the folder's study and outputs first

    @property
    def folder(self) -> pathlib.Path:
        return self.config.out_dir

    @property
    def error_names(self) -> list[str]:
        """The plant's model-error parameters (each variant sets them all)."""
        return [p.name for p in self.simulator.parameters if p.name.endswith(ERROR_SUFFIX)]

    def cell_counts(self) -> tuple[int, int]:
        """Cells a generation sweeps: (training: population x points x variants, held-out: points x variants)."""
        c = self.config
        variants = len(c.model_error)
        return c.population * len(c.train.values()) * variants, len(c.held_out_points()) * variants


def plan(config: str | pathlib.Path | Mapping, overrides: Mapping[str, Any] = {}, restart: bool = False) -> Tuning:
    """Validate a tune config and its output folder; raises InputError on bad input, writes nothing."""
    cfg = load(config, overrides)
    simulator = plants.get_simulator(cfg.plant, cfg.backend)
    check(cfg, simulator.parameters, simulator.tunable, cfg.plant)
    if cfg.held_out.points is not None:
        raise cfg.fail("held_out", "must be a dx x dy grid (the best setting's basin is mapped over it); "
                                   "give dx and dy instead of points")
    store.check_writable(cfg.out_dir)
    tuning = Tuning(cfg, simulator, plants.resolve_backend(cfg.backend), 0, cfg.searched(simulator.tunable[cfg.controller]),
                    restart)
    largest = min(cfg.batch_size, simulator.max_batch or cfg.batch_size, sum(tuning.cell_counts()))
    tuning = dataclasses.replace(tuning, batch_size=grid.round_up(largest, devices.device_count()))
    journal = tuning.folder / STUDY
    if not restart and journal.exists() and journal.stat().st_size:
        _check_journal(journal)
        try:
            _check_origin(tuning, _study(tuning))
        except KeyError:  # no study in it yet (a run killed as it began): the run makes it
            pass
    return tuning


def _check_journal(path: pathlib.Path) -> None:
    """InputError unless every whole line of the journal is JSON (a part line at its end is a
    killed run's unfinished write, which the run cuts off)."""
    for number, line in enumerate(path.read_bytes().splitlines(keepends=True), start=1):
        try:
            json.loads(line)
        except ValueError as e:
            if line.endswith(b"\n"):
                raise InputError(f"{path}: line {number} is not an Optuna journal's ({first_line(e)}); rerun with "
                                 "--restart to delete it and start over, or choose another --out folder") from None


def _origin(tuning: Tuning) -> dict:
    return tuning.config.origin() | {"backend": tuning.backend}


def _check_origin(tuning: Tuning, study) -> None:
    stored, now = study.user_attrs.get(ORIGIN), _origin(tuning)
    if stored is not None and stored != now:  # None: killed before it was stored; the run stores it
        changed = sorted(k for k in set(stored or {}) | set(now) if (stored or {}).get(k) != now.get(k))
        raise InputError(f"{tuning.folder / STUDY}: holds a study of another tune config (differs in "
                         f"{', '.join(changed) or 'its origin'}); choose another --out folder, or rerun with "
                         "--restart to delete it and start over (generations may grow: the study goes on)")


def _study(tuning: Tuning, create: bool = False):
    """The folder's study; create: made where there is none (without it only read: Optuna's
    create_study appends to the journal even where it then finds the study)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(tuning.folder / STUDY)))
    if create:
        return optuna.create_study(study_name=STUDY_NAME, storage=storage, direction="maximize", load_if_exists=True)
    return optuna.load_study(study_name=STUDY_NAME, storage=storage)


def _drop_part_line(path: pathlib.Path) -> None:
    """Cut a part line off the end of the journal: a run killed while appending leaves one (a write
    never finished, so never acted on), which Optuna skips when reading but the next append would
    run into."""
    if path.exists():
        journal = path.read_bytes()
        if journal and not journal.endswith(b"\n"):
            with open(path, "r+b") as f:
                f.truncate(journal.rfind(b"\n") + 1)


def _sampler(config: TuneConfig, number: int):
    """The sampler of trial `number` alone, seeded from (seed, number): CMA-ES with the population as
    its population size (its state restored from the stored trials), or multivariate TPE. Both
    sample every parameter of a trial at once (relative sampling), so a trial whose ask was cut
    short is completed with the values it would have had."""
    import optuna

    seed = int(np.random.SeedSequence([config.seed, number]).generate_state(1)[0])
    if config.sampler == "tpe":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # multivariate
            return optuna.samplers.TPESampler(seed=seed, n_startup_trials=config.population, multivariate=True)
    return optuna.samplers.CmaEsSampler(seed=seed, popsize=config.population, n_startup_trials=0,
                                        independent_sampler=optuna.samplers.RandomSampler(seed=seed),
                                        warn_independent_sampling=False)


def _first_draw(tuning: Tuning, number: int) -> dict[str, float]:
    """A first-generation trial's parameters: uniform in each span (in log for log spans), seeded
    from (seed, number). The first generation is drawn here, not by the sampler: CMA-ES needs told
    trials to know the search space, and these draws are the same whatever was stored before."""
    u = np.random.default_rng([tuning.config.seed, number]).random(len(tuning.spans))  # (d,) in [0, 1)
    return {name: float(np.clip(span.values(u[k]), span.low, span.high)) for k, (name, span) in enumerate(tuning.spans.items())}


def _ask(study, tuning: Tuning, generation: int) -> list:
    """The generation's trials (FrozenTrial, in number order), each with all its parameters: those
    asked whole before, one whose ask a kill cut short completed, then new ones asked."""
    import optuna

    population = tuning.config.population
    first = generation * population
    for number in range(first, first + population):
        stored = study.get_trials(deepcopy=False)
        if number < len(stored) and set(stored[number].params) == set(tuning.spans):
            continue
        if number > len(stored):
            raise RuntimeError(f"{tuning.folder / STUDY}: trial {number} would be asked for generation {generation} "
                               f"of a study of {len(stored)} trials; the study was changed by hand")
        study.sampler = _sampler(tuning.config, number)
        if number == len(stored) and generation == 0:
            study.enqueue_trial(_first_draw(tuning, number))
        if number < len(stored) and stored[number].state == optuna.trial.TrialState.RUNNING:
            trial = optuna.trial.Trial(study, stored[number]._trial_id)  # its ask was cut short
            for name, span in tuning.spans.items():
                trial.suggest_float(name, span.low, span.high, log=span.log)
        else:  # a new trial, or the one enqueued before a kill (WAITING), which ask takes first
            study.ask({name: optuna.distributions.FloatDistribution(span.low, span.high, log=span.log)
                       for name, span in tuning.spans.items()})
    return study.get_trials(deepcopy=False)[first:first + population]


def setting(trial) -> dict[str, float]:
    """A trial's parameter values, rounded as cells round them (grid.cell_id): what is simulated."""
    return {name: round(float(value), DECIMALS) for name, value in trial.params.items()}


def _cells(tuning: Tuning, settings: list[dict[str, float]], points: list[tuple[float, float]]) -> pd.DataFrame:
    """The cells of `settings` x model-error variants x `points`, grid.expand's columns plus
    `setting` (index into settings); the tuned, fixed and set names lead their followers (com_kp_y
    follows a tuned com_kp where it is not tuned itself, as in a sweep)."""
    c, parameters = tuning.config, tuning.simulator.parameters
    base = grid.defaults(parameters) | {"controller": c.controller} | c.fixed
    rows = []
    for index, values in enumerate(settings):
        for error in c.model_error:
            for dx, dy in points:
                cell = base | values | dict.fromkeys(tuning.error_names, error) | {MAP[0]: dx, MAP[1]: dy}
                given = {*values, *c.fixed, *tuning.error_names, *MAP, "controller"}
                cell = follow(cell, given, parameters)
                rows.append({"cell_id": grid.cell_id(cell), "setting": index, **cell})
    return pd.DataFrame(rows)


def _sweep(tuning: Tuning, cells: pd.DataFrame) -> pd.DataFrame:
    """The cells run in fixed-size batches (one compiled program), with their metrics."""
    batches = grid.batches(cells, tuning.simulator.parameters, tuning.batch_size)
    settings = tuning.config.simulator_settings()
    results = engine.run_local(tuning.simulator, tuning.backend, settings, batches)
    return pd.concat([engine.rows(result) for result in results], ignore_index=True)


def score(success: np.ndarray, settle_time: np.ndarray, duration: float) -> float:
    """(s - t / 2) / n of n cells' success (bool) and settle_time [s] (NaN unless successful): the
    success rate, ties broken towards settling sooner (module docstring)."""
    success = np.asarray(success, bool)
    late = np.where(success, np.asarray(settle_time, float) / duration, 1.0)
    return float((success.sum() - 0.5 * late.mean()) / len(success))


def _best_before(study, tuning: Tuning, generation: int):
    """The best told trial of the generations before `generation` (highest score, then lowest number), or None."""
    import optuna

    told = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if t.number < generation * tuning.config.population]
    return max(told, key=lambda t: (t.value, -t.number), default=None)


def _held_out(study, number: int) -> float | None:
    return study.user_attrs.get(HELD_OUT.format(number))


def _generation(study, tuning: Tuning, generation: int) -> None:
    """Ask what the generation lacks, sweep its untold trials on the training points and the best
    earlier trial on the held-out ones (if not yet), store that held-out rate, tell the trials."""
    import optuna

    trials = _ask(study, tuning, generation)
    todo = [t for t in trials if t.state != optuna.trial.TrialState.COMPLETE]
    best = _best_before(study, tuning, generation)
    check_best = best is not None and _held_out(study, best.number) is None
    if not todo and not check_best:
        return
    train = _cells(tuning, [setting(t) for t in todo], tuning.config.train.values())
    held_out = _cells(tuning, [setting(best)], tuning.config.held_out_points()) if check_best else train[:0]
    cells = _sweep(tuning, pd.concat([train.assign(part="train"), held_out.assign(part="held_out")], ignore_index=True))
    if check_best:
        study.set_user_attr(HELD_OUT.format(best.number), float(cells[cells["part"] == "held_out"]["success"].mean()))
    duration = tuning.config.settings.duration
    for index, trial in enumerate(todo):
        own = cells[(cells["part"] == "train") & (cells["setting"] == index)]
        optuna.trial.Trial(study, trial._trial_id).set_user_attr("train_success", float(own["success"].mean()))
        study.tell(trial.number, score(own["success"], own["settle_time"], duration))


def trials_table(study, tuning: Tuning) -> pd.DataFrame:
    """A row per told trial of the config's generations: number, generation, its parameters, train_score, train_success,
    held_out (its held-out success rate where evaluated, else NaN)."""
    import optuna

    population = tuning.config.population
    rows = [{"number": t.number, "generation": t.number // population, **setting(t), "train_score": t.value,
             "train_success": t.user_attrs["train_success"], "held_out": _held_out(study, t.number)}
            for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if t.number < tuning.config.generations * population]  # a study run longer before keeps its own
    return pd.DataFrame(rows).astype({"held_out": float})


def curve(trials: pd.DataFrame) -> pd.DataFrame:
    """Per generation the best trial so far (highest train_score, then lowest number): its number,
    train_score, train_success and held_out."""
    rows = []
    for generation in sorted(trials["generation"].unique()):
        so_far = trials[trials["generation"] <= generation]
        best = so_far.sort_values(["train_score", "number"], ascending=[False, True]).iloc[0]
        rows.append({"generation": generation, "best": int(best["number"]), "train_score": best["train_score"],
                     "train_success": best["train_success"], "held_out": best["held_out"]})
    return pd.DataFrame(rows)


def _toml_value(value) -> str:
    """A TOML literal of a number, string, list or Range."""
    if isinstance(value, Range):
        fields = value.model_dump(exclude_none=True)
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in fields.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def best_config(tuning: Tuning, best: pd.Series, number: int, trials: int) -> str:
    """best.toml: a sweep config of the best setting over the held-out grid and the model-error
    variants (a [[case]] each), the settings and fixed parameters of the tuning."""
    c = tuning.config
    head = [f"# The best setting of `slidebal tune {c.source}`: trial {number} of {trials} "
            f"(generation {int(best['generation'])}), training score {best['train_score']:.6g}, training success "
            f"{best['train_success']:.4g}.",
            f"# Its held-out grid (the training points in it are not held out); `slidebal sweep {BEST} --out "
            f"{BEST_SWEEP}` from the tuning's folder reruns {BEST_SWEEP}/.",
            f"name = {_toml_value(c.name + '_best')}", f"plant = {_toml_value(c.plant)}",
            f"backend = {_toml_value(tuning.backend)}", f"batch_size = {tuning.batch_size}", "", "[settings]"]
    head += [f"{k} = {_toml_value(v)}" for k, v in c.settings.model_dump().items()]
    head += ["", "[grid]", f"dx = {_toml_value(c.held_out.dx)}", f"dy = {_toml_value(c.held_out.dy)}",
             f"controller = {_toml_value(c.controller)}"]
    head += [f"{k} = {_toml_value(v)}" for k, v in c.fixed.items()]
    head += [f"{k} = {_toml_value(float(best[k]))}" for k in tuning.spans]
    if c.model_error != [1.0]:
        for error in c.model_error:
            head += ["", "[[case]]", f"name = {_toml_value(f'model_error_{error:g}')}"]
            head += [f"{k} = {_toml_value(error)}" for k in tuning.error_names]
    return "\n".join(head) + "\n"


def _line(study, tuning: Tuning, generation: int) -> str:
    """The progress line of a finished generation."""
    best = _best_before(study, tuning, generation + 1)
    earlier = _best_before(study, tuning, generation)
    held = "" if earlier is None else f"; held-out success of the best before it (trial {earlier.number}): " \
                                      f"{_held_out(study, earlier.number):.4f}"
    return (f"{tuning.config.name}: generation {generation + 1}/{tuning.config.generations}: best training score "
            f"{best.value:.4f} (trial {best.number}, success {best.user_attrs['train_success']:.4f}){held}")


def tune(tuning: Tuning, progress_lines: bool = True, command: list[str] | None = None) -> pathlib.Path:
    """Run (or resume) the tuning, write its outputs and report; returns report.html's path."""
    folder = tuning.folder
    with store.locked(folder, "tune"):
        if tuning.restart:
            for name in MADE:
                path = folder / name
                shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
        _drop_part_line(folder / STUDY)
        study = _study(tuning, create=True)
        if ORIGIN not in study.user_attrs:
            study.set_user_attr(ORIGIN, _origin(tuning))
        _check_origin(tuning, study)
        resolved = {"config": tuning.config.model_dump(mode="json"), "source": tuning.config.source,
                    "backend": tuning.backend, "devices": devices.describe(), "command": command or sys.argv}
        store.atomic_write(folder / RESOLVED, lambda p: p.write_text(json.dumps(resolved, indent=2)))
        for generation in range(tuning.config.generations):
            _generation(study, tuning, generation)
            if progress_lines:
                print(_line(study, tuning, generation), file=sys.stderr, flush=True)
        _close(study, tuning, progress_lines, command)
        from slidebal.tune_report import build_report

        return build_report(folder)


def _close(study, tuning: Tuning, progress_bar: bool, command: list[str] | None) -> None:
    """Write best.toml, sweep it into best/ (the last best's held-out rate, where not yet stored,
    from there), then the trials table and the curve."""
    folder = tuning.folder
    trials = trials_table(study, tuning)
    number = int(curve(trials).iloc[-1]["best"])
    text = best_config(tuning, trials.set_index("number").loc[number], number, len(trials))
    store.atomic_write(folder / BEST, lambda p: p.write_text(text))
    swept = engine.execute(engine.plan(folder / BEST, {"out": str(folder / BEST_SWEEP)}),
                           progress_bar=progress_bar, command=command)
    if _held_out(study, number) is None:
        held = set(tuning.config.held_out_points())
        inside = [(x, y) in held for x, y in zip(swept[MAP[0]], swept[MAP[1]])]
        study.set_user_attr(HELD_OUT.format(number), float(swept["success"][inside].mean()))
    trials = trials_table(study, tuning)
    store.atomic_write(folder / f"{TRIALS}.parquet", lambda p: trials.to_parquet(p, index=False))
    store.atomic_write(folder / f"{TRIALS}.csv", lambda p: trials.to_csv(p, index=False))
    store.atomic_write(folder / CURVE, lambda p: curve(trials).to_csv(p, index=False))


def describe(tuning: Tuning) -> str:
    """The --dry-run report: what is tuned, the cells per generation and a time estimate."""
    c = tuning.config
    train, held_out = tuning.cell_counts()
    per_generation = train + held_out
    total = train * c.generations + held_out * c.generations
    steps = c.simulator_settings().plant_steps
    seconds = progress.estimate(progress.machine_key(c.plant, tuning.backend), total * steps)
    estimate = (f"~{engine.readable(seconds)} on this machine (from its earlier sweeps), the closing sweep of "
                f"{BEST} not counted" if seconds is not None else
                f"unknown: no {c.plant}/{tuning.backend} run measured on this machine yet (slidebal bench sweep measures one)")
    spans = ", ".join(f"{k} [{s.low:g}, {s.high:g}]{' log' if s.log else ''}" for k, s in tuning.spans.items())
    batches = grid.round_up(per_generation, tuning.batch_size) // tuning.batch_size
    return "\n".join([
        f"tune {c.name}: plant {c.plant}, backend {tuning.backend}, controller {c.controller}, output {c.out_dir}",
        f"sampler {c.sampler} (seed {c.seed}): {c.generations} generations x {c.population} settings of "
        f"{len(tuning.spans)} parameters: {spans}",
        f"score: training points {len(c.train.values())} x model-error variants {c.model_error}; "
        f"held-out points {len(c.held_out_points())}",
        f"cells per generation: at most {per_generation} ({train} training + {held_out} held-out of the best so far), "
        f"in {batches} batches of {tuning.batch_size}; in all at most {total}",
        f"devices: {', '.join(devices.describe())}",
        f"steps: {steps} plant steps per cell ({c.settings.duration} s at {c.settings.sim_dt} s)",
        f"time estimate: {estimate}",
    ])
