"""`slidebal compare DIR ... --out OUT`: the held-out basins of tuned settings side by side.

Each DIR is a tuning folder (slidebal tune: its best/ sweep is read, its training points left out)
or a sweep folder (all its cells). Per run, over the dx x dy points (success rates averaged over
whatever else varies, e.g. model-error variants):

- basin area [m^2] (report.basin_areas) with a 95 % bootstrap interval over the points (SciPy's
  percentile bootstrap, 2000 resamples, seeded): a resample's area is its mean success rate times
  the grid's whole area, exact for an evenly spaced grid;
- the farthest recovery past the toe, heel, stance-side and swing-side edges [m]
  (report.reach_past_edges: of a point recovered in at least one of its cells), with the same
  bootstrap's interval (NaN at an end where that share of the resamples recovers no point), and
  as a share of the capture bound (slidebal.capture);
- where a model-error parameter (*_error) takes several values in a run: its basin area at each
  value, with the interval (robustness.png: area against model error, a line per run).

Writes OUT/comparison.csv (a row per run and model error: 'all' pools them), OUT/robustness.png
where some run has a model-error axis, and OUT/compare.html.
"""

from __future__ import annotations

import html
import json
import pathlib

import numpy as np
import pandas as pd
import scipy.stats
from matplotlib.figure import Figure

from slidebal import report
from slidebal.errors import InputError
from slidebal.store import check_writable
from slidebal.tune_config import ERROR_SUFFIX, MAP

RESAMPLES = 2000
CONFIDENCE = 0.95
SEED = 0
EDGES = ("toe", "heel", "stance", "swing")  # report.reach_past_edges' order
TABLE = "comparison.csv"
FIGURE = "robustness.png"
PAGE = "compare.html"


def held_out_cells(folder: pathlib.Path) -> tuple[str, pd.DataFrame, list[str]]:
    """A run's label, its held-out cells (a tuning folder's best/ sweep without its training
    points, or a sweep folder's cells) and the names of its model-error parameters."""
    from slidebal.tune import BEST_SWEEP, RESOLVED

    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder; give a folder `slidebal tune` or `slidebal sweep` wrote")
    tuned = (folder / BEST_SWEEP).is_dir()
    cells, resolved = report.read(folder / BEST_SWEEP if tuned else folder)
    missing = [c for c in (*MAP, report.PANEL) if c not in cells]
    if missing:
        raise InputError(f"{folder}: its cells have no {', '.join(missing)} column; compare needs a dx x dy grid of one controller")
    if cells[report.PANEL].nunique() != 1:
        raise InputError(f"{folder}: holds cells of the controllers {sorted(cells[report.PANEL].unique())}; "
                         "give a run of one controller (a tuning folder, or a sweep with one)")
    if tuned:
        train = json.loads((folder / RESOLVED).read_text())["config"]["train"]
        from slidebal.tune_config import Points

        points = set(Points(**{k: v for k, v in train.items() if v is not None}).values())
        cells = cells[[(round(x, 12), round(y, 12)) not in points for x, y in zip(cells[MAP[0]], cells[MAP[1]])]]
    errors = [p["name"] for p in resolved.get("parameters", []) if p["name"].endswith(ERROR_SUFFIX)]
    return f"{cells[report.PANEL].iloc[0]} ({folder.name})", cells, errors


