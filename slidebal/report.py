"""The report of a sweep folder, rebuilt from its files alone (cells.parquet or cells.csv, and
config.resolved.json if present): PNG figures and a one-page report.html.

- basin.png: success rate over the map's two axes (`map_axes`: dx x dy where both vary, else the
  first two other varied numeric parameters with >= 3 values, such as dx x vx or push_force x
  push_angle), one panel per controller, with each panel's basin area (success rate x cell area,
  summed, in the axes' units) and the sliding/static ratio. A dx x dy map draws the support polygon
  (dashed) and the capture bound (dotted: slidebal.capture, how far past each edge a recovery from
  rest is physically possible) and the report says per panel how far past each edge it recovers,
  also as a share of the bound; a dx x vx (dy x vy) map draws the same edges as capture-point lines
  dx + vx / omega = edge (the moving COM's capture point, omega = sqrt(g / z));
- settle_time.png: mean settle time of the successful cells over the map, same panels;
- outcome.png (cells with an outcome column): each map cell's most frequent outcome (recovered,
  fell, unsettled, posture, legs_collided, foot_slipped; a fall's cause left out), same panels;
- success_vs_<parameter>.png: success rate against each other varied parameter with >= 3 values
  (e.g. mass_error), one line per combination of the varied parameters with few values
  (controller, sliding on/off); the map and curves average over whatever else varies;
- samples.png (a sweep with [sample]): per sampled parameter, each drawn setting's value against
  how many of its cells succeeded, coloured by the cases it succeeded in, and a table of the
  settings that succeeded most often.

report.html shows basin.png, settle_time.png and outcome.png as interactive maps
(slidebal.interactive): a pixel's cells' metrics, outcome and replay command (slidebal.replay) on
hover; the PNGs stay for pages without JavaScript and for the README.
"""

from __future__ import annotations

import functools
import html
import json
import pathlib
from typing import Callable, NamedTuple

import matplotlib.colors
import numpy as np
import pandas as pd
import pyarrow
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator, NullFormatter

from slidebal import interactive, replay
from slidebal.errors import InputError, first_line
from slidebal.simulator import CORE_METRICS
from slidebal.store import CELLS, RESOLVED

MAP = ("dx", "dy")  # [m] the basin map's axes where both vary (map_axes)
VELOCITY = {"dx": "vx", "dy": "vy"}  # [m/s] the COM velocity along each displacement
PANEL = "controller"
SAMPLE = "sample"  # the column of a sampled setting's draw index (grid.expand)
CASE = "case"  # the column of a config's [[case]] name
SUCCEEDED = "succeeded in"  # sample_table's column: the cases in which a setting succeeded
BEST = 10  # rows of the best-samples table
RATIO = ("sliding", "static")  # basin area ratio reported as RATIO[0] / RATIO[1]
FEW = 4  # a varied parameter with at most this many values splits curves into lines
REPORT = "report.html"


def support_polygon() -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) [m] of the stance foot, ankle at the origin: the biped model's
    if it imports, else the paper's constants."""
    try:
        from slidebal.params import BipedParams
    except ImportError:
        return (-0.046, 0.220, -0.048, 0.048)
    return BipedParams().support_polygon()


@functools.cache
def capture_bound():
    """slidebal.capture.bound() of the biped: how far past each sole edge a recovery from rest is
    physically possible [m]; None where MuJoCo does not import."""
    try:
        from slidebal import capture
    except ImportError:
        return None
    return capture.bound()


@functools.cache
def _omega() -> float:
    """[1/s] slidebal.capture.omega() of the biped, the model's COM height 1.027 m where MuJoCo does not import."""
    try:
        from slidebal import capture
    except ImportError:
        return float(np.sqrt(9.81 / 1.027))
    return capture.omega()


