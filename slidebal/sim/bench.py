"""`slidebal bench rollout`: closed-loop instance-steps per second of the jax backend.

One record per (batch, dtype, controllers): the plant step, controller and QP of B instances over
an episode, timed after compilation; `--controllers` mixed (the default: both alternating, so
every control step solves the QP batch), sliding or static (all one; a static batch skips the QP).
JSON lines with part, device, batch, dtype, controllers, rate (instance-steps/s),
compile_s, wall_s, steps, fell_fraction, qp_unsolved_fraction (the share of the sliding
instances' control steps whose QP was not solved, a fallen instance's remaining steps counted as
solved) and qp (the solver and options of the controller's QP).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time

import jax
import numpy as np

from slidebal.sim import cell, rollout_jax
from slidebal.simulator import SETTING_CHOICES, Settings


CONTROLLER_MIXES = ("mixed", "sliding", "static")


def spread_cells(batch: int, controllers: str = "mixed") -> dict[str, np.ndarray]:
    """A spread of displacements inside and outside the foot, with both controllers alternating
    ("mixed": every control step solves the QP batch) or all of one ("sliding"; "static": the
    batch skips the QP)."""
    cells = cell.defaults(batch)
    rng = np.random.default_rng(0)
    cells["dx"][:] = rng.uniform(-0.05, 0.25, batch)
    cells["dy"][:] = rng.uniform(-0.08, 0.08, batch)
    cells["controller"][:] = np.arange(batch) % 2 if controllers == "mixed" else cell.CONTROLLERS.index(controllers)
    return cells


def measure(batch: int, dtype: str, duration: float, qp_solver: str = "fixed", controllers: str = "mixed") -> dict:
    from slidebal.devices import shard

    settings = Settings(duration=duration, dtype=dtype, qp_solver=qp_solver)
    cells = shard(spread_cells(batch, controllers))
    t0 = time.perf_counter()
    jax.block_until_ready(rollout_jax.rollout(cells, settings))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    metrics, _ = rollout_jax.rollout(cells, settings)
    jax.block_until_ready(metrics)
    wall = time.perf_counter() - t0
    steps = int(round(duration / settings.sim_dt))
    sliding = np.asarray(cells["controller"]) == cell.CONTROLLERS.index("sliding")
    control_steps = int(round(duration / (settings.sim_dt * settings.control_every)))
    unsolved = np.sum(np.asarray(metrics["qp_unsolved"])[sliding]) / max(1, np.sum(sliding) * control_steps)
    return dict(part="rollout", device=jax.devices()[0].device_kind, devices=jax.device_count(), batch=batch,
                dtype=dtype, controllers=controllers, steps=steps, rate=batch * steps / wall, compile_s=first - wall, wall_s=wall,
                fell_fraction=float(np.mean(np.asarray(metrics["fell"]))), qp_unsolved_fraction=float(unsolved),
                qp=rollout_jax.qp_call(settings))


def emit(record: dict, line: str, json_path: str | None) -> None:
    """Print a benchmark record's line as soon as it is measured and append the record to
    json_path (JSON lines), if given."""
    print(line, flush=True)
    if json_path:
        with open(json_path, "a") as f:
            f.write(json.dumps(record) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="slidebal bench rollout", description=__doc__)
    ap.add_argument("--batches", type=int, nargs="+", default=[256, 4096])
    ap.add_argument("--dtypes", nargs="+", default=["float32"], choices=["float32", "float64"])
    ap.add_argument("--duration", type=float, default=0.5, help="[s] simulated time per instance")
    ap.add_argument("--qp-solver", default="fixed", choices=SETTING_CHOICES["qp_solver"],
                    help="the controller's batch QP solver (Settings.qp_solver; pallas: a CUDA GPU)")
    ap.add_argument("--controllers", nargs="+", default=["mixed"], choices=CONTROLLER_MIXES,
                    help="the batch's controllers: both alternating, or all sliding or all static")
    ap.add_argument("--json", help="append JSON lines here")
    args = ap.parse_args(argv)
    for dtype, batch, controllers in itertools.product(args.dtypes, args.batches, args.controllers):
        rec = measure(batch, dtype, args.duration, args.qp_solver, controllers)
        emit(rec, f"{rec['device']:>24} B={batch:>7} {dtype} {controllers}: {rec['rate']:.3e} instance-steps/s "
                  f"(compile {rec['compile_s']:.1f} s, run {rec['wall_s']:.2f} s, fell {rec['fell_fraction']:.2f}, "
                  f"QP unsolved {rec['qp_unsolved_fraction']:.3f})", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