def _statistics(cells: pd.DataFrame) -> dict[str, float]:
    """Basin area [m^2] and reach past each edge [m] of one run's cells, each with its bootstrap interval."""
    rates = cells.assign(success=cells["success"].astype(float)).groupby(list(MAP))["success"].mean()
    dx, dy = (rates.index.get_level_values(k).to_numpy(float) for k in MAP)
    rate = rates.to_numpy()
    whole = report.basin_areas(cells.assign(success=True)).popitem()[1]  # [m^2] the grid's area
    x_min, x_max, y_min, y_max = report.support_polygon()

    def reach(index, axis=-1):
        """(4, ...) reach past each edge [m] of the points `index` picks (-inf: none recovered)."""
        won = rate[index] > 0
        far = lambda v: np.where(won, v[index], -np.inf).max(axis=axis)  # noqa: E731
        return np.stack([far(dx) - x_max, x_min + far(-dx), far(dy) - y_max, y_min + far(-dy)])

    def statistic(index, axis=-1):
        index = np.asarray(index, int)
        return np.concatenate([[rate[index].mean(axis=axis) * whole], reach(index, axis)])

    point = statistic(np.arange(len(rate)))
    with np.errstate(invalid="ignore"):  # a resample without a recovered point: -inf, and inf - inf in SciPy's spread
        interval = scipy.stats.bootstrap((np.arange(len(rate)),), statistic, n_resamples=RESAMPLES,
                                         confidence_level=CONFIDENCE,
                                         method="percentile", vectorized=True, rng=np.random.default_rng(SEED)).confidence_interval
    names = ["area", *(f"reach_{edge}" for edge in EDGES)]
    finite = lambda v: float(v) if np.isfinite(v) else np.nan  # noqa: E731  (NaN: no point recovered)
    row = {"points": len(rate)}
    for k, name in enumerate(names):
        row |= {name: finite(point[k]), f"{name}_low": finite(interval.low[k]), f"{name}_high": finite(interval.high[k])}
    bound = report.capture_bound()
    if bound is not None:
        row |= {f"reach_{edge}_share": max(point[k + 1], 0.0) / b for k, (edge, b) in enumerate(zip(EDGES, bound))}
    return row


def compare(folders: list[pathlib.Path], out: pathlib.Path) -> pathlib.Path:
    """Write OUT/comparison.csv, robustness.png (where a run has a model-error axis) and compare.html."""
    check_writable(out)
    runs = [held_out_cells(folder) for folder in folders]
    rows = []
    for label, cells, names in runs:
        rows.append({"run": label, "model_error": "all"} | _statistics(cells))
        errors = [c for c in names if cells[c].nunique() > 1]
        for value, group in cells.groupby(errors[0]) if errors else []:
            rows.append({"run": label, "model_error": f"{errors[0]} {value:g}"} | _statistics(group))
    table = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / TABLE, index=False)
    figures = ""
    robust = table[table["model_error"] != "all"]
    if len(robust):
        _robustness_figure(robust).savefig(out / FIGURE, dpi=110)
        figures = f'<figure><img src="{FIGURE}" alt="{FIGURE}"><figcaption>{FIGURE}</figcaption></figure>'
    shown = table.set_index(["run", "model_error"])
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>slidebal compare</title>
<style>body{{font-family:sans-serif;max-width:1300px;margin:2em auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}} img{{max-width:100%}}</style></head>
<body><h1>Held-out basins</h1>
<p>Runs: {html.escape(", ".join(str(f) for f in folders))}. Area [m^2] and reach past each sole edge [m] over
the held-out dx x dy points, {CONFIDENCE:.0%} bootstrap intervals over the points ({RESAMPLES} resamples);
shares of the capture bound (docs/capture_bound.md).</p>
{shown.to_html(float_format=lambda v: f"{v:.4g}")}
{figures}
</body></html>
"""
    (out / PAGE).write_text(page)
    return out / PAGE


def _robustness_figure(robust: pd.DataFrame) -> Figure:
    figure = Figure(figsize=(6, 4), layout="constrained")
    ax = figure.subplots()
    for label, group in robust.groupby("run", sort=False):
        error = group["model_error"].str.split(" ").str[1].astype(float)
        ax.errorbar(error, group["area"], yerr=[group["area"] - group["area_low"], group["area_high"] - group["area"]],
                    marker="o", capsize=3, label=label)
    name = robust["model_error"].iloc[0].split(" ")[0]
    ax.set(xlabel=f"{name} (controller model / truth)", ylabel="held-out basin area [m^2]", title="robustness")
    ax.legend(fontsize=8)
    return figure


def main(args) -> int:
    print(compare([pathlib.Path(f) for f in args.dirs], pathlib.Path(args.out)))
    return 0
