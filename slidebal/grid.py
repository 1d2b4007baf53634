"""Cells and batches: a validated config -> a table of cells with stable ids -> fixed-size batches.

A cell is one full assignment of a simulator's parameters (defaults filled in). Its id is a short
hash of those values, canonicalised (sorted names, numbers rounded to 12 decimals, categorical values
by name), so the same cell has the same id whatever the grid order, process or machine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from typing import Iterator, Mapping

import numpy as np
import pandas as pd

from slidebal.config import DECIMALS, SweepConfig
from slidebal.simulator import Parameter, follow

ID_LENGTH = 12  # hex digits of sha256: collisions are negligible below ~10^6 cells


def cell_id(values: Mapping[str, float | str]) -> str:
    """The stable id of a cell given all its parameter values (numbers, or choice names)."""
    canonical = {
        name: value if isinstance(value, str) else repr(round(float(value), DECIMALS) + 0.0)
        for name, value in sorted(values.items())
    }
    return hashlib.sha256(json.dumps(canonical, separators=(",", ":")).encode()).hexdigest()[:ID_LENGTH]


def defaults(parameters: tuple[Parameter, ...]) -> dict[str, float | str]:
    """Each parameter's default; categorical ones by name."""
    return {p.name: p.choices[int(p.default)] if p.choices else float(p.default) for p in parameters}


def expand(config: SweepConfig, parameters: tuple[Parameter, ...]) -> pd.DataFrame:
    """All cells (cases x sampled settings x Cartesian product of the grid axes), one row each.

    Columns: cell_id, case (only if the config has cases), sample (the setting's draw index, only if
    it has a [sample]), then every parameter (numbers as float, categorical as choice names).
    Raises InputError if two cells coincide.
    """
    cells = _table(list(_rows(config, parameters)), parameters)
    repeated = cells[cells.duplicated("cell_id", keep=False)]
    if len(repeated):
        first = repeated.iloc[0].drop(["cell_id", "case", "sample"], errors="ignore").to_dict()
        raise config.fail(
            "grid" if not config.case else "case",
            f"{len(repeated)} cells share their parameter values (e.g. {first}); remove the repeated values or cases",
        )
    return cells


def first(config: SweepConfig, parameters: tuple[Parameter, ...], n: int) -> pd.DataFrame:
    """The first `n` rows of expand's table, the other cells not built (nor checked for repeats)."""
    return _table(list(itertools.islice(_rows(config, parameters), n)), parameters)


def _rows(config: SweepConfig, parameters: tuple[Parameter, ...]) -> Iterator[dict]:
    """expand's rows, in order, one at a time."""
    axes = config.axes()
    base = defaults(parameters)
    draws = list(enumerate(config.sample.draws())) if config.sample else [(None, {})]
    for case in config.case or [None]:
        for index, drawn in draws:
            fixed = base | (case.values() if case else {}) | drawn
            given = set(case.values() if case else {}) | set(drawn) | set(axes)
            named = ({"case": case.name} if case else {}) | ({"sample": index} if config.sample else {})
            for combination in itertools.product(*axes.values()):
                values = follow(fixed | dict(zip(axes, combination)), given, parameters)
                yield {"cell_id": cell_id(values), **named, **values}


def _table(rows: list[dict], parameters: tuple[Parameter, ...]) -> pd.DataFrame:
    cells = pd.DataFrame(rows)
    for p in parameters:
        if not p.choices:
            cells[p.name] = cells[p.name].astype(np.float64)
    return cells


def to_arrays(cells: pd.DataFrame, parameters: tuple[Parameter, ...]) -> dict[str, np.ndarray]:
    """Parameter name -> (B,) array: float64, or int32 choice index for categorical parameters."""
    return {
        p.name: pd.Categorical(cells[p.name], categories=p.choices).codes.astype(np.int32)
        if p.choices
        else cells[p.name].to_numpy(np.float64)
        for p in parameters
    }


def pad(arrays: Mapping[str, np.ndarray], size: int) -> dict[str, np.ndarray]:
    """Arrays of length n <= size extended to `size` with copies of the last row (a real cell)."""
    return {name: np.concatenate([v, np.repeat(v[-1:], size - len(v))]) for name, v in arrays.items()}


def round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


@dataclasses.dataclass(frozen=True)
class Batch:
    cells: pd.DataFrame  # the real cells (n <= size rows), in order
    arrays: dict[str, np.ndarray]  # parameter -> (size,); rows past n repeat the last real cell
    choices: tuple  # the distinct tuples of its cells' categorical values, sorted


def batches(cells: pd.DataFrame, parameters: tuple[Parameter, ...], size: int) -> Iterator[Batch]:
    """Fixed-size batches of `cells`, the last one padded. Cells are taken in their order after a
    stable sort by the categorical parameters, so each choice (a controller, ...) fills batches of
    its own where the sizes allow: a program can then skip the branches no member of a batch takes
    (the jax backend skips the sliding controller's QP in a batch of static ones)."""
    categorical = [p.name for p in parameters if p.choices and p.name in cells]
    ordered = cells.sort_values(categorical, kind="stable") if categorical else cells
    for start in range(0, len(ordered), size):
        chunk = ordered.iloc[start : start + size]
        choices = tuple(sorted(set(map(tuple, chunk[categorical].to_numpy()))))
        yield Batch(chunk, pad(to_arrays(chunk, parameters), size), choices)

