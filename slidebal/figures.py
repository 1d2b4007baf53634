"""The paper's single-case panels, drawn from a trace table (one row per kept sample).

The table is what `slidebal.runcase` writes as trace_<controller>.csv: columns t [s], com_x/y/z,
cop_x/y, fri_x/y [m], yddot_des_<output>, ycont_<output>, slack_<output> [m/s^2 | rad/s^2],
y_<output> [m | rad] (outputs in the order of `slidebal.outputs.NAMES`), tau_<joint> [N m] and
qpos_<coordinate>. Every function writes one PNG and returns its path.

    com_fri          COM, predicted FRI and plant CoP vs time with the polygon edges (Figs. 2B, 3B, 4B-C)
    com_acceleration desired / actual / controlled / slack COM acceleration (Figs. 2C, 3C), with
                     the range an FRI inside the controller's polygon allows without turning the body
    body_angles      body roll and pitch (Figs. 2D, 3D)
    forward_com      forward COM of several controllers on one axis (Fig. 5)
    film_strip       frames of the plant rendered with mujoco.Renderer from camera "side"
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import pathlib

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from slidebal.dynamics import GRAVITY

GL_BACKENDS = ("egl", "osmesa")  # tried in this order when MUJOCO_GL is unset
SMOOTH_S = 0.02  # [s] centred moving-average window of the finite-difference COM acceleration
FRAME_SIZE = (240, 320)  # (height, width) [px] of one film-strip frame
AXES = ("x", "y")


def _save(fig: Figure, path: pathlib.Path) -> pathlib.Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def _polygon_edges(ax, polygon, axis: str):
    """Horizontal lines at the support polygon's edges along `axis` ('x' or 'y')."""
    x_min, x_max, y_min, y_max = polygon
    low, high = (x_min, x_max) if axis == "x" else (y_min, y_max)
    for edge in (low, high):
        ax.axhline(edge, color="0.4", linestyle="--", linewidth=0.8)
    ax.plot([], [], color="0.4", linestyle="--", linewidth=0.8, label="support polygon")


def com_fri(trace: pd.DataFrame, polygon, title: str, path: pathlib.Path) -> pathlib.Path:
    """COM, FRI and CoP [m] along x and y vs time, polygon (x_min, x_max, y_min, y_max) [m]."""
    fig = Figure(figsize=(7, 5.5))
    for i, axis in enumerate(AXES):
        ax = fig.add_subplot(2, 1, i + 1)
        ax.plot(trace.t, trace[f"com_{axis}"], label="COM")
        ax.plot(trace.t, trace[f"fri_{axis}"], label="FRI (controller)")
        ax.plot(trace.t, trace[f"cop_{axis}"], label="CoP (plant)", alpha=0.7, linewidth=0.8)
        _polygon_edges(ax, polygon, axis)
        ax.set_ylabel(f"{axis} [m]")
        ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: COM and FRI")
    return _save(fig, path)


def actual_com_acceleration(trace: pd.DataFrame, axis: str) -> np.ndarray:
    """Second finite difference of the plant COM [m/s^2], lightly smoothed (SMOOTH_S window)."""
    t, com = trace.t.to_numpy(), trace[f"com_{axis}"].to_numpy()
    if len(t) < 3:
        return np.full(len(t), np.nan)
    acceleration = np.gradient(np.gradient(com, t), t)
    window = max(1, int(round(SMOOTH_S / np.median(np.diff(t)))))
    return pd.Series(acceleration).rolling(window, center=True, min_periods=1).mean().to_numpy()