def map_axes(cells: pd.DataFrame, names: list[str]) -> tuple[str, str] | None:
    """The basin map's (x, y) axes among the varied parameters `names`: MAP where both vary, else
    the first two numeric ones with >= 3 values but the panels' (None: no map)."""
    if all(m in names for m in MAP):
        return MAP
    numeric = [n for n in names if n != PANEL and pd.api.types.is_numeric_dtype(cells[n]) and cells[n].nunique() >= 3]
    return (numeric[0], numeric[1]) if len(numeric) >= 2 else None


class Limit(NamedTuple):
    """A limit line of a map, in the map axes' units: a rectangle with corners (x0, y0), (x1, y1)
    or a line from (x0, y0) to (x1, y1)."""

    kind: str  # "rect" or "line" (Plotly's shape types)
    x0: float
    x1: float
    y0: float
    y1: float
    style: str  # "--" the sole's edges, ":" the capture bound's


def limit_shapes(axes: tuple[str, str], bound, box: tuple[float, float, float, float]) -> list[Limit]:
    """The sole (dashed) and, where known, the capture bound around it (dotted) on a map over `axes`
    whose pixels span box (x_low, x_high, y_low, y_high): rectangles on dx x dy, the capture-point
    lines x + v / omega = edge on dx x vx or dy x vy (cut to the box), none on other axes."""
    x_min, x_max, y_min, y_max = support_polygon()
    if axes == MAP:
        shapes = [Limit("rect", x_min, x_max, y_min, y_max, "--")]
        if bound is not None:
            shapes.append(Limit("rect", x_min - bound.heel, x_max + bound.toe, y_min - bound.swing,
                                y_max + bound.stance, ":"))
        return shapes
    if axes not in VELOCITY.items():
        return []
    low, high = (x_min, x_max) if axes[0] == "dx" else (y_min, y_max)
    edges = {"--": (low, high)}
    if bound is not None:
        back, ahead = (bound.heel, bound.toe) if axes[0] == "dx" else (bound.swing, bound.stance)
        edges[":"] = (low - back, high + ahead)
    x_low, x_high, v_low, v_high = box
    omega = _omega()
    shapes = []
    for style, pair in edges.items():
        for edge in pair:  # v = omega (edge - x): falls through the box from x = edge - v_high / omega
            x0, x1 = max(x_low, edge - v_high / omega), min(x_high, edge - v_low / omega)
            if x0 < x1:
                shapes.append(Limit("line", x0, x1, omega * (edge - x0), omega * (edge - x1), style))
    return shapes


def _draw_limits(ax, shapes: list[Limit]) -> None:
    for shape in shapes:
        line = dict(lw=1.5 if shape.style == "--" else 1.2, ls=shape.style)
        if shape.kind == "rect":
            corner, width, height = (shape.x0, shape.y0), shape.x1 - shape.x0, shape.y1 - shape.y0
            ax.add_patch(Rectangle(corner, width, height, fill=False, ec="white", **line))
        else:
            ax.plot([shape.x0, shape.x1], [shape.y0, shape.y1], color="white", **line)


def _limits_note(axes: tuple[str, str]) -> str:
    """The figure caption's key to limit_shapes' lines ('' where there are none)."""
    if axes == MAP:
        return "dashed: the sole; dotted: the capture bound (docs/capture_bound.md)"
    if axes in VELOCITY.items():
        return (f"capture point {axes[0]} + {axes[1]} / omega ({_omega():.2f} 1/s) on a sole edge (dashed), "
                "on the capture bound (dotted)")
    return ""


def reach_past_edges(cells: pd.DataFrame) -> dict[str, tuple[float, float, float, float]]:
    """Panel name -> how far past the toe, heel, stance-side and swing-side edges [m] its farthest
    successful displacement lies (negative: inside that edge; NaN: no success)."""
    x_min, x_max, y_min, y_max = support_polygon()
    reach = {}
    for name, group in _panels(cells):
        won = group[group["success"].astype(bool)]
        reach[name] = ((won[MAP[0]].max() - x_max, x_min - won[MAP[0]].min(), won[MAP[1]].max() - y_max,
                        y_min - won[MAP[1]].min()) if len(won) else (np.nan,) * 4)
    return reach


