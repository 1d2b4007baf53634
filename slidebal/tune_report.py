"""The report of a tuning folder (slidebal.tune), rebuilt from its files: curve.png and report.html.

- curve.png: per generation every trial's training score (dots), the best training score so far and
  that best setting's held-out success rate (lines);
- report.html: the best setting (its parameters, training score and success, held-out success),
  the curve, and the best setting's basin over the held-out grid (best/basin.png, from the sweep of
  best.toml into best/, whose own report.html gives its areas and reach past each edge).
"""

from __future__ import annotations

import html
import json
import pathlib

import pandas as pd
from matplotlib.figure import Figure

from slidebal.errors import InputError
from slidebal.tune import BEST, BEST_SWEEP, CURVE, RESOLVED, TRIALS

REPORT = "report.html"
FIGURE = "curve.png"


def _curve_figure(trials: pd.DataFrame, curve: pd.DataFrame) -> Figure:
    figure = Figure(figsize=(6.5, 4), layout="constrained")
    ax = figure.subplots()
    ax.plot(trials["generation"], trials["train_score"], ".", color="0.7", label="each trial's training score")
    ax.plot(curve["generation"], curve["train_score"], "-o", label="best training score so far")
    ax.plot(curve["generation"], curve["held_out"], "-s", label="its held-out success rate")
    low = min(-0.03, trials["train_score"].min() - 0.03)  # a score is below 0 where no training cell succeeds
    ax.set(xlabel="generation (from 0, as in curve.csv)", ylabel="score / success rate", ylim=(low, 1.03), title="optimization curve")
    ax.legend(fontsize=8)
    return figure


def build_report(folder: pathlib.Path) -> pathlib.Path:
    """Write curve.png and report.html of a tuning folder; returns the HTML's path."""
    folder = pathlib.Path(folder)
    try:
        trials = pd.read_parquet(folder / f"{TRIALS}.parquet")
        curve = pd.read_csv(folder / CURVE)
    except (OSError, ValueError) as e:
        raise InputError(f"{folder}: no readable {TRIALS}.parquet and {CURVE} ({e}); run `slidebal tune` into it "
                         "(a killed run resumes)") from None
    _curve_figure(trials, curve).savefig(folder / FIGURE, dpi=110)
    last = curve.iloc[-1]
    best = trials[trials["number"] == last["best"]].iloc[0]
    shown = best.drop(["generation"]).to_frame("best setting")
    basin = folder / BEST_SWEEP / "basin.png"
    figures = f'<figure><img src="{FIGURE}" alt="{FIGURE}"><figcaption>{FIGURE}</figcaption></figure>'
    if basin.exists():
        figures += (f'<figure><img src="{BEST_SWEEP}/basin.png" alt="basin"><figcaption>the best setting\'s basin '
                    f'over the held-out grid (<a href="{BEST_SWEEP}/{REPORT}">its sweep report</a>)</figcaption></figure>')
    resolved = json.loads((folder / RESOLVED).read_text()) if (folder / RESOLVED).exists() else {}
    name = resolved.get("config", {}).get("name", folder.name)
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>slidebal tune {html.escape(name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}} img{{max-width:100%}}</style></head>
<body><h1>Tuning {html.escape(name)}</h1>
<p>{len(trials)} trials in {len(curve)} generations; the best is trial {int(last['best'])}, written as
<a href="{BEST}">{BEST}</a>. Training score: the training success rate, ties broken towards settling
sooner (slidebal/tune.py); held-out: success rate on the held-out points.</p>
{shown.to_html(float_format=lambda v: f"{v:.6g}")}
<h2>Figures</h2>{figures}
<h2>Per generation</h2>{curve.to_html(index=False, float_format=lambda v: f"{v:.4f}")}
<h2>Configuration</h2><pre>{html.escape(json.dumps(resolved, indent=1))}</pre>
</body></html>
"""
    (folder / REPORT).write_text(page)
    return folder / REPORT