def pendulum_range(trace: pd.DataFrame, polygon, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) [m/s^2]: the COM acceleration along `axis` that an FRI inside `polygon` (x_min,
    x_max, y_min, y_max) [m] gives when the body's angular momentum and the COM height stay
    constant (the linear inverted pendulum: com'' = g (com - fri) / com_z). A desired acceleration
    outside it needs the body to turn (hip strategy), and what the QP cannot get that way is slack."""
    low, high = polygon[:2] if axis == "x" else polygon[2:]
    com, rate = trace[f"com_{axis}"].to_numpy(), GRAVITY / trace.com_z.to_numpy()  # [m], [1/s^2]
    return rate * (com - high), rate * (com - low)


def com_acceleration(trace: pd.DataFrame, polygon, title: str, path: pathlib.Path) -> pathlib.Path:
    """Desired, actual (plant), controlled (ycont) and slack COM acceleration [m/s^2], x and y, over
    the pendulum range of the polygon (x_min, x_max, y_min, y_max) [m] the controller keeps its FRI in."""
    fig = Figure(figsize=(7, 5.5))
    for i, axis in enumerate(AXES):
        ax = fig.add_subplot(2, 1, i + 1)
        ax.fill_between(trace.t, *pendulum_range(trace, polygon, axis), color="0.85", linewidth=0,
                        label="FRI in polygon, body not turning")
        ax.plot(trace.t, trace[f"yddot_des_com_{axis}"], label="desired")
        ax.plot(trace.t, actual_com_acceleration(trace, axis), label="actual (plant COM)")
        ax.plot(trace.t, trace[f"ycont_com_{axis}"], label="controlled", linestyle=":")
        ax.plot(trace.t, trace[f"slack_com_{axis}"], label="slack")
        ax.set_ylabel(f"COM {axis} acc. [m/s²]")
        ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}: COM acceleration")
    return _save(fig, path)


def body_angles(trace: pd.DataFrame, title: str, path: pathlib.Path) -> pathlib.Path:
    """Body roll and pitch [deg] vs time."""
    fig = Figure(figsize=(7, 3.5))
    ax = fig.add_subplot()
    for name in ("body_roll", "body_pitch"):
        ax.plot(trace.t, np.degrees(trace[f"y_{name}"]), label=name.replace("_", " "))
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("angle [deg]")
    ax.legend(fontsize=8)
    fig.suptitle(f"{title}: body orientation")
    return _save(fig, path)


def forward_com(traces: dict[str, pd.DataFrame], polygon, title: str, path: pathlib.Path) -> pathlib.Path:
    """Forward COM [m] of each controller (name -> trace) on one axis, with the polygon's x edges."""
    fig = Figure(figsize=(7, 3.5))
    ax = fig.add_subplot()
    for controller, trace in traces.items():
        ax.plot(trace.t, trace.com_x, label=controller)
    _polygon_edges(ax, polygon, "x")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("COM x [m]")
    ax.legend(fontsize=8)
    fig.suptitle(f"{title}: forward COM")
    return _save(fig, path)


def _render(qpos: np.ndarray) -> np.ndarray:
    """(k, H, W, 3) uint8 frames of the plant at qpos (k, 19) from camera "side".

    Runs in a fresh process: MuJoCo picks its GL backend (MUJOCO_GL) when it is first imported.
    """
    import mujoco

    from slidebal.model import plant_model

    m = plant_model()
    d = mujoco.MjData(m)
    with mujoco.Renderer(m, *FRAME_SIZE) as renderer:
        frames = []
        for q in qpos:
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera="side")
            frames.append(renderer.render().copy())
    return np.stack(frames)


def _render_with(gl: str, qpos: np.ndarray) -> np.ndarray:
    """`_render` in a spawned process with MUJOCO_GL=gl."""
    previous = os.environ.get("MUJOCO_GL")
    os.environ["MUJOCO_GL"] = gl  # the spawned interpreter inherits it
    try:
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            return pool.submit(_render, qpos).result()
    finally:
        if previous is None:
            del os.environ["MUJOCO_GL"]
        else:
            os.environ["MUJOCO_GL"] = previous


def film_strip(t: np.ndarray, qpos: np.ndarray, title: str, path: pathlib.Path, frames: int = 6):
    """Film strip of `frames` evenly spaced samples of t (T,) [s], qpos (T, 19).

    Returns (path, None) when drawn, else (None, note) saying why rendering was not possible.
    MUJOCO_GL is used as set; unset, EGL then OSMesa are tried.
    """
    picks = np.unique(np.linspace(0, len(t) - 1, frames).round().astype(int))
    backends = (os.environ["MUJOCO_GL"],) if os.environ.get("MUJOCO_GL") else GL_BACKENDS
    failures = []
    for gl in backends:
        try:
            images = _render_with(gl, np.asarray(qpos)[picks])
            break
        except Exception as e:  # noqa: BLE001  any GL failure means: try the next backend
            failures.append(f"MUJOCO_GL={gl}: {type(e).__name__}: {e}")
    else:
        return None, "film strip not rendered (no OpenGL context): " + "; ".join(failures)
    fig = Figure(figsize=(2.2 * len(picks), 2.2))
    for i, (k, image) in enumerate(zip(picks, images)):
        ax = fig.add_subplot(1, len(picks), i + 1)
        ax.imshow(image)
        ax.set_title(f"t = {t[k]:.2f} s", fontsize=8)
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    return _save(fig, path), None