def _reach_note(name: str, reach, bound) -> str:
    cm = "/".join(f"{100 * r:+.1f}" for r in reach)
    if bound is None:
        return f"{name}: farthest recovery past the toe/heel/stance/swing-side edge {cm} cm"
    share = "/".join(f"{max(r, 0.0) / b:.0%}" for r, b in zip(reach, bound))  # 0 %: none past that edge
    limit = "/".join(f"{100 * b:.1f}" for b in bound)
    return (f"{name}: farthest recovery past the toe/heel/stance/swing-side edge {cm} cm, "
            f"of the capture bound's {limit} cm: {share}")


def read(folder: pathlib.Path) -> tuple[pd.DataFrame, dict]:
    """The cells of a sweep folder (cells.parquet, else cells.csv: also where the parquet file is
    damaged) and its resolved config ({} if absent); InputError naming the file that is damaged or
    foreign."""
    folder = pathlib.Path(folder)
    files = [(folder / f"{CELLS}.parquet", pd.read_parquet), (folder / f"{CELLS}.csv", pd.read_csv)]
    damaged = []
    for path, reader in files:
        if not path.exists():
            continue
        try:
            cells = reader(path)
        except (OSError, ValueError, UnicodeDecodeError, pyarrow.ArrowException) as e:
            damaged.append(f"{path}: damaged ({first_line(e)})")
            continue
        missing = [c for c in ("cell_id", *CORE_METRICS) if c not in cells]
        if missing:
            raise InputError(f"{path}: not a sweep's cells (no column {', '.join(missing)}); give a folder "
                             "`slidebal sweep` wrote")
        return cells, _resolved(folder / RESOLVED)
    if damaged:
        raise InputError("; ".join(damaged) + "; run the sweep into this folder again (it rebuilds them from parts/)")
    raise InputError(
        f"{folder}: has no {files[0][0].name} or {files[1][0].name}; run `slidebal sweep` into it first "
        "(a killed sweep resumes when run again)"
    )


def _resolved(path: pathlib.Path) -> dict:
    """A folder's config.resolved.json ({} if absent)."""
    if not path.exists():
        return {}
    try:
        resolved = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not readable JSON ({first_line(e)}); delete it (the report then draws on the cells alone), "
                         "or run the sweep into this folder again") from None
    if not isinstance(resolved, dict):
        raise InputError(f"{path}: not a resolved config (a JSON object); delete it, or run the sweep again")
    return resolved


def varied(cells: pd.DataFrame, resolved: dict) -> list[str]:
    """The parameter columns with more than one value, in table order, but a parameter that only
    followed another (Parameter.follows: equal to it in every cell)."""
    parameters = {p["name"]: p.get("follows", "") for p in resolved.get("parameters", [])}
    candidates = [c for c in cells.columns if c in parameters] if parameters else list(cells.columns)
    followed = lambda c: parameters.get(c) in cells and (cells[c] == cells[parameters[c]]).all()  # noqa: E731
    return [c for c in candidates
            if cells[c].nunique() > 1 and c not in ("cell_id", "backend", SAMPLE) and not followed(c)]


def _sampled(cells: pd.DataFrame, resolved: dict) -> dict[str, bool]:
    """The sampled parameters of a sweep with [sample], name -> whether drawn on a log scale."""
    spans = resolved.get("config", {}).get("sample") or {}
    return {name: bool(span.get("log")) for name, span in spans.items() if isinstance(span, dict) and name in cells}


def sample_table(cells: pd.DataFrame, sampled: list[str]) -> pd.DataFrame:
    """One row per drawn setting: its sampled values, how many of its cells succeeded, and (a sweep
    with cases) in which cases ("lateral+forward", "none"), most successes first."""
    grouped = cells.groupby(SAMPLE)
    table = grouped[sampled].first().assign(successes=grouped["success"].sum().astype(int), cells=grouped.size())
    if CASE in cells:
        order = list(dict.fromkeys(cells[CASE]))  # the config's case order
        won = cells[cells["success"].astype(bool)].groupby(SAMPLE)[CASE].agg(set)
        table[SUCCEEDED] = [("+".join(c for c in order if c in won[i]) if i in won.index else "none")
                            for i in table.index]
    return table.sort_values("successes", ascending=False, kind="stable")


