"""The `slidebal run` command that replays one cell of a biped sweep, from the cell's row and the
sweep's config.resolved.json:

    slidebal run --dx 0.1 --dy 0.03 --controller sliding --backend cpu --duration 2.0 --set mass_error=1.2

--dx, --dy, --controller and --backend from the row, --duration from the resolved settings, a --set
for every parameter whose value is not what this installation's `slidebal run` gives it by default
(a parameter that follows another, com_kp_y after com_kp, is named where following would change
it), and a --set settings.KEY=VALUE for every other setting that differs from the simulator's
default (but trace_every, which `slidebal run` sets itself and no metric depends on).
"""

from __future__ import annotations

import dataclasses
import shlex

import pandas as pd

from slidebal.simulator import Parameter, Settings

OWN_FLAGS = ("dx", "dy", "controller")  # the parameters `slidebal run` takes as options
OWN_SETTINGS = ("duration", "trace_every")  # --duration; trace_every is `slidebal run`'s own
DECIMALS = 12  # numbers are written rounded as a cell id rounds them (docs/sweeps.md)


def _literal(value) -> str:
    """A cell value as `slidebal run` reads it: a number rounded to DECIMALS, a name bare."""
    return value if isinstance(value, str) else repr(round(float(value), DECIMALS))


def _parameter_sets(row: pd.Series, parameters: tuple[Parameter, ...]) -> dict[str, str]:
    """Parameter name -> literal of those the command must set for `slidebal run` to give the row's values."""
    default = {p.name: p.choices[int(p.default)] if p.choices else p.default for p in parameters}
    sets = {name: row[name] for name in default if name not in OWN_FLAGS and row[name] != default[name]}
    for p in parameters:  # a follower at its default follows a set leader unless it is named too
        if p.follows in sets and p.name not in sets and row[p.name] != row[p.follows]:
            sets[p.name] = row[p.name]
    return {name: _literal(value) for name, value in sets.items()}


def _setting_sets(settings: dict) -> dict[str, str]:
    """settings.KEY -> literal of the settings that differ from Settings()'s defaults."""
    defaults = dataclasses.asdict(Settings())
    return {f"settings.{key}": _literal(value) for key, value in settings.items()
            if key not in OWN_SETTINGS and key in defaults and value != defaults[key]}


def command(row: pd.Series, resolved: dict) -> str | None:
    """The shell command replaying the cell `row` of the sweep whose config.resolved.json is
    `resolved`; None where `slidebal run` cannot (a plant other than the biped, no resolved config
    to read the settings from, or a row without some parameter: an older version's). The defaults
    compared with are this installation's, which its `slidebal run` takes."""
    config = resolved.get("config", {})
    if config.get("plant") != "biped":
        return None
    from slidebal.sim import cell  # imports JAX and MuJoCo: a biped report's only

    if any(p.name not in row.index for p in cell.PARAMETERS):
        return None
    words = ["slidebal", "run", "--dx", _literal(row["dx"]), "--dy", _literal(row["dy"]),
             "--controller", row["controller"], "--backend", row["backend"],
             "--duration", _literal(config["settings"]["duration"])]
    sets = _parameter_sets(row, cell.PARAMETERS) | _setting_sets(config["settings"])
    for key, value in sets.items():
        words += ["--set", f"{key}={value}"]
    return shlex.join(words)
