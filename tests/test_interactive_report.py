"""The interactive report of a real (short, cpu) biped sweep: the replay command of a cell gives
that cell's row again, and the page, opened in headless Chromium with the network off, draws its
maps and shows a cell's metrics and replay command on hover and on a click; a fake-plant report
(seconds) shows its second panel's cells. The biped ones are slow (a minute or two on 2 cores): `pytest -m slow`."""

import math
import shlex
import shutil

import pandas as pd
import pytest

from slidebal import cli, replay
from slidebal.engine import run_sweep
from slidebal.report import read
from slidebal.sim.episode import METRICS

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
MAPS = ("map-basin", "map-settle_time", "map-outcome")
# 2 x 2 displacements of 0.1 s on the cpu backend, a parameter and a setting off their defaults
SWEEP = {"plant": "biped", "backend": "cpu", "batch_size": 4, "settings": {"duration": 0.1, "slip_tolerance": 0.002},
         "grid": {"dx": [0.0, 0.1], "dy": [0.0, 0.03], "controller": "sliding", "mass_error": 1.1}}
CELL = {"dx": 0.1, "dy": 0.03, "controller": "sliding"}  # the cell replayed and hovered
# client coordinates of data point (x, y) on panel n's axes of the plot with id `id`
WHERE = """([id, n, x, y]) => {
  const plot = document.getElementById(id), suffix = n > 1 ? n : '';
  const xa = plot._fullLayout['xaxis' + suffix], ya = plot._fullLayout['yaxis' + suffix];
  const frame = plot.querySelector('.main-svg').getBoundingClientRect();
  return [frame.left + xa._offset + xa.d2p(x), frame.top + ya._offset + ya.d2p(y)]; }"""


@pytest.fixture(scope="module")
def biped_report(tmp_path_factory):
    """(folder, the row of CELL, its resolved config) of SWEEP, run with its report."""
    out = tmp_path_factory.mktemp("biped") / "sweep"
    run_sweep(SWEEP, out=str(out), progress_bar=False)
    cells, resolved = read(out)
    row = cells[(cells.dx == CELL["dx"]) & (cells.dy == CELL["dy"]) & (cells.controller == CELL["controller"])]
    return out, row.iloc[0], resolved


@pytest.mark.slow
def test_the_replay_command_of_a_cell_gives_its_row_again(biped_report, tmp_path):
    _, row, resolved = biped_report
    command = replay.command(row, resolved)
    assert "--set mass_error=1.1" in command and "--set settings.slip_tolerance=0.002" in command
    assert cli.main([*shlex.split(command)[1:], "--out", str(tmp_path / "replay")]) == 0
    replayed = pd.read_csv(tmp_path / "replay" / "summary.csv").iloc[0]
    for metric in METRICS:
        if isinstance(row[metric], str):
            assert replayed[metric] == row[metric], metric
        else:
            assert math.isclose(replayed[metric], row[metric], rel_tol=1e-9, abs_tol=1e-12) or (
                math.isnan(replayed[metric]) and math.isnan(row[metric])), metric


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium (the distribution's) driven by Playwright; skipped where either is missing."""
    if CHROMIUM is None:
        pytest.skip("no chromium on PATH (apt-get install chromium; .ci/run installs it)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield browser
        browser.close()


@pytest.fixture
def open_page(browser):
    """open_page(path, maps) -> (page, console errors, requests refused): the page, once the maps
    named are drawn, with every request but file:// ones aborted."""
    context = browser.new_context(viewport={"width": 1200, "height": 900}, offline=True)
    errors, refused = [], []

    def only_files(route):
        if route.request.url.startswith("file://"):
            return route.continue_()
        refused.append(route.request.url)
        return route.abort()

    def open_(path, maps=MAPS):
        page = context.new_page()
        page.route("**/*", only_files)
        page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.goto(path.as_uri())
        for name in maps:
            page.wait_for_selector(f"#{name} .shapelayer path", state="attached")  # drawn after the heatmaps
        return page, errors, refused

    yield open_
    context.close()


def _hover_and_click(page, name: str, panel: int, dx: float, dy: float) -> tuple[str, str]:
    """(tooltip text, click box text) of the pixel at (dx, dy) of a map's panel (1: the first)."""
    page.locator(f"#{name}").scroll_into_view_if_needed()
    x, y = page.evaluate(WHERE, [name, panel, dx, dy])
    page.mouse.move(x, y)
    tooltip = page.locator(f"#{name} .hoverlayer .hovertext")
    tooltip.wait_for(state="attached")
    text = tooltip.text_content()
    page.mouse.click(x, y)
    return text, page.locator(f"#{name}-cell").inner_text()


@pytest.mark.slow
def test_the_maps_render_offline_and_a_hovered_cell_shows_its_metrics_and_replay_command(biped_report, open_page):
    folder, row, resolved = biped_report
    page, errors, refused = open_page(folder / "report.html")
    for name in MAPS:
        assert page.locator(f"#{name} .shapelayer path").count() == 2  # the sole and the capture bound
    for name in ("map-basin", "map-outcome"):  # (no settle time: no cell settles in 0.1 s)
        assert page.locator(f"#{name} .heatmaplayer image").count() == 1  # one controller: one panel
    command = replay.command(row, resolved)
    for name in ("map-basin", "map-outcome"):
        tooltip, box = _hover_and_click(page, name, 1, CELL["dx"], CELL["dy"])
        assert f"{CELL['controller']}, dx {CELL['dx']:g} m, dy {CELL['dy']:g} m" in tooltip
        assert f"outcome: {row['outcome']}" in tooltip
        assert f"min_leg_distance {row['min_leg_distance']:.4g} m" in tooltip
        assert f"max_foot_slip {row['max_foot_slip']:.4g} m" in tooltip
        assert f"replay: {command}" in tooltip
        assert f"replay: {command}" in box.splitlines()
    assert errors == [] and refused == []


def test_a_fake_plant_cell_on_the_second_panel_says_it_has_no_replay(fake_sweep, tmp_path, open_page):
    run_sweep(fake_sweep, out=str(tmp_path / "out"), progress_bar=False)
    page, errors, refused = open_page(tmp_path / "out" / "report.html", ["map-basin"])
    assert page.locator("#map-basin .heatmaplayer image").count() == 2
    tooltip, box = _hover_and_click(page, "map-basin", 2, 0.1, 0.06)
    assert tooltip.startswith("static, dx 0.1 m, dy 0.06 m: success rate")
    assert "replay: none" in tooltip and box.startswith("static, dx 0.1 m, dy 0.06 m")
    assert errors == [] and refused == []