def _samples_figure(table: pd.DataFrame, sampled: dict[str, bool], units: dict) -> Figure:
    columns = min(3, len(sampled))
    rows = -(-len(sampled) // columns)
    figure = Figure(figsize=(4 * columns, 3 * rows), layout="constrained")
    axes = figure.subplots(rows, columns, squeeze=False).ravel()
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(table))  # keeps equal counts apart
    groups = table.groupby(SUCCEEDED, sort=False) if SUCCEEDED in table else [(None, table)]
    for ax, (name, log) in zip(axes, sampled.items()):
        for label, group in groups:
            members = table.index.get_indexer(group.index)
            ax.scatter(group[name], group["successes"] + jitter[members], s=10, alpha=0.6,
                       label=None if label is None else f"{label} ({len(group)})")
        ax.set(xlabel=_label(name, units), ylabel="successful cells", xscale="log" if log else "linear",
               ylim=(-0.5, table["cells"].max() + 0.5))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.xaxis.set_minor_formatter(NullFormatter())  # log axes: decades only, no crowded minor labels
    for ax in axes[len(sampled):]:
        ax.set_axis_off()
    if SUCCEEDED in table:
        figure.legend(*axes[0].get_legend_handles_labels(), title="cases succeeded in", loc="outside right upper")
    figure.suptitle(f"{len(table)} sampled settings, each of {table['cells'].max()} cells")
    return figure


def _units(resolved: dict) -> dict[str, str]:
    return {p["name"]: p["unit"] for p in resolved.get("parameters", [])}


def _label(name: str, units: dict[str, str]) -> str:
    return f"{name} [{units[name]}]" if units.get(name) else name


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted grid values (midpoints; the end cells as wide as their neighbours)."""
    middle = (values[1:] + values[:-1]) / 2
    return np.concatenate([[2 * values[0] - middle[0]], middle, [2 * values[-1] - middle[-1]]])


def _panels(cells: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    if PANEL not in cells:
        return [("all cells", cells)]
    return [(str(name), group) for name, group in cells.groupby(PANEL, sort=False)]


def _map(cells: pd.DataFrame, metric: str, axes: tuple[str, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x values, y values, (n_y, n_x) mean of metric) over the cells of one panel."""
    table = cells.groupby(list(axes))[metric].mean().unstack(axes[0])
    return table.columns.to_numpy(float), table.index.to_numpy(float), table.to_numpy(float)


def basin_areas(cells: pd.DataFrame, axes: tuple[str, str] = MAP) -> dict[str, float]:
    """Panel name -> area of its basin (m^2 on dx x dy, the axes' units' product else): sum over the
    map's cells of success rate x cell area."""
    areas = {}
    for name, group in _panels(cells):
        xs, ys, rate = _map(group.assign(success=group["success"].astype(float)), "success", axes)
        widths = np.outer(np.diff(_edges(ys)), np.diff(_edges(xs)))  # (n_y, n_x) cell areas
        areas[name] = float(np.nansum(rate * widths))
    return areas


OUTCOME = "outcome"
OUTCOME_COLORS = {"recovered": "#2ca02c", "fell": "#7f7f7f", "unsettled": "#ff7f0e", "posture": "#9467bd",
                  "legs_collided": "#d62728", "foot_slipped": "#1f77b4"}  # the simulator's outcomes, a colour each


def _outcome_codes(cells: pd.DataFrame) -> tuple[list[str], list[str], pd.Series]:
    """(outcome kinds, their colours, each cell's kind as an index into them); a fall's cause left out."""
    kinds = list(OUTCOME_COLORS) + sorted(set(cells[OUTCOME].str.split(":").str[0]) - set(OUTCOME_COLORS))
    code = cells[OUTCOME].str.split(":").str[0].map({k: i for i, k in enumerate(kinds)})
    return kinds, [OUTCOME_COLORS.get(k, "#bcbd22") for k in kinds], code


