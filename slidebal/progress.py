"""How fast a sweep goes: the progress bar on stderr, and measured rates for --dry-run estimates.

Rates are remembered per machine in <XDG_CACHE_HOME or ~/.cache>/slidebal/rates.json, keyed by
plant, backend and devices, as seconds per simulated cell-step (cells x duration / sim_dt) plus the
compile time of the first batch, so an estimate carries over between sweeps of any size.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys

import jax
from tqdm import tqdm

from slidebal import devices
from slidebal.store import atomic_write


def bar(total: int, done: int, name: str, enabled: bool = True) -> tqdm:
    """A bar of cells done out of `total` (starting at `done`), with cells/s and ETA."""
    return tqdm(total=total, initial=done, unit="cell", desc=name, file=sys.stderr, disable=not enabled)


def _rates_file() -> pathlib.Path:
    cache = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(cache) / "slidebal" / "rates.json"


def machine_key(plant: str, backend: str) -> str:
    kind = jax.local_devices()[0].device_kind
    return f"{plant}|{backend}|{devices.device_count()} x {kind}|{os.cpu_count()} cpus"


def _rates() -> dict:
    try:
        return json.loads(_rates_file().read_text())
    except (OSError, ValueError):
        return {}


def remember(key: str, cell_steps: int, wall_s: float, compile_s: float) -> None:
    """Record a run's speed; a machine without a writable cache just does not remember it."""
    rates = _rates() | {key: {"s_per_cell_step": (wall_s - compile_s) / cell_steps, "compile_s": compile_s}}
    try:
        _rates_file().parent.mkdir(parents=True, exist_ok=True)
        atomic_write(_rates_file(), lambda path: path.write_text(json.dumps(rates, indent=2)))
    except OSError:
        pass


def estimate(key: str, cell_steps: int) -> float | None:
    """Seconds a run of `cell_steps` would take here, or None if no run was measured yet."""
    rate = _rates().get(key)
    return None if rate is None else rate["compile_s"] + rate["s_per_cell_step"] * cell_steps
