"""The batch QP solvers compiled for an H100 without a GPU: XLA:GPU's ahead-of-time compilation
from a described device, then the kernels and memory traffic of one solver iteration read off the
optimized HLO. A development aid for the GPU rates (docs/benchmarks.md), where GPU time is scarce:
compile times, kernel counts and traffic per problem come from this machine, run times only from
a GPU.

Needs JAX's CUDA plugin, which slidebal does not depend on; install it apart from the project's
environment (with it present, JAX would try to start CUDA in every process) and point Python at it:

    pip install --target /opt/jaxcuda "jax-cuda12-plugin==$(python -c 'import jax; print(jax.__version__)')" \\
        jax-cuda12-pjrt nvidia-cuda-nvcc-cu12 nvidia-cuda-runtime-cu12 nvidia-cublas-cu12 \\
        nvidia-cudnn-cu12 nvidia-cufft-cu12 nvidia-cusolver-cu12 nvidia-cusparse-cu12 nvidia-nccl-cu12 \\
        nvidia-nvjitlink-cu12 nvidia-cuda-cupti-cu12 nvidia-cuda-nvrtc-cu12 nvidia-nvshmem-cu12
    JAX_SKIP_CUDA_CONSTRAINTS_CHECK=1 PYTHONPATH=/opt/jaxcuda python -m slidebal.qp.deviceless --solver fixed

(JAX_SKIP_CUDA_CONSTRAINTS_CHECK: the plugin's start-up check calls cuInit, which fails without a
driver.) The traffic of a kernel is the bytes of its results plus those of its operands, an
operand that the kernel only slices counted by its slices: an upper bound where a kernel reads an
operand in part otherwise, and blind to what the caches keep between kernels.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import re
import time
from typing import NamedTuple

import jax
import numpy as np

# An H100 SXM (80 GB HBM3) as XLA's GPU compiler describes a device (its GpuTargetConfig).
H100_TARGET = """
gpu_device_info {
  threads_per_block_limit: 1024 threads_per_warp: 32 shared_memory_per_block: 49152
  shared_memory_per_core: 233472 threads_per_core_limit: 2048 core_count: 132 fpus_per_core: 128
  block_dim_limit_x: 2147483647 block_dim_limit_y: 65535 block_dim_limit_z: 65535
  memory_bandwidth: 3352320000000 l2_cache_size: 52428800 clock_rate_ghz: 1.98
  device_memory_size: 84929347584 shared_memory_per_block_optin: 232448
  cuda_compute_capability { major: 9 } registers_per_core_limit: 65536 registers_per_block_limit: 65536
}
platform_name: "CUDA"
dnn_version_info { major: 9 minor: 7 }
device_description_str: "NVIDIA H100 80GB HBM3"
"""

H100_BANDWIDTH = float(re.search(r"memory_bandwidth: (\d+)", H100_TARGET).group(1))  # [B/s]

_BYTES = {"f64": 8, "f32": 4, "s32": 4, "u32": 4, "pred": 1, "s8": 1, "u8": 1}
_SHAPE = re.compile(r"\b(f64|f32|s32|u32|pred|s8|u8)\[([0-9,]*)\]")


class Kernel(NamedTuple):
    name: str
    bytes: int  # results + operands (module docstring)
    source: str = ""  # the Python function it came from, "file.py:function" (_frames)


def compile_for_h100(fn, *arrays):
    """(compiled executable, compile seconds) of jax.jit(fn) on the shapes and dtypes of arrays (each
    an array or a pytree of them), for one H100."""
    from jax.experimental import topologies

    topology = topologies.get_topology_desc(platform="cuda", target_config=H100_TARGET, topology="1x1x1")
    mesh = jax.sharding.Mesh(np.array(topology.devices), ("device",))
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    shapes = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=replicated), arrays)
    lowered = jax.jit(fn).lower(*shapes)
    start = time.perf_counter()
    compiled = lowered.compile()
    return compiled, time.perf_counter() - start


def _shape_bytes(text: str) -> int:
    return sum(_BYTES[dtype] * math.prod(int(d) for d in dims.split(",") if d) for dtype, dims in _SHAPE.findall(text))


def _computations(hlo: str) -> dict[str, str]:
    """Computation name -> its text (header line first)."""
    blocks = re.split(r"\n(?=(?:ENTRY )?%?[\w.\-]+ \()", hlo)
    named = (re.match(r"(?:ENTRY )?%?([\w.\-]+) \(", b) for b in blocks)
    return {m.group(1): b for m, b in zip(named, blocks) if m}


def _operand_bytes(fused: str) -> int:
    """Bytes a fused computation reads of its parameters (module docstring)."""
    lines = fused.split("\n")[1:]
    total = 0
    for line in lines:
        param = re.match(r"\s*%?([\w.\-]+) = (\S+) parameter\(", line)
        if not param:
            continue
        name = re.escape(param.group(1))
        uses = [u for u in lines if re.search(rf"[(, ]%?{name}[),]", u) and u is not line]
        if uses and all(re.search(r"= \S+ (?:dynamic-)?slice\(", u) for u in uses):
            total += sum(_shape_bytes(re.match(r"\s*(?:ROOT )?%?\S+ = (\S+)", u).group(1)) for u in uses)
        else:
            total += _shape_bytes(param.group(2))
    return total


def _frames(hlo: str) -> dict[int, str]:
    """Stack frame id -> "file.py:function" of its innermost call, from the tables an optimized
    module's text opens with (FileNames, FunctionNames, FileLocations, StackFrames)."""
    def table(title, row):
        block = re.search(rf"^{title}\n(.*?)(?:\n\n|\n(?=[A-Z%]))", hlo, re.M | re.S)
        return {int(m.group(1)): m.groups()[1:] for m in re.finditer(row, block.group(1), re.M)} if block else {}

    files = table("FileNames", r'^(\d+) "([^"]*)"')
    functions = table("FunctionNames", r'^(\d+) "([^"]*)"')
    locations = table("FileLocations", r"^(\d+) \{file_name_id=(\d+) function_name_id=(\d+)")
    frames = table("StackFrames", r"^(\d+) \{file_location_id=(\d+)")
    names = {}
    for frame, (location,) in frames.items():
        file, function = locations[int(location)]
        names[frame] = f"{os.path.basename(files[int(file)][0])}:{functions[int(function)][0].split('.')[-1]}"
    return names


