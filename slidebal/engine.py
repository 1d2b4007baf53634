"""The sweep engine: config -> cells -> fixed-size batches -> simulator -> result store -> report.

`plan` validates everything (config, parameter values, output folder, resumability) and writes
nothing; `execute` runs the cells not stored yet, batch by batch, on the local devices or a Ray
cluster, storing each finished batch at once, then consolidates cells.csv/.parquet and the report.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
import json
import pathlib
import statistics
import subprocess
import sys
import time
from typing import Any, Iterable, Iterator, Mapping

import numpy as np
import pandas as pd

import slidebal
from slidebal import devices, grid, limits, plants, progress
from slidebal.config import SweepConfig, check, load
from slidebal.errors import InputError
from slidebal.simulator import CORE_METRICS, Settings, Simulator
from slidebal.store import DAMAGED, ResultStore, check_writable, origin_text

SHOWN = 20  # cells a dry run lists
VERSIONS = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "qpsolvers", "clarabel")

# One batch's results: the batch, metric name -> (n,) array for its real cells, the backend that ran it.
Result = tuple[grid.Batch, dict[str, np.ndarray], str]


@dataclasses.dataclass(frozen=True)
class Plan:
    """A validated sweep, ready to run; nothing has been written yet. Its cells are built when
    first asked for: a dry run into a folder that stores none only counts them."""

    config: SweepConfig
    simulator: Simulator
    backend: str  # resolved: jax | cpu
    batch_size: int  # config.batch_size, at most simulator.max_batch, rounded up to a multiple of the local device count
    store: ResultStore
    restart: bool = False  # delete the stored cells first
    repair: bool = False  # move damaged parts aside first

    @functools.cached_property
    def cells(self) -> pd.DataFrame:
        """Every cell of the sweep (grid.expand's columns)."""
        return grid.expand(self.config, self.simulator.parameters)

    @functools.cached_property
    def stored(self) -> list[str]:
        """Ids of the stored cells the run reuses (none with restart); InputError for a folder that
        holds damaged parts (without repair) or another sweep's. execute reads them again under the lock."""
        return [] if self.restart else _reusable(self)[0]

    @functools.cached_property
    def todo(self) -> pd.DataFrame:
        """The cells not stored yet."""
        return self.cells[~self.cells["cell_id"].isin(self.stored)]

    @property
    def todo_count(self) -> int:
        """How many cells are not stored yet; counted without building them where none is stored."""
        return len(self.todo) if self.stored else self.config.cell_count()

    @property
    def steps_per_cell(self) -> int:
        """Plant steps an episode simulates."""
        return self.config.simulator_settings().plant_steps

    @property
    def origin(self) -> str:
        """store.origin_text of what determines this sweep's rows besides the cells' parameters."""
        settings = self.config.settings.model_dump(mode="json")
        return origin_text({"plant": self.config.plant, "backend": self.backend, "settings": settings,
                            "slidebal": slidebal.__version__})

    @property
    def estimate_s(self) -> float | None:
        """Seconds the cells to run would take on this machine, from its earlier runs (None: none yet)."""
        return progress.estimate(progress.machine_key(self.config.plant, self.backend), self.todo_count * self.steps_per_cell)


def plan(config: str | pathlib.Path | Mapping, overrides: Mapping[str, Any] = {}, restart: bool = False,
         repair: bool = False, dry_run: bool = False) -> Plan:
    """Validate a config and its output folder; raises InputError on bad input, writes nothing.
    restart: the stored cells are deleted before the run; repair: damaged parts are moved aside;
    dry_run: the cells are not built (but to count the stored ones among them)."""
    cfg = load(config, overrides)
    limits.check_size(cfg)
    simulator = plants.get_simulator(cfg.plant, cfg.backend)
    missing = set(CORE_METRICS) - set(simulator.metrics)
    if missing:
        raise RuntimeError(f"simulator {simulator.name!r} lacks the core metrics {sorted(missing)}")
    check(cfg, simulator.parameters, cfg.plant)
    check_writable(cfg.out_dir)
    batch_size = grid.round_up(min(cfg.batch_size, simulator.max_batch or cfg.batch_size), devices.device_count())
    planned = Plan(cfg, simulator, plants.resolve_backend(cfg.backend), batch_size, ResultStore(cfg.out_dir),
                   restart, repair)
    if not dry_run:
        len(planned.todo)  # the cells built (two alike refused) and the folder's checked, before anything is written
    limits.check_time(cfg, planned.estimate_s)
    return planned


def _reusable(plan: Plan) -> tuple[list[str], list[pathlib.Path]]:
    """The ids of the stored cells the run reuses, and the damaged parts to set aside (with
    plan.repair; without it a damaged part is an InputError, as is a part of another origin)."""
    contents = plan.store.contents()
    if contents.damaged and not plan.repair:
        path, problem = next(iter(contents.damaged.items()))
        others = f" (and {len(contents.damaged) - 1} more parts)" if len(contents.damaged) > 1 else ""
        raise InputError(f"{path}: damaged, {problem}{others}; rerun with --repair to move damaged parts to "
                         f"{plan.store.folder / DAMAGED} and run their cells again")
    now = json.loads(plan.origin)
    for path, stored in contents.origins.items():
        if stored is None or stored["hash"] != now["hash"]:
            raise InputError(f"{plan.store.folder}: holds cells of another sweep ({path.name}: {_difference(stored, now)}); "
                             f"choose another --out folder, or rerun with --restart to delete its cells and start over")
    return list(contents.ids), list(contents.damaged)


def _difference(stored: dict | None, now: dict) -> str:
    """How a part's origin record differs from this run's, e.g. 'settings.duration was 1.0, now 2.0'."""
    if stored is None:
        return "stored without its origin, by an older slidebal"
    was, new = _flat(stored["origin"]), _flat(now["origin"])
    return ", ".join(f"{k} was {was.get(k)}, now {new.get(k)}" for k in sorted(set(was) | set(new))
                     if was.get(k) != new.get(k)) or "its origin's hash differs"


def _flat(origin: dict) -> dict:
    """{'settings': {'duration': 1.0}, ...} -> {'settings.duration': 1.0, ...}"""
    flat = {}
    for key, value in origin.items():
        flat |= {f"{key}.{k}": v for k, v in value.items()} if isinstance(value, dict) else {key: value}
    return flat


def run_sweep(
    config: str | pathlib.Path | Mapping,
    *,
    ray_address: str | None = None,
    progress_bar: bool = True,
    report: bool = True,
    command: list[str] | None = None,
    restart: bool = False,
    repair: bool = False,
    **overrides: Any,
) -> pd.DataFrame:
    """Run (or resume) a sweep and return its cells. Overrides are dotted config keys -> values."""
    return execute(plan(config, overrides, restart, repair), ray_address, progress_bar, report, command)


def execute(
    plan: Plan,
    ray_address: str | None = None,
    progress_bar: bool = True,
    report: bool = True,
    command: list[str] | None = None,
) -> pd.DataFrame:
    """Run the plan's remaining cells; returns all cells, with df.attrs['timing'] of this run.
    Which cells remain is decided again under the folder's lock: another run may have stored some
    since `plan`."""
    settings = plan.config.simulator_settings()
    if ray_address:  # refused before the folder is made
        from slidebal.ray_backend import require_ray

        require_ray()
    with plan.store.writing() as store:
        if plan.restart:
            store.clear()
        reused, damaged = _reusable(plan)
        store.set_aside(damaged)
        todo = plan.cells[~plan.cells["cell_id"].isin(reused)]
        batches = grid.batches(todo, plan.simulator.parameters, plan.batch_size)
        if ray_address:
            from slidebal.ray_backend import run_on_ray

            results = run_on_ray(ray_address, plan.config.plant, plan.config.backend, settings, batches)
        else:
            results = run_local(plan.simulator, plan.backend, settings, batches)
        resolved = provenance(plan, command)
        store.write_resolved(resolved)
        stored = _store_all(plan, len(todo), store, results, progress_bar)
        timing = _timing(len(todo), stored, sequential=not ray_address)
        cells = store.consolidate(plan.cells["cell_id"])
        store.write_resolved(resolved | {"timing": timing})
    if timing["compile_s"] is not None:
        key = progress.machine_key(plan.config.plant, plan.backend)
        progress.remember(key, len(todo) * plan.steps_per_cell, timing["wall_s"], timing["compile_s"])
    if report:
        from slidebal.report import build_report

        build_report(plan.store.folder)
    cells.attrs["timing"] = timing
    return cells


def run_batch(simulator: Simulator, arrays: Mapping[str, np.ndarray], settings: Settings) -> dict[str, np.ndarray]:
    """One simulator call on (n,) arrays, padded to a multiple of the local device count."""
    n = len(next(iter(arrays.values())))
    metrics = simulator.run(grid.pad(arrays, grid.round_up(n, devices.device_count())), settings)
    missing = set(simulator.metrics) - set(metrics)
    if missing:
        raise RuntimeError(f"simulator {simulator.name!r} did not return the metrics {sorted(missing)}")
    return {name: np.asarray(metrics[name])[:n] for name in simulator.metrics}


def run_local(simulator: Simulator, backend: str, settings: Settings, batches: Iterable[grid.Batch]) -> Iterator[Result]:
    for batch in batches:
        yield batch, run_batch(simulator, batch.arrays, settings), backend


def rows(result: Result) -> pd.DataFrame:
    """The stored rows of a batch: its real cells (padding dropped), their metrics, the backend."""
    batch, metrics, backend = result
    n = len(batch.cells)
    metric_columns = pd.DataFrame({name: values[:n] for name, values in metrics.items()})
    table = pd.concat([batch.cells.reset_index(drop=True), metric_columns], axis=1)
    return table.assign(backend=backend)


def _store_all(plan: Plan, todo: int, store: ResultStore, results: Iterable[Result], progress_bar: bool) -> list[tuple[float, tuple]]:
    """Store each batch (of the `todo` cells to run) as it finishes; returns, per stored batch, the
    seconds [s] since the one before and its choices (grid.Batch.choices)."""
    stored = []
    last = time.perf_counter()
    with progress.bar(len(plan.cells), len(plan.cells) - todo, plan.config.name, progress_bar) as shown:
        for result in results:
            store.write_batch(rows(result), plan.origin)
            now = time.perf_counter()
            stored.append((now - last, result[0].choices))
            last = now
            shown.update(len(result[0].cells))
    return stored


def _timing(cells: int, stored: list[tuple[float, tuple]], sequential: bool) -> dict:
    """cells run, wall time [s], rate [cells/s], and (for sequential batches) the first batch's extra
    time over the median later batch, i.e. compilation [s]: over the later batches of the same
    choices where there are some (a batch of static-controller cells runs faster than one of
    sliding ones), else over all later ones (then an upper bound); 0 where the first batch was the
    quicker (on the cpu backend episodes that fall early make batches differ more than compiling)."""
    seconds = [s for s, _ in stored]
    wall = sum(seconds)
    alike = [s for s, choices in stored[1:] if choices == stored[0][1]] or seconds[1:]
    compile_s = max(0.0, seconds[0] - statistics.median(alike)) if sequential and alike else None
    rate = cells / wall if wall > 0 else None
    return {"cells": cells, "batches": len(seconds), "wall_s": wall, "rate": rate, "compile_s": compile_s}


def provenance(plan: Plan, command: list[str] | None) -> dict:
    """What a results folder records about how it was made."""
    return {
        "config": plan.config.model_dump(mode="json", exclude_none=True),
        "source": plan.config.source,
        "overridden": list(plan.config.overridden),
        "backend": plan.backend,
        "cells": len(plan.cells),
        "parameters": [dataclasses.asdict(p) for p in plan.simulator.parameters],
        "metrics": list(plan.simulator.metrics),
        "versions": {"slidebal": slidebal.__version__} | {name: _version(name) for name in VERSIONS},
        "devices": devices.describe(),
        "git_commit": _git_commit(),
        "command": command if command is not None else sys.argv,
    }


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _git_commit() -> str:
    """The checkout's HEAD, '+dirty' if files differ from it; 'unknown' outside a git checkout."""
    here = pathlib.Path(slidebal.__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=here, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def readable(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.1f} s"
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def describe(plan: Plan) -> str:
    """The --dry-run report: cells, batches, devices and a time estimate."""
    cfg, n_cells, n_todo, s = plan.config, plan.config.cell_count(), plan.todo_count, plan.config.settings
    n_batches = grid.round_up(n_todo, plan.batch_size) // plan.batch_size
    axes = ", ".join(f"{name} x{n}" for name, n in cfg.sizes().items()) or "none"
    crossed = ""  # what the grid is crossed with: cases, sampled settings
    if cfg.case:
        crossed += f"{len(cfg.case)} cases ({', '.join(c.name for c in cfg.case)}) x "
    if cfg.sample:
        crossed += f"{cfg.sample.count} sampled settings of {', '.join(cfg.sample.spans())} (seed {cfg.sample.seed}) x "
    seconds = plan.estimate_s
    estimate = (
        f"~{readable(seconds)} on this machine (from its earlier runs)"
        if seconds is not None
        else f"unknown: no {cfg.plant}/{plan.backend} run measured on this machine yet (slidebal bench sweep measures one)"
    )
    shown = grid.first(cfg, plan.simulator.parameters, SHOWN)
    table = shown.to_string(line_width=160) + (f"\n... and {n_cells - SHOWN} more cells" if n_cells > SHOWN else "")
    return "\n".join(
        [
            f"sweep {cfg.name}: plant {cfg.plant}, backend {plan.backend}, output {cfg.out_dir}",
            f"cells: {n_cells} = {crossed}grid {axes}; {n_cells - n_todo} already stored, {n_todo} to run",
            f"batches: {n_batches} of {plan.batch_size} cells ({n_batches * plan.batch_size - n_todo} padding rows)",
            f"devices: {', '.join(devices.describe())}",
            f"steps: {plan.steps_per_cell} plant steps per cell ({cfg.settings.duration} s: "
            f"{plan.steps_per_cell // s.control_every} control steps of {s.control_every} at {s.sim_dt} s)",
            f"time estimate: {estimate}",
            table,
        ]
    )
