"""The contract between the sweep engine and whatever simulates a batch of cells.

A simulator declares the per-cell parameters it accepts (name, default, unit, bounds) and the
per-cell metrics it returns. The engine knows nothing else about it: it validates configs against
`parameters`, expands grids into cells, pads them into batches of arrays and calls `run`.

Per-cell parameters are arrays of shape (B,) and are traced on the jax path, so one compiled
program serves a whole sweep. `Settings` holds what is static (changes the compiled program).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Mapping, Protocol

import numpy as np


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One per-cell input of a simulator."""

    name: str
    default: float
    unit: str
    description: str
    low: float = -math.inf  # inclusive bounds of valid values
    high: float = math.inf
    choices: tuple[str, ...] = ()  # non-empty: a categorical parameter, passed as an int index
    follows: str = ""  # another parameter's name: a cell that sets that one and not this one takes its value


def follow(values: Mapping, given: Iterable[str], parameters: tuple[Parameter, ...]) -> dict:
    """`values` (a full cell) with each parameter that follows another and is not among `given` (the
    names the user assigned: a grid axis, a case, a draw, --set) set to the other's value where the
    other is among them; a follower neither set nor led keeps its own default (per-axis defaults
    may differ: slack_weight_roll 40 and slack_weight_pitch 1000 under slack_weight_body 10)."""
    given = set(given)
    return dict(values) | {p.name: values[p.follows] for p in parameters
                           if p.follows and p.name not in given and p.follows in given}


@dataclasses.dataclass(frozen=True)
class Settings:
    """What is fixed for a whole sweep (static on the jax path)."""

    duration: float = 3.0  # [s] episode length
    sim_dt: float = 0.002  # [s] plant time step
    control_every: int = 1  # plant steps per control step
    # success is quiet standing, held: over the episode's last quiet_window, no fall and every
    # tolerance below kept (COM error and speed, hinge speeds, COM slack, body roll and pitch, swing
    # ankle); over the whole episode, the legs never overlapping deeper than penetration_tolerance
    # and the stance foot never sliding or turning as far as its tolerances (sim/episode.py, OUTCOMES).
    com_tolerance: float = 0.02  # [m] horizontal COM error from its setpoint
    velocity_tolerance: float = 0.05  # [m/s] horizontal COM speed
    joint_speed_tolerance: float = 0.2  # [rad/s] every hinge's speed
    slack_tolerance: float = 0.05  # [m/s^2] the COM x/y acceleration slacks of the sliding controller's QP
    posture_tolerance: float = 0.0873  # [rad] (5 deg) body roll and pitch from their setpoints
    swing_tolerance: float = 0.05  # [m] swing ankle from its setpoint
    quiet_window: float = 0.5  # [s]
    penetration_tolerance: float = 0.005  # [m] deepest overlap of two leg capsules
    slip_tolerance: float = 0.01  # [m] stance ankle's horizontal travel from its start
    turn_tolerance: float = 0.0873  # [rad] (5 deg) stance foot's yaw from its start
    trace_every: int = 10  # plant steps between kept trace samples
    # jax backend precision. float32 is faster; its QP solves leave 5-15 % of an episode's control steps
    # unsolved (metric qp_unsolved; docs/benchmarks.md, "Float32 and the controller's QPs").
    dtype: str = "float64"
    # jax backend: the batch QP solver of each control step, solve_qp_fixed ("fixed", XLA) or
    # solve_qp_pallas ("pallas", the same solver as two Triton kernels; a CUDA GPU only). On an
    # H200 pallas ran the closed loop 1.5x faster at 65536 instances (float32), fixed the 3362 of the
    # 41 x 41 basin sweep 1.6x faster (float64; docs/benchmarks.md)
    qp_solver: str = "fixed"
    # cpu backend: the host's solver of each control step's QP (sim/cpu_qp.py), Clarabel ("clarabel",
    # the reference) or DAQP ("daqp", dense active set, ~20x faster on this QP; agreement with
    # Clarabel tested over perturbed episode states: tests/test_cpu_qp.py)
    cpu_qp_solver: str = "clarabel"

    @property
    def control_steps(self) -> int:
        """Control steps an episode simulates, each of control_every plant steps."""
        return round(self.duration / (self.sim_dt * self.control_every))

    @property
    def plant_steps(self) -> int:
        """Plant steps an episode simulates."""
        return self.control_steps * self.control_every

    def check(self) -> None:
        """Raise ValueError (naming the keys and the fix) unless an episode simulates at least one
        control step: else nothing would run, yet its metrics would read as a balanced episode."""
        if self.sim_dt > self.duration:
            raise ValueError(f"sim_dt ({self.sim_dt:g} s) is longer than duration ({self.duration:g} s), so an "
                             "episode would simulate nothing; make sim_dt shorter or duration longer")
        if self.sim_dt * self.control_every > self.duration:
            raise ValueError(f"control_every x sim_dt ({self.control_every} x {self.sim_dt:g} s) is longer than "
                             f"duration ({self.duration:g} s), so an episode would simulate no control step; "
                             "make control_every smaller or duration longer")


# The values a string field of Settings may take.
SETTING_CHOICES = {"dtype": ("float32", "float64"), "qp_solver": ("fixed", "pallas"), "cpu_qp_solver": ("clarabel", "daqp")}


class Simulator(Protocol):
    """Anything that turns a batch of cells into a batch of metrics."""

    name: str
    parameters: tuple[Parameter, ...]
    # controller name -> its tunable parameters, each -> (low, high, log) the span `slidebal tune` searches by default
    tunable: Mapping[str, Mapping[str, tuple[float, float, bool]]]
    metrics: tuple[str, ...]  # keys of `run`'s result, each an array of shape (B,)
    # Most cells worth one `run` call (None: no limit). A finished call is stored and a cut-short one
    # runs again whole, so a simulator that gains nothing from larger calls keeps them small.
    max_batch: int | None

    def run(self, cells: Mapping[str, np.ndarray], settings: Settings) -> dict[str, np.ndarray]:
        """cells: every name of `parameters` -> (B,) array. Returns metric name -> (B,) array."""
        ...


# Metrics every balance simulator reports (the sweep engine's required columns).
CORE_METRICS = ("success", "fell", "fall_time", "settle_time", "min_fri_margin")
