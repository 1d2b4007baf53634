"""`slidebal bench cpu`: the cpu backend's control steps per second on one core and episodes per
second on all cores, for each of its QP solvers (Settings.cpu_qp_solver).

Two records per solver, JSON lines with part "cpu", measure, solver, device (the CPU), cores, and:

    steps     one process, LOCKSTEP sliding-controller episodes of the lateral paper case (it
              recovers, so none stops early) of --duration s side by side: rate = their control
              steps / wall s, cpu_rate = the same per s of the process's CPU time
    episodes  `rollout` over --episodes cells of bench rollout's spread (both controllers, falls
              among them, each episode stopping at its fall) on the worker pool of all cores:
              rate = episodes / wall s, fell_fraction

Each is timed after a short run that compiles the functions (and starts the pool's workers).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from slidebal.sim import bench, cell, rollout_cpu
from slidebal.simulator import SETTING_CHOICES, Settings

LATERAL = dict(dx=0.0, dy=0.07)  # [m] sweeps/paper.toml's lateral case


def _device() -> dict:
    return dict(device=platform.processor() or platform.machine(), cores=os.cpu_count())


def steps(solver: str, duration: float) -> dict:
    """Control steps per second of one process running rollout_cpu.LOCKSTEP episodes side by side."""
    cells = [cell.scalars(LATERAL)] * rollout_cpu.LOCKSTEP
    rollout_cpu.episodes_cpu(cells, Settings(duration=0.01, cpu_qp_solver=solver))
    settings = Settings(duration=duration, cpu_qp_solver=solver)
    wall, cpu = time.perf_counter(), time.process_time()
    results = rollout_cpu.episodes_cpu(cells, settings)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    count = len(cells) * settings.control_steps
    return dict(part="cpu", measure="steps", solver=solver, **_device(), lanes=len(cells), duration=duration,
                control_steps=count, rate=count / wall, cpu_rate=count / cpu, wall_s=wall, cpu_s=cpu,
                fell_fraction=float(np.mean([m["fell"] for m, _ in results])))


def episodes(solver: str, duration: float, count: int) -> dict:
    """Episodes per second of `rollout` on the worker pool of all cores."""
    cells = bench.spread_cells(count)
    rollout_cpu.rollout(cells, Settings(duration=0.01, cpu_qp_solver=solver))
    wall = time.perf_counter()
    metrics = rollout_cpu.rollout(cells, Settings(duration=duration, cpu_qp_solver=solver))
    wall = time.perf_counter() - wall
    return dict(part="cpu", measure="episodes", solver=solver, **_device(), workers=rollout_cpu.worker_count(),
                episodes=count, duration=duration, rate=count / wall, wall_s=wall,
                fell_fraction=float(np.mean(metrics["fell"])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="slidebal bench cpu", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--solvers", nargs="+", default=list(SETTING_CHOICES["cpu_qp_solver"]),
                    choices=SETTING_CHOICES["cpu_qp_solver"], help="the cpu backend's QP solvers to time")
    ap.add_argument("--duration", type=float, default=1.0, help="[s] simulated time per episode")
    ap.add_argument("--episodes", type=int, default=16, help="episodes of the all-cores record (0: none)")
    ap.add_argument("--json", help="append JSON lines here")
    args = ap.parse_args(argv)
    for solver in args.solvers:
        records = [steps(solver, args.duration)] + ([episodes(solver, args.duration, args.episodes)] if args.episodes else [])
        for rec in records:
            unit = "control steps/s" if rec["measure"] == "steps" else "episodes/s"
            bench.emit(rec, f"cpu {rec['measure']:>8} {solver:>8}: {rec['rate']:.4g} {unit} ({rec['wall_s']:.2f} s wall, "
                            f"fell {rec['fell_fraction']:.2f})", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
