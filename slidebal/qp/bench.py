"""Throughput benchmark of the batched JAX QP solvers against Clarabel, on random QPs of the
condensed controller shape (random_qp.controller_qps: n = 12, 29 rows of G, 24 bounds).

JAX: one jit per (batch, dtype) of the solver chosen, solve_qp (interior point with early exit,
"ipm"), solve_qp_fixed (fixed iterations, batch-minor, "fixed") or solve_qp_pallas (the same
iterations in one Pallas kernel, CUDA GPUs only, "pallas"), timed after compilation with
block_until_ready, best of `repeats`. Clarabel: the same problems one at a time through
solve_reference (NumPy, float64). Records are dicts; `main` prints a table and can write JSON
lines:

    python -m slidebal.qp.bench --batches 1 256 --dtypes float64 --json out.jsonl
    python -m slidebal.qp.bench --solver fixed --iterations 15 --batches 65536 --dtypes float32
    python -m slidebal.qp.bench --solver pallas --batches 262144 --dtypes float32 --reference-count 0
"""

import argparse
import json
import time

import jax
import numpy as np

from slidebal.qp.fixed import solve_qp_fixed
from slidebal.qp.pallas import solve_qp_pallas
from slidebal.qp.random_qp import controller_qps
from slidebal.qp.solver import solve_qp

# solver name -> a function of the batched QP and the solver's options
SOLVERS = {
    "ipm": lambda qp, **options: solve_qp(*qp, **options),
    "fixed": lambda qp, **options: solve_qp_fixed(qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, **options),
    "pallas": lambda qp, **options: solve_qp_pallas(qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, **options),
}


def _device_kind() -> str:
    return jax.devices()[0].device_kind


def bench_jax(batch: int, dtype: str, repeats: int = 5, seed: int = 0, solver: str = "ipm", **options) -> dict:
    """Solves per second of the jitted SOLVERS[solver] on `batch` controller QPs of `dtype`.
    `iterations` in the record is the mean count of steps taken (for "fixed" and "pallas": until
    solved)."""
    with jax.enable_x64(dtype == "float64"):
        qp = jax.device_put(controller_qps(np.random.default_rng(seed), batch, dtype))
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
        return dict(part="qp", solver=f"jax-{solver}", options=options, device=_device_kind(), batch=batch, dtype=dtype,
                    rate=batch / wall_s, compile_s=compile_s, wall_s=wall_s,
                    iterations=float(np.mean(solution.iterations)),
                    converged_fraction=float(np.mean(solution.converged)))


def bench_clarabel(count: int, seed: int = 0) -> dict:
    """Solves per second of Clarabel (solve_reference), one problem at a time, in float64."""
    from slidebal.qp.reference import solve_reference

    qp = controller_qps(np.random.default_rng(seed), count)
    start = time.perf_counter()
    solutions = [solve_reference(*[None if a is None else a[i] for a in qp]) for i in range(count)]
    wall_s = time.perf_counter() - start
    return dict(part="qp", solver="clarabel", device="cpu", batch=1, dtype="float64",
                rate=count / wall_s, compile_s=0.0, wall_s=wall_s, iterations=None,
                converged_fraction=float(np.mean([s.converged for s in solutions])))


def run_bench(batches=(1, 16, 256, 4096, 65536), dtypes=("float32", "float64"), repeats=5,
              reference_count=200, seed=0, solver="ipm", **options) -> list[dict]:
    """JAX records of `solver` for every (dtype, batch), then one Clarabel record (skipped if
    reference_count is 0). `options` go to the solver."""
    records = [bench_jax(batch, dtype, repeats, seed, solver, **options) for dtype in dtypes for batch in batches]
    if reference_count:
        records.append(bench_clarabel(reference_count, seed))
    return records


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


def main(argv=None) -> list[dict]:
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
    parser.add_argument("--block", type=int, default=None, help="solve_qp_pallas's members per program (default: its own)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="append records as JSON lines to this path")
    args = parser.parse_args(argv)
    if (args.iterations if args.solver == "ipm" else args.max_iter) is not None:
        parser.error("--max-iter applies to --solver ipm, --iterations to --solver fixed and pallas")
    if args.block is not None and args.solver != "pallas":
        parser.error("--block applies to --solver pallas")
    given = {"max_iter": args.max_iter} if args.solver == "ipm" else {"iterations": args.iterations, "block": args.block}
    options = {name: value for name, value in given.items() if value is not None}
    records = run_bench(args.batches, args.dtypes, args.repeats, args.reference_count, args.seed, args.solver,
                        **options)
    print(format_table(records))
    if args.json:
        with open(args.json, "a") as out:
            out.writelines(json.dumps(r) + "\n" for r in records)
    return records


if __name__ == "__main__":
    main()