def _kernels(computations: dict[str, str], name: str, frames: dict[int, str]) -> list[Kernel]:
    """The kernels (fusions and library calls) that the computation `name` launches itself, with
    their traffic and source (frames: _frames); not those of the loops and branches it runs."""
    kernels = []
    for line in computations[name].split("\n")[1:]:
        op = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = (.*?) (fusion|custom-call)\(", line)
        if not op:
            continue
        called = re.search(r"calls=%?([\w.\-]+)", line)
        reads = _operand_bytes(computations[called.group(1)]) if called else 0
        frame = re.search(r"stack_frame_id=(\d+)", line)
        source = frames.get(int(frame.group(1)), "") if frame else ""
        kernels.append(Kernel(op.group(1), reads + _shape_bytes(op.group(2)), source))
    return kernels


def loop_kernels(hlo: str) -> list[Kernel]:
    """The kernels of the first while loop's body of an optimized XLA:GPU HLO module (one
    iteration of a solver's loop), with their traffic."""
    body = re.search(r"while\(.*?body=%?([\w.\-]+)", hlo)
    if body is None:
        raise ValueError("the HLO module has no while loop")
    return _kernels(_computations(hlo), body.group(1), _frames(hlo))


class Loop(NamedTuple):
    depth: int  # loops around it
    body: str  # its body's computation
    kernels: list[Kernel]  # those one pass launches outside its inner loops

    @property
    def source(self) -> str:
        """The functions most of its kernels come from (an optimized module's loop names say nothing)."""
        common = collections.Counter(k.source for k in self.kernels if k.source).most_common(2)
        return ", ".join(name for name, _ in common)


def loops(hlo: str) -> tuple[list[Kernel], list[Loop]]:
    """(the kernels the module launches outside any loop, its while loops outermost first in
    program order), looking through conditionals' branches (each branch's kernels are counted as
    if both ran)."""
    computations, frames = _computations(hlo), _frames(hlo)
    found = []

    def visit(name, depth):  # -> the kernels of `name` and of its branches, its loops appended to found
        kernels = _kernels(computations, name, frames)
        for line in computations[name].split("\n")[1:]:
            body = re.search(r" while\(.*?body=%?([\w.\-]+)", line)
            if body:
                loop = Loop(depth, body.group(1), [])
                found.append(loop)
                loop.kernels.extend(visit(loop.body, depth + 1))
            branches = re.search(r" conditional\(.*?(?:true_computation=%?([\w.\-]+), false_computation=%?([\w.\-]+)"
                                 r"|branch_computations=\{([^}]*)\})", line)
            if branches:
                names = branches.group(3).split(",") if branches.group(3) else branches.group(1, 2)
                for branch in names:
                    kernels += visit(branch.strip().lstrip("%"), depth)
        return kernels

    entry = re.search(r"^ENTRY %?([\w.\-]+)", hlo, re.M).group(1)
    return visit(entry, 0), found


def gemm_fusions(hlo: str) -> int:
    """How many of the module's fusions are GEMMs (XLA:GPU's Triton GEMM fusions, each autotuned
    when compiled on a GPU)."""
    return len(re.findall(r'"kind":"__triton_nested_gemm_fusion"', hlo))


def _solver_problem(solver: str, batch: int, n: int, m: int, dtype: str):
    from slidebal.qp import solve_qp_fixed, solve_qp_pallas
    from slidebal.qp.random_qp import random_qp

    qp = random_qp(np.random.default_rng(0), n=n, m=m, batch=(batch,))
    arrays = [a.astype(dtype) for a in (qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub)]
    solve = {"fixed": solve_qp_fixed, "pallas": solve_qp_pallas}[solver]
    return (lambda *a: solve(*a).x), arrays


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slidebal.qp.deviceless", description=__doc__.split("\n\n")[0])
    parser.add_argument("--solver", choices=("fixed", "pallas"), default="fixed")
    parser.add_argument("--batch", type=int, default=262144)
    parser.add_argument("--n", type=int, default=12, help="variables (the condensed controller QP's: 12)")
    parser.add_argument("--m", type=int, default=29,
                        help="rows of G (the QP benchmark's shape: 29; the controller's own QP has 39)")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    parser.add_argument("--top", type=int, default=10, help="kernels to list, by traffic")
    args = parser.parse_args(argv)
    fn, arrays = _solver_problem(args.solver, args.batch, args.n, args.m, args.dtype)
    compiled, seconds = compile_for_h100(fn, *arrays)
    print(f"{args.solver}, n {args.n}, m {args.m}, {args.dtype}, batch {args.batch}: compiled for an H100 in {seconds:.1f} s")
    hlo = compiled.as_text()
    outside = loops(hlo)[0]
    print(f"outside its loops: {len(outside)} kernels, {sum(k.bytes for k in outside) / args.batch:.0f} bytes per problem")
    if args.solver == "pallas":
        return 0  # its iterations run inside a Triton kernel, which XLA does not see into
    kernels = loop_kernels(hlo)
    total = sum(k.bytes for k in kernels)
    print(f"one iteration: {len(kernels)} kernels, {total / args.batch:.0f} bytes per problem "
          f"({total / H100_BANDWIDTH * 1e3:.2f} ms at the H100's {H100_BANDWIDTH / 1e12:.2f} TB/s)")
    for k in sorted(kernels, key=lambda k: -k.bytes)[:args.top]:
        print(f"  {k.bytes / args.batch:8.0f} B/problem  {k.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
