"""The sweep's compiled program for an H100, on a machine without a GPU: the closed loop of
`slidebal bench rollout` (rollout_jax.program on its cells) compiled by slidebal.qp.deviceless,
then its kernels read off the optimized HLO: how many the program has, how many are GEMMs (each
autotuned when compiled on a GPU), and for each loop the kernels and bytes per instance of one
pass (with --sources N, under each loop the N functions whose kernels move the most bytes).
Kernel launches set the pace of a control step where the batch leaves the GPU far from full; run
times are for a GPU. Needs JAX's CUDA plugin (slidebal.qp.deviceless's docstring):

    JAX_SKIP_CUDA_CONSTRAINTS_CHECK=1 PYTHONPATH=/opt/jaxcuda python -m slidebal.sim.deviceless --batch 3362 --dtype float64
"""

from __future__ import annotations

import argparse
import collections

import jax

from slidebal.qp import deviceless
from slidebal.sim import bench, rollout_jax
from slidebal.simulator import SETTING_CHOICES, Settings


def report(hlo: str, batch: int, sources: int = 0) -> list[str]:
    """Lines: the program's kernels and GEMM fusions, those outside its loops, and each loop's
    kernels and bytes per instance a pass (indented by depth), each followed by the `sources`
    functions its kernels move the most bytes for ("?": no stack frame)."""
    outside, loops = deviceless.loops(hlo)
    kernels = len(outside) + sum(len(loop.kernels) for loop in loops)

    def traffic(ks):  # [B] per instance
        return sum(k.bytes for k in ks) / batch

    def line(depth, name, ks):
        return f"{'  ' * depth}{name}: {len(ks)} kernels, {traffic(ks):,.0f} B/instance"

    def block(depth, name, ks):
        by_source = collections.defaultdict(list)
        for k in ks:
            by_source[k.source or "?"].append(k)
        heaviest = sorted(by_source.items(), key=lambda item: -traffic(item[1]))[:sources]
        return [line(depth, name, ks)] + [line(depth + 1, source, group) for source, group in heaviest]

    lines = [f"{kernels} kernels, {deviceless.gemm_fusions(hlo)} of them GEMM fusions",
             *block(0, "outside the loops", outside)]
    for loop in loops:
        lines += block(loop.depth + 1, f"loop {loop.source or loop.body}, a pass", loop.kernels)
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slidebal.sim.deviceless", description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=3362, help="instances (sweeps/basin.toml in one batch: 3362)")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float64")
    parser.add_argument("--duration", type=float, default=3.0, help="[s] episode length")
    parser.add_argument("--qp-solver", default="fixed", choices=SETTING_CHOICES["qp_solver"])
    parser.add_argument("--controllers", default="mixed", choices=bench.CONTROLLER_MIXES)
    parser.add_argument("--sources", type=int, default=0, metavar="N",
                        help="under each loop, the N functions its kernels move the most bytes for")
    args = parser.parse_args(argv)
    settings = Settings(duration=args.duration, dtype=args.dtype, qp_solver=args.qp_solver)
    with jax.enable_x64(args.dtype == "float64"):
        cells = bench.spread_cells(args.batch, args.controllers)
        compiled, seconds = deviceless.compile_for_h100(rollout_jax.program(settings), cells)
    print(f"sweep program, B {args.batch}, {args.dtype}, {args.duration} s, qp {args.qp_solver}: "
          f"compiled for an H100 in {seconds:.1f} s")
    print("\n".join(report(compiled.as_text(), args.batch, args.sources)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