def _mode_map(cells: pd.DataFrame, column: str, axes: tuple[str, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x values, y values, (n_y, n_x) most frequent value of column) over the cells of one panel."""
    table = cells.groupby(list(axes))[column].agg(lambda v: v.mode().iloc[0]).unstack(axes[0])
    return table.columns.to_numpy(float), table.index.to_numpy(float), table.to_numpy(float)


class MapSpec(NamedTuple):
    """One map of the report over `axes` (map_axes), drawn as a PNG and as an interactive map."""

    table: pd.DataFrame  # the cells, `column` made what a pixel shows (a success as 0/1, an outcome as an index)
    axes: tuple[str, str]
    gridded: Callable  # (one panel's cells, column, axes) -> (x values, y values, (n_y, n_x) pixels): _map or _mode_map
    column: str
    title: str
    colours: interactive.Colours

    def panels(self) -> list[tuple[str, pd.DataFrame, tuple[np.ndarray, np.ndarray, np.ndarray], list[Limit]]]:
        """(name, cells, (x values, y values, (n_y, n_x) pixels), limit shapes) of each panel."""
        panels = []
        for name, group in _panels(self.table):
            xs, ys, values = self.gridded(group, self.column, self.axes)
            box = (*_edges(xs)[[0, -1]], *_edges(ys)[[0, -1]])
            panels.append((name, group, (xs, ys, values), limit_shapes(self.axes, capture_bound(), box)))
        return panels

    def caption(self, separator: str) -> str:
        """The map's title and, where it draws limits, their key after separator."""
        return separator.join(filter(None, (self.title, _limits_note(self.axes))))


def _map_specs(cells: pd.DataFrame, axes: tuple[str, str], mean_over: str) -> dict[str, MapSpec]:
    """PNG name -> its map over axes: the basin, the settle time of the successful cells and (cells
    with an outcome column) each pixel's most frequent outcome."""
    won = cells["success"].astype(bool)
    settle = cells["settle_time"].where(won)
    specs = {"basin.png": MapSpec(cells.assign(success=won.astype(float)), axes, _map, "success",
                                  f"basin of attraction{mean_over}", interactive.Colours("success rate", 0.0, 1.0)),
             "settle_time.png": MapSpec(cells.assign(settle_time=settle), axes, _map, "settle_time",
                                        f"settle time of successful cells{mean_over}",
                                        interactive.Colours("settle time [s]", 0.0, settle.max() if won.any() else None))}
    if OUTCOME in cells:
        kinds, colors, code = _outcome_codes(cells)
        specs["outcome.png"] = MapSpec(cells.assign(**{OUTCOME: code}), axes, _mode_map, OUTCOME,
                                       "outcome of each cell (most frequent where several share a map cell)",
                                       interactive.Colours("outcome", kinds=tuple(kinds), colours=tuple(colors)))
    return specs


def _map_figure(spec: MapSpec, units: dict) -> Figure:
    panels, kinds = spec.panels(), spec.colours.kinds
    figure = Figure(figsize=(4.2 * len(panels) + (1.8 if kinds else 1), 4), layout="constrained")
    subplots = figure.subplots(1, len(panels), squeeze=False)[0]
    if kinds:
        scale = dict(cmap=matplotlib.colors.ListedColormap(spec.colours.colours), vmin=-0.5, vmax=len(kinds) - 0.5)
    else:
        scale = dict(cmap="viridis", vmin=spec.colours.low, vmax=spec.colours.high)
    for ax, (name, _, (xs, ys, values), limits) in zip(subplots, panels):
        mesh = ax.pcolormesh(_edges(xs), _edges(ys), values, **scale)
        _draw_limits(ax, limits)
        ax.set(title=name, xlabel=_label(spec.axes[0], units), ylabel=_label(spec.axes[1], units),
               aspect="equal" if spec.axes == MAP else "auto")  # equal scales where both axes are lengths
    if kinds:
        handles = [Rectangle((0, 0), 1, 1, color=c) for c in spec.colours.colours]
        figure.legend(handles, kinds, loc="outside right upper", title=spec.colours.label)
    else:
        figure.colorbar(mesh, ax=list(subplots), label=spec.colours.label)
    figure.suptitle(spec.caption("\n"), fontsize="medium")
    return figure


def _interactive_maps(cells: pd.DataFrame, resolved: dict, specs: dict[str, MapSpec], others: list[str],
                      units: dict) -> dict[str, str]:
    """PNG name -> the HTML of its interactive twin (slidebal.interactive), plotly.js in the first;
    others: the varied parameters a map averages over."""
    shown = others + ([CASE] if CASE in cells else [])  # what tells apart the cells of one pixel
    metrics = resolved.get("metrics", list(CORE_METRICS))
    texts = pd.Series([interactive.cell_text(row, metrics, shown, replay.command(row, resolved))
                       for _, row in cells.iterrows()], index=cells.index)
    divs = {}
    for png, spec in specs.items():
        x, y = spec.axes
        panels = []
        for name, group, (xs, ys, values), limits in spec.panels():
            grid = texts[group.index].groupby([group[y], group[x]]).agg(interactive.pixel_text).unstack()
            pixels = grid.reindex(index=ys, columns=xs).fillna("no cell").to_numpy(object)  # (n_y, n_x)
            panels.append(interactive.Panel(name, xs, ys, values, pixels, limits))
        axes = tuple(interactive.Axis(a, units.get(a, ""), _label(a, units)) for a in spec.axes)
        figure = interactive.figure(panels, spec.caption("; "), spec.colours, axes, equal_scales=spec.axes == MAP)
        divs[png] = interactive.div(figure, f"map-{png.removesuffix('.png')}", with_plotlyjs=not divs)
    return divs


def _curve_figures(cells: pd.DataFrame, names: list[str], units: dict) -> dict[str, Figure]:
    """success_vs_<p>.png for each varied parameter p but dx, dy with >= 3 values."""
    figures = {}
    splitting = [n for n in names if cells[n].nunique() <= FEW]
    for x in [n for n in names if n not in MAP and cells[n].nunique() >= 3]:
        lines = [n for n in splitting if n != x]
        figure = Figure(figsize=(5.5, 3.8), layout="constrained")
        ax = figure.subplots()
        groups = cells.groupby(lines, sort=False) if lines else [((), cells)]
        for key, group in groups:
            key = key if isinstance(key, tuple) else (key,)
            rate = group.groupby(x)["success"].mean()
            label = ", ".join(f"{n}={v}" for n, v in zip(lines, key)) or "all cells"
            ax.plot(rate.index, rate.to_numpy(float), marker="o", label=label)
        ax.set(xlabel=_label(x, units), ylabel="success rate", ylim=(-0.03, 1.03), title=f"success rate vs {x}")
        ax.legend(fontsize=8)
        figures[f"success_vs_{x}.png"] = figure
    return figures


def summary(cells: pd.DataFrame, axes: tuple[str, str] | None, units: dict[str, str]) -> pd.DataFrame:
    """One row per panel (and case, if any): cells, success and fall rates, median settle time, worst
    margin, and on a map (axes) without cases its basin area."""
    keys = [k for k in (CASE, PANEL) if k in cells]
    grouped = cells.groupby(keys, sort=False) if keys else cells.groupby(lambda _: "all cells")
    table = grouped.agg(
        **{
            "cells": ("success", "size"),
            "success rate": ("success", "mean"),
            "fall rate": ("fell", "mean"),
            "median settle time [s]": ("settle_time", "median"),
            "min FRI margin": ("min_fri_margin", "min"),
        }
    )
    if axes is not None and CASE not in cells:
        unit = "m^2" if axes == MAP else " ".join(units.get(a) or "1" for a in axes)
        table[f"basin area [{unit}]"] = pd.Series(basin_areas(cells, axes))
    if OUTCOME in cells:
        table["outcomes"] = grouped[OUTCOME].agg(
            lambda v: ", ".join(f"{k} {n}" for k, n in v.str.split(":").str[0].value_counts().items()))
    return table


def build_report(folder: pathlib.Path) -> pathlib.Path:
    """Write the figures and report.html of a sweep folder; returns the HTML's path."""
    folder = pathlib.Path(folder)
    cells, resolved = read(folder)
    names, units = varied(cells, resolved), _units(resolved)
    sampled = _sampled(cells, resolved) if SAMPLE in cells else {}
    axes = map_axes(cells, [n for n in names if n not in sampled])
    figures = _curve_figures(cells, [n for n in names if n not in sampled], units)
    notes, best, maps = [], None, {}
    if sampled:
        table = sample_table(cells, list(sampled))
        figures["samples.png"] = _samples_figure(table, sampled, units)
        best = table.head(BEST)
    if axes is not None:
        others = [n for n in names if n not in (*axes, PANEL)]
        mean_over = f" (mean over {', '.join(others)})" if others else ""
        specs = _map_specs(cells, axes, mean_over)
        figures |= {png: _map_figure(spec, units) for png, spec in specs.items()}
        maps = _interactive_maps(cells, resolved, specs, others, units)
        if axes == MAP:
            notes += [_reach_note(name, reach, capture_bound()) for name, reach in reach_past_edges(cells).items()]
        areas = basin_areas(cells, axes)
        if all(name in areas for name in RATIO) and areas[RATIO[1]] > 0:
            notes.append(f"basin area ratio {RATIO[0]}/{RATIO[1]}: {areas[RATIO[0]] / areas[RATIO[1]]:.2f}")
    for name, figure in figures.items():
        figure.savefig(folder / name, dpi=110)
    title = resolved.get("config", {}).get("name", folder.name)
    page = _html(title, summary(cells, axes, units), notes, list(figures), resolved, best, maps)
    (folder / REPORT).write_text(page)
    return folder / REPORT


def _figure_html(name: str, maps: dict[str, str]) -> str:
    """A figure of the page: its interactive map where it has one (the PNG without JavaScript), else the PNG."""
    image = f'<img src="{name}" alt="{name}">'
    if name not in maps:
        return f"<figure>{image}<figcaption>{name}</figcaption></figure>"
    return (f'<figure>{maps[name]}<noscript>{image}</noscript><figcaption>interactive map; as an image: '
            f'<a href="{name}">{name}</a></figcaption></figure>')


def _html(title: str, table: pd.DataFrame, notes: list[str], figures: list[str], resolved: dict,
          best: pd.DataFrame | None, maps: dict[str, str]) -> str:
    config = resolved.get("config", {})
    facts = {
        "plant": config.get("plant"),
        "backend": resolved.get("backend"),
        "devices": ", ".join(resolved.get("devices", [])),
        "git commit": resolved.get("git_commit"),
        "command": " ".join(resolved.get("command", [])),
        "settings": json.dumps(config.get("settings")),
        "versions": ", ".join(f"{k} {v}" for k, v in resolved.get("versions", {}).items()),
    }
    rows = "".join(f"<tr><th>{k}</th><td>{html.escape(str(v))}</td></tr>" for k, v in facts.items() if v)
    images = "".join(_figure_html(f, maps) for f in figures)
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>slidebal sweep {html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}} img{{max-width:100%}}
pre.cell{{background:#f4f4f4;padding:4px 8px;white-space:pre-wrap;font-size:small}}</style></head>
<body><h1>Sweep {html.escape(title)}</h1>
<h2>Summary</h2>{table.to_html(float_format=lambda v: f"{v:.4g}")}
{"".join(f"<p>{html.escape(n)}</p>" for n in notes)}
{"" if best is None else f"<h2>Most successful sampled settings</h2>{best.to_html(float_format=lambda v: f'{v:.4g}')}"}
<h2>Figures</h2>{images or "<p>no figures: no dx x dy grid or parameter with 3+ values varies</p>"}
<h2>Provenance</h2><table>{rows}</table>
</body></html>
"""
