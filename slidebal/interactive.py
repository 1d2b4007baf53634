"""The report's interactive maps (Plotly): a heatmap over the report's map axes (report.map_axes),
one panel per controller, with the sole (dashed) and the capture bound (dotted) drawn on as
report.limit_shapes gives them. Hovering a pixel shows its cells' metrics, outcome and the
`slidebal run` command that replays each (slidebal.replay); clicking it keeps that text in a box
below the map, where the command can be copied. The first map of a page carries
plotly.js, so the page reads with no network.
"""

from __future__ import annotations

import dataclasses
import html

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import plotly.io
from plotly.subplots import make_subplots

HOVER_CELLS = 3  # cells a tooltip lists where several share a displacement (the rest are counted)
PER_LINE = 3  # metrics a tooltip line holds
METRIC_UNITS = {"fall_time": "s", "settle_time": "s", "slack_time": "s", "min_fri_margin": "m", "min_model_fz": "N",
                "min_cop_margin": "m", "slack_integral": "(m/s^2)^2 s", "torque_integral": "N^2 m^2 s",
                "max_foot_slip": "m", "max_foot_yaw": "rad", "min_leg_distance": "m", "final_com_error": "m",
                "max_com_error": "m"}  # the biped's (docs/sweeps.md) and the fake plant's metrics; the rest have none
SHOWN_APART = ("outcome", "fall_cause")  # the outcome gets a line of its own, which names a fall's cause
BOX = "-cell"  # the id of a map's click box: the map's id and this
LINES = {"--": "dash", ":": "dot"}  # report.limit_shapes' line styles in Plotly's words
BACKGROUND, GRID = "#404040", "#5a5a5a"  # dark, so that the white sole and bound show outside the grid too


@dataclasses.dataclass(frozen=True)
class Panel:
    """One controller's pixels."""

    name: str
    xs: np.ndarray  # (n_x,) the x axis' value of each column
    ys: np.ndarray  # (n_y,) the y axis' value of each row
    values: np.ndarray  # (n_y, n_x) the pixel's colour value (a mean, or an outcome's index)
    texts: np.ndarray  # (n_y, n_x) str: the pixel's cells, as `pixel_text` writes them
    limits: list  # report.Limit shapes (kind "rect" or "line", x0, x1, y0, y1, style "--" or ":") drawn on it


@dataclasses.dataclass(frozen=True)
class Axis:
    """A map axis: the parameter, its unit ('' for none) and the axis title."""

    name: str
    unit: str
    label: str

    def at(self, value: float) -> str:
        """A pixel's coordinate in words: 'dx 0.1 m'."""
        return f"{self.name} {value:g} {self.unit}".rstrip()


@dataclasses.dataclass(frozen=True)
class Colours:
    """A map's colour scale: continuous (viridis from low to high) or one colour per named kind."""

    label: str
    low: float = 0.0
    high: float | None = None
    kinds: tuple[str, ...] = ()  # non-empty: values are indices into kinds, coloured by `colours`
    colours: tuple[str, ...] = ()

    def describe(self, value: float) -> str:
        """A pixel's value in words."""
        if np.isnan(value):
            return f"{self.label} n/a"
        return f"most frequent {self.label} {self.kinds[int(value)]}" if self.kinds else f"{self.label} {value:.3g}"


def _number(value, unit: str = "") -> str:
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    text = f"{value:.4g}" if isinstance(value, (float, np.floating)) else str(value)
    return f"{text} {unit}" if unit and text != "nan" else text


def cell_text(row: pd.Series, metrics: list[str], varied: list[str], command: str | None) -> str:
    """Plain text of one cell: the varied parameters the map does not show, its outcome, metrics
    (PER_LINE a line) and replay command (or why there is none)."""
    lines = [", ".join(f"{name} = {_number(row[name])}" for name in varied)] if varied else []
    lines += [f"outcome: {row['outcome']}"] if "outcome" in row else []
    shown = [f"{m} {_number(row[m], METRIC_UNITS.get(m, ''))}" for m in metrics if m in row and m not in SHOWN_APART]
    lines += [", ".join(shown[i:i + PER_LINE]) for i in range(0, len(shown), PER_LINE)]
    lines.append(f"replay: {command}" if command else "replay: none (`slidebal run` replays cells of the biped "
                 "plant that have every parameter this version has, from the folder's config.resolved.json)")
    return "\n".join(lines)


