"""The biped as a `slidebal.simulator.Simulator`: what the sweep engine runs."""

from __future__ import annotations

from typing import Mapping

import jax
import numpy as np

from slidebal.sim import cell, episode
from slidebal.simulator import Settings


class BipedSimulator:
    """Episodes of the 18-DOF biped on the jax (MJX) or cpu (MuJoCo C + Clarabel) backend."""

    name = "biped"
    parameters = cell.PARAMETERS
    tunable = cell.TUNABLE
    metrics = episode.METRICS

    def __init__(self, backend: str):
        if backend not in ("jax", "cpu"):
            raise ValueError(f"backend must be 'jax' or 'cpu', got {backend!r}")
        self.backend = backend

    @property
    def max_batch(self) -> int | None:
        """On the cpu backend a few episodes per worker process: a call there is no faster for being
        larger, and a killed run loses only the call in flight. On jax none: one compiled program
        takes any batch, and a larger one fills the GPU better."""
        if self.backend == "cpu":
            from slidebal.sim import rollout_cpu

            return rollout_cpu.EPISODES_PER_CALL_PER_WORKER * rollout_cpu.worker_count()
        return None

    def run(self, cells: Mapping[str, np.ndarray], settings: Settings) -> dict[str, np.ndarray]:
        if self.backend == "cpu":
            from slidebal.sim import rollout_cpu

            return _named(rollout_cpu.rollout(cells, settings))
        from slidebal.devices import shard
        from slidebal.sim import rollout_jax

        metrics, _ = rollout_jax.rollout(shard(dict(cells)), settings)
        return _named({k: np.asarray(v) for k, v in jax.device_get(metrics).items()})


def _named(metrics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """metrics with the outcome codes as their names ('recovered', 'fell:foot_rolled', ...)."""
    names = [episode.outcome_name(c, f) for c, f in zip(metrics["outcome"], metrics["fall_cause"])]
    return metrics | {"outcome": np.array(names, dtype=object)}
