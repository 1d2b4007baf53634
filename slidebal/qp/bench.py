"""Throughput benchmark of the batched JAX QP solvers against Clarabel, on random QPs of the
condensed controller shape the benchmark is specified on (random_qp.controller_qps: n = 12, 29
rows of G, 24 bounds; the controller's own QP now has 48 rows), or with
--problems episode on the QPs the sliding controller really builds (slidebal.sim: the condensed
QPs of cpu episodes of the paper's three cases, EPISODE_SECONDS each, repeated to fill the batch;
solved with the controller's options, episode.QP_OPTIONS). Those are worse conditioned than the
random ones (docs/benchmarks.md, "Float32 and the controller's QPs"). --problems states is the stress test
of sim/qp_stress.py: as many distinct QPs as the largest batch, each the controller's at a state
of those episodes with its hinge angles and speeds perturbed. Every JAX record counts the solves
per status and the answers the controller would act on (its fallback, controllers/qp_fallback.py)
that are not finite.

JAX: one jit per (batch, dtype) of the solver chosen, solve_qp (interior point with early exit,
"ipm"), solve_qp_fixed (fixed iterations, batch-minor, "fixed") or solve_qp_pallas (the same
solver in two Pallas kernels, CUDA GPUs only, "pallas"), timed after compilation with
block_until_ready, best of `repeats`. Clarabel: the same problems one at a time through
solve_reference (NumPy, float64). Records are dicts; `measure` prints a table, can write JSON
lines and returns them; `main` (the command, `slidebal bench qp`) returns its exit status:

    python -m slidebal.qp.bench --batches 1 256 --dtypes float64 --json out.jsonl
    python -m slidebal.qp.bench --solver fixed --iterations 15 --batches 65536 --dtypes float32
    python -m slidebal.qp.bench --solver pallas --batches 262144 --dtypes float32 --reference-count 0
    python -m slidebal.qp.bench --solver pallas --block 32 128 --warps 1 4 --batches 262144 --dtypes float32
    python -m slidebal.qp.bench --problems episode --solver fixed --batches 262144 --dtypes float32
    python -m slidebal.qp.bench --problems states --solver fixed --batches 1000000 --dtypes float64 \
        --repeats 1 --reference-count 0
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import numpy as np

from slidebal.controllers import qp_fallback
from slidebal.qp.fixed import solve_qp_fixed
from slidebal.qp.pallas import solve_qp_pallas
from slidebal.qp.random_qp import controller_qps
from slidebal.qp.solver import solve_qp
from slidebal.qp.types import QP

EPISODE_CASES = ((0.0, 0.07), (0.23, 0.0), (0.2, 0.06))  # [m] (dx, dy): sweeps/paper.toml's three cases
EPISODE_SECONDS = 0.5

# solver name -> a function of the batched QP and the solver's options
SOLVERS = {
    "ipm": lambda qp, **options: solve_qp(*qp, **options),
    "fixed": lambda qp, **options: solve_qp_fixed(qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, **options),
    "pallas": lambda qp, **options: solve_qp_pallas(qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, **options),
}


def _device_kind() -> str:
    return jax.devices()[0].device_kind


def episode_qps() -> QP:
    """The condensed QPs of cpu episodes of EPISODE_CASES, EPISODE_SECONDS each (float64)."""
    from slidebal.sim import cell, rollout_cpu
    from slidebal.simulator import Settings

    cells = [cell.scalars(dict(dx=dx, dy=dy)) for dx, dy in EPISODE_CASES]
    return rollout_cpu.recorded_qps(cells, Settings(duration=EPISODE_SECONDS))


def _problems(kind: str, batch: int, dtype: str, seed: int, recorded: QP | None) -> QP:
    """`batch` QPs of `dtype`: random ones, or the recorded (episode, states) QPs repeated in order."""
    if kind == "random":
        return controller_qps(np.random.default_rng(seed), batch, dtype)
    rows = np.arange(batch) % len(recorded.q)
    return QP(*(None if a is None else a[rows].astype(dtype) for a in recorded))


def controller_options(solver: str, dtype: str = "float64") -> dict:
    """The controller's QP options in the form SOLVERS[solver] takes (episode.QP_OPTIONS, the cpu
    backend's; episode.fixed_qp_options(dtype), the jax backend's)."""
    from slidebal.sim import episode

    return dict(episode.QP_OPTIONS) if solver == "ipm" else episode.fixed_qp_options(dtype)  # a cap / fixed iterations


def bench_jax(qp: QP, dtype: str, repeats: int = 5, solver: str = "ipm", problems="random", **options) -> dict:
    """Solves per second of the jitted SOLVERS[solver] on the batch `qp` of `dtype` (_problems,
    of kind `problems`). `iterations` in the record is the mean count of steps taken (for "fixed"
    and "pallas": until solved); statuses, fallbacks and nonfinite: qp_stress.counts."""
    from slidebal.sim import qp_stress

    batch = len(qp.q)
    with jax.enable_x64(dtype == "float64"):
        qp = jax.device_put(qp)
        solve = jax.jit(lambda qp: SOLVERS[solver](qp, **options))
        start = time.perf_counter()
        solution = jax.block_until_ready(solve(qp))
        compile_s = time.perf_counter() - start
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(solve(qp))
            walls.append(time.perf_counter() - start)
        wall_s = min(walls)
        qddot, fallback = jax.jit(jax.vmap(qp_fallback.qddot))(qp, solution.x, solution.converged)
        return qp_stress.counts(solution.status, qddot, fallback) | dict(part="qp", solver=f"jax-{solver}", problems=problems, options=options, device=_device_kind(),
                    batch=batch, dtype=dtype,
                    rate=batch / wall_s, compile_s=compile_s, wall_s=wall_s,
                    iterations=float(np.mean(solution.iterations)),
                    converged_fraction=float(np.mean(solution.converged)))


def bench_clarabel(count: int, seed: int = 0, problems="random", recorded: QP | None = None) -> dict:
    """Solves per second of Clarabel (solve_reference), one problem at a time, in float64."""
    from slidebal.qp.reference import solve_reference

    qp = _problems(problems, count, "float64", seed, recorded)
    start = time.perf_counter()
    solutions = [solve_reference(*[None if a is None else a[i] for a in qp]) for i in range(count)]
    wall_s = time.perf_counter() - start
    return dict(part="qp", solver="clarabel", problems=problems, device="cpu", batch=1, dtype="float64",
                rate=count / wall_s, compile_s=0.0, wall_s=wall_s, iterations=None,
                converged_fraction=float(np.mean([s.converged for s in solutions])))


def iter_bench(batches=(1, 16, 256, 4096, 65536), dtypes=("float32", "float64"), repeats=5,
               reference_count=200, seed=0, solver="ipm", problems="random", variants=({},), **options):
    """JAX records of `solver` for every (dtype, batch) and, on the same problems, each of
    `variants` (option dicts laid over `options`: the Pallas kernel's layouts, say), then one
    Clarabel record (skipped if reference_count is 0), each yielded as soon as it is measured.
    `options` go to the solver (for episode problems, over the controller's)."""
    recorded, own = None, problems in ("episode", "states")  # own: the controller's QPs, with its options
    if problems == "episode":
        recorded = episode_qps()
    if problems == "states":
        from slidebal.sim import qp_stress

        recorded = qp_stress.state_qps(max(batches), EPISODE_SECONDS, EPISODE_CASES, seed)
    for dtype in dtypes:
        for batch in batches:
            qp = _problems(problems, batch, dtype, seed, recorded)
            for variant in variants:
                chosen = (controller_options(solver, dtype) if own else {}) | options | variant
                yield bench_jax(qp, dtype, repeats, solver, problems, **chosen)
    if reference_count:
        yield bench_clarabel(reference_count, seed, problems, recorded)


_COLUMNS = ("solver", "device", "dtype", "batch", "rate", "wall_s", "compile_s", "iterations", "converged_fraction")


def format_table(records) -> str:
    """A fixed-width text table of benchmark records."""
    def cell(key, value):
        if key == "rate":
            return f"{value:,.0f}/s"
        if value is None:
            return "-"
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    rows = [_COLUMNS] + [tuple(cell(k, r[k]) for k in _COLUMNS) for r in records]
    widths = [max(len(row[i]) for row in rows) for i in range(len(_COLUMNS))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in rows)


def measure(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(prog="python -m slidebal.qp.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 256, 4096, 65536])
    parser.add_argument("--dtypes", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference-count", type=int, default=200, help="Clarabel solves (0: skip)")
    parser.add_argument("--solver", choices=sorted(SOLVERS), default="ipm",
                        help="ipm: solve_qp; fixed: solve_qp_fixed; pallas: solve_qp_pallas (CUDA GPU)")
    parser.add_argument("--max-iter", type=int, default=None, help="solve_qp's max_iter (default: its own)")
    parser.add_argument("--iterations", type=int, default=None,
                        help="solve_qp_fixed's and solve_qp_pallas's iterations (default: theirs)")
    parser.add_argument("--block", type=int, nargs="+", default=None,
                        help="solve_qp_pallas's members per program (default: its own; several: each, with "
                             "each of --warps)")
    parser.add_argument("--warps", type=int, nargs="+", default=None,
                        help="solve_qp_pallas's warps per program (default: its own)")
    parser.add_argument("--problems", choices=["random", "episode", "states"], default="random",
                        help="random QPs of the controller's shape, the controller's own from cpu episodes, or "
                             "its own at perturbed states of those episodes (as many as the largest batch)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="append records as JSON lines to this path")
    args = parser.parse_args(argv)
    if (args.iterations if args.solver == "ipm" else args.max_iter) is not None:
        parser.error("--max-iter applies to --solver ipm, --iterations to --solver fixed and pallas")
    if (args.block, args.warps) != (None, None) and args.solver != "pallas":
        parser.error("--block and --warps apply to --solver pallas")
    given = {"max_iter": args.max_iter} if args.solver == "ipm" else {"iterations": args.iterations}
    options = {name: value for name, value in given.items() if value is not None}
    variants = [{name: value for name, value in (("block", block), ("warps", warps)) if value is not None}
                for block in args.block or [None] for warps in args.warps or [None]]
    records = []
    for record in iter_bench(args.batches, args.dtypes, args.repeats, args.reference_count, args.seed,
                             args.solver, args.problems, variants, **options):
        records.append(record)  # written at once, so that a run cut short keeps what it measured
        print(format_table([record]).splitlines()[1], file=sys.stderr, flush=True)
        if args.json:
            with open(args.json, "a") as out:
                out.write(json.dumps(record) + "\n")
    print(format_table(records))
    return records


def main(argv=None) -> int:
    measure(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
