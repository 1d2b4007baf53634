"""How large a sweep may be: its cells and episode steps, counted from the config before any cell
is built, and its estimated run time; over a limit (`[limits]` in the config, `--set limits.KEY=N`)
the sweep is refused with the numbers."""

from __future__ import annotations

import math

from slidebal.config import SweepConfig


def check_size(cfg: SweepConfig) -> None:
    """InputError if the sweep's cells or an episode's plant steps exceed cfg.limits."""
    cells = cfg.cell_count()
    if cells > cfg.limits.cells:
        factors = ([f"{len(cfg.case)} cases"] if cfg.case else []) + (
            [f"{cfg.sample.count:,} samples"] if cfg.sample else []) + [f"{name} {n:,}" for name, n in cfg.sizes().items()]
        raise cfg.fail("limits.cells", f"the sweep has {cells:,} cells ({' x '.join(factors)}), more than "
                       f"limits.cells = {cfg.limits.cells:,}; make it smaller, or raise the limit: --set limits.cells={cells}")
    s = cfg.simulator_settings()
    if s.plant_steps > cfg.limits.steps_per_cell:
        raise cfg.fail("limits.steps_per_cell", f"an episode of {s.duration:g} s at sim_dt {s.sim_dt:g} s is "
                       f"{s.plant_steps:,} plant steps, more than limits.steps_per_cell = {cfg.limits.steps_per_cell:,}; "
                       f"shorten settings.duration or lengthen settings.sim_dt, or raise the limit: "
                       f"--set limits.steps_per_cell={s.plant_steps}")


def check_time(cfg: SweepConfig, seconds: float | None) -> None:
    """InputError if the estimated run time `seconds` (None: not known) exceeds cfg.limits.hours."""
    if seconds is not None and seconds > cfg.limits.hours * 3600:
        hours = seconds / 3600
        raise cfg.fail("limits.hours", f"the sweep would take about {hours:,.1f} h on this machine (from its "
                       f"earlier runs), more than limits.hours = {cfg.limits.hours:g}; make it smaller, or raise "
                       f"the limit: --set limits.hours={math.ceil(hours)}")