def pixel_text(texts: pd.Series) -> str:
    """The text of one pixel: its cells' texts, HOVER_CELLS at most, and how many more there are."""
    shown = list(texts.iloc[:HOVER_CELLS])
    more = [f"... and {len(texts) - HOVER_CELLS} more cells here"] if len(texts) > HOVER_CELLS else []
    return "\n\n".join(shown + more)


def _hover(text: str) -> str:
    """Plain text as Plotly's hover label shows it (its HTML subset: escaped, <br> a line)."""
    return html.escape(text).replace("\n", "<br>")


def _scale(colours: Colours) -> dict:
    """Plotly's coloraxis of the map."""
    if not colours.kinds:
        return dict(colorscale="Viridis", cmin=colours.low, cmax=colours.high, colorbar=dict(title=colours.label))
    n = len(colours.kinds)
    steps = [[edge / n, colour] for i, colour in enumerate(colours.colours) for edge in (i, i + 1)]
    return dict(colorscale=steps, cmin=-0.5, cmax=n - 0.5,
                colorbar=dict(title=colours.label, tickvals=list(range(n)), ticktext=list(colours.kinds)))


def figure(panels: list[Panel], title: str, colours: Colours, axes: tuple[Axis, Axis], equal_scales: bool) -> go.Figure:
    """The map's figure over axes (x, y), each panel's limits drawn on; equal_scales: one unit as
    long on both axes (a dx x dy map)."""
    fig = make_subplots(1, len(panels), subplot_titles=[p.name for p in panels], horizontal_spacing=0.08)
    for i, panel in enumerate(panels, start=1):
        texts = np.array([[f"{panel.name}, {axes[0].at(x)}, {axes[1].at(y)}: {colours.describe(value)}\n{text}"
                           for x, value, text in zip(panel.xs, values, row)]
                          for y, values, row in zip(panel.ys, panel.values, panel.texts)], dtype=object)  # (n_y, n_x)
        fig.add_trace(go.Heatmap(
            x=panel.xs, y=panel.ys, z=panel.values, coloraxis="coloraxis",
            text=np.vectorize(_hover, otypes=[object])(texts), hovertemplate="%{text}<extra></extra>",
        ), 1, i)
        for shape in panel.limits:
            fig.add_shape(type=shape.kind, x0=shape.x0, x1=shape.x1, y0=shape.y0, y1=shape.y1,
                          line=dict(color="white", width=1.5, dash=LINES[shape.style]), row=1, col=i)
        fig.update_xaxes(title_text=axes[0].label, row=1, col=i)
        fig.update_yaxes(title_text=axes[1].label, scaleanchor=f"x{i if i > 1 else ''}" if equal_scales else None,
                         row=1, col=i)
    fig.update_layout(title=dict(text=html.escape(title), font=dict(size=14)), coloraxis=_scale(colours),
                      height=480, margin=dict(t=90), plot_bgcolor=BACKGROUND,
                      hoverlabel=dict(align="left", font=dict(family="monospace", size=11)))
    fig.update_xaxes(gridcolor=GRID, zerolinecolor=GRID)
    fig.update_yaxes(gridcolor=GRID, zerolinecolor=GRID)
    return fig


def div(fig: go.Figure, name: str, with_plotlyjs: bool) -> str:
    """The map as an HTML fragment with id `name`, plotly.js inlined where with_plotlyjs, and the
    box below it that a click fills with the pixel's text."""
    keep = (f"document.getElementById('{{plot_id}}').on('plotly_click', function (e) {{"  # the text: escaped, <br> lines
            f" document.getElementById('{{plot_id}}{BOX}').innerHTML = e.points[0].text; }});")
    plot = plotly.io.to_html(fig, include_plotlyjs=with_plotlyjs, full_html=False, div_id=name, post_script=keep,
                             config={"displaylogo": False})
    return (f'<div class="map">{plot}<pre class="cell" id="{name}{BOX}">click a pixel to keep its cells\' metrics '
            "and replay commands here</pre></div>")
