"""The HLO reading of slidebal.qp.deviceless (its compiling needs JAX's CUDA plugin: not here)."""

import pytest

from slidebal.qp.deviceless import loop_kernels, loops
from slidebal.sim.deviceless import report

# A loop body of two kernels on a batch of 1024 float32 problems, in XLA's optimized-HLO text form:
# one reads G (29 x 12) and x (12) and writes G x (29); the other only slices row 3 of G.
HLO = """HloModule jit_solve, is_scheduled=true

%fused_reduce (param_0.1: f32[29,12,1024], param_1.2: f32[12,1024]) -> f32[29,1024] {
  %param_0.1 = f32[29,12,1024]{2,1,0} parameter(0), metadata={scheduling_name="param_0.1"}
  %param_1.2 = f32[12,1024]{1,0} parameter(1), metadata={scheduling_name="param_1.2"}
  %broadcast.3 = f32[29,12,1024]{2,1,0} broadcast(%param_1.2), dimensions={1,2}
  %multiply.4 = f32[29,12,1024]{2,1,0} multiply(%param_0.1, %broadcast.3)
  %constant.5 = f32[] constant(0)
  ROOT %reduce.6 = f32[29,1024]{1,0} reduce(%multiply.4, %constant.5), dimensions={1}, to_apply=%add
}

%fused_slice (param_0.7: f32[29,12,1024]) -> f32[1,12,1024] {
  %param_0.7 = f32[29,12,1024]{2,1,0} parameter(0), metadata={scheduling_name="param_0.7"}
  ROOT %slice.8 = f32[1,12,1024]{2,1,0} slice(%param_0.7), slice={[3:4], [0:12], [0:1024]}
}

%body.9 (arg_tuple.10: (s32[], f32[29,12,1024], f32[12,1024])) -> (s32[], f32[29,12,1024], f32[12,1024]) {
  %arg_tuple.10 = (s32[], f32[29,12,1024]{2,1,0}, f32[12,1024]{1,0}) parameter(0)
  %get-tuple-element.11 = f32[29,12,1024]{2,1,0} get-tuple-element(%arg_tuple.10), index=1
  %get-tuple-element.12 = f32[12,1024]{1,0} get-tuple-element(%arg_tuple.10), index=2
  %loop_reduce_fusion = f32[29,1024]{1,0} fusion(%get-tuple-element.11, %get-tuple-element.12), kind=kLoop, calls=%fused_reduce, metadata={op_name="while/body/reduce_sum"}
  %loop_slice_fusion = f32[1,12,1024]{2,1,0} fusion(%get-tuple-element.11), kind=kLoop, calls=%fused_slice
  ROOT %tuple.13 = (s32[], f32[29,12,1024]{2,1,0}, f32[12,1024]{1,0}) tuple(%get-tuple-element.11, %get-tuple-element.12)
}

ENTRY %main.14 (Arg_0.15: f32[29,12,1024], Arg_1.16: f32[12,1024]) -> f32[12,1024] {
  %tuple.17 = (s32[], f32[29,12,1024]{2,1,0}, f32[12,1024]{1,0}) tuple(%c, %Arg_0.15, %Arg_1.16)
  %while.18 = (s32[], f32[29,12,1024]{2,1,0}, f32[12,1024]{1,0}) while(%tuple.17), condition=%cond, body=%body.9
  ROOT %get-tuple-element.19 = f32[12,1024]{1,0} get-tuple-element(%while.18), index=2
}
"""


def test_loop_kernels_count_results_operands_and_only_the_slices_of_a_sliced_operand():
    kernels = {k.name: k.bytes for k in loop_kernels(HLO)}
    batch = 1024 * 4  # [B] one float32 entry of every problem
    assert kernels == {"loop_reduce_fusion": (29 * 12 + 12 + 29) * batch, "loop_slice_fusion": (12 + 12) * batch}


def test_a_module_without_a_loop_is_refused():
    with pytest.raises(ValueError, match="no while loop"):
        loop_kernels(HLO.split("%body.9")[0])


# An outer loop (a time step) whose body launches one kernel and a conditional; one branch runs an
# inner loop (a solver) of one kernel, the other launches a kernel of its own. Outside: one kernel.
# The solver's kernel names its source (a stack frame of the tables at the top).
NESTED = """HloModule jit_run, is_scheduled=true

FileNames
1 "/work/slidebal/qp/fixed.py"

FunctionNames
1 "_iterate.<locals>.iteration"

FileLocations
1 {file_name_id=1 function_name_id=1 line=3 end_line=3 column=1 end_column=9}

StackFrames
1 {file_location_id=1 parent_frame_id=1}

%fused_a (p.1: f32[8,1024]) -> f32[8,1024] {
  %p.1 = f32[8,1024]{1,0} parameter(0)
  ROOT %n.0 = f32[8,1024]{1,0} negate(%p.1)
}

%inner_body (t.2: (s32[], f32[8,1024])) -> (s32[], f32[8,1024]) {
  %t.2 = (s32[], f32[8,1024]{1,0}) parameter(0)
  %g.3 = f32[8,1024]{1,0} get-tuple-element(%t.2), index=1
  %solver_fusion = f32[8,1024]{1,0} fusion(%g.3), kind=kLoop, calls=%fused_a, metadata={stack_frame_id=1}
}

%solve_branch (t.4: (s32[], f32[8,1024])) -> (s32[], f32[8,1024]) {
  %t.4 = (s32[], f32[8,1024]{1,0}) parameter(0)
  %w.5 = (s32[], f32[8,1024]{1,0}) while(%t.4), condition=%cond, body=%inner_body
}

%skip_branch (t.6: (s32[], f32[8,1024])) -> (s32[], f32[8,1024]) {
  %t.6 = (s32[], f32[8,1024]{1,0}) parameter(0)
  %g.7 = f32[8,1024]{1,0} get-tuple-element(%t.6), index=1
  %skip_fusion = f32[8,1024]{1,0} fusion(%g.7), kind=kLoop, calls=%fused_a
}

%outer_body (t.8: (s32[], f32[8,1024])) -> (s32[], f32[8,1024]) {
  %t.8 = (s32[], f32[8,1024]{1,0}) parameter(0)
  %g.9 = f32[8,1024]{1,0} get-tuple-element(%t.8), index=1
  %step_fusion = f32[8,1024]{1,0} fusion(%g.9), kind=kLoop, calls=%fused_a
  %c.10 = (s32[], f32[8,1024]{1,0}) conditional(%pred, %t.8, %t.8), true_computation=%solve_branch, false_computation=%skip_branch
}

ENTRY %main.11 (a.12: f32[8,1024]) -> f32[8,1024] {
  %a.12 = f32[8,1024]{1,0} parameter(0)
  %setup_fusion = f32[8,1024]{1,0} fusion(%a.12), kind=kLoop, calls=%fused_a
  %w.13 = (s32[], f32[8,1024]{1,0}) while(%tuple), condition=%cond, body=%outer_body
}
"""


def test_loops_nest_through_conditionals_and_count_each_pass_once():
    outside, found = loops(NESTED)
    assert [k.name for k in outside] == ["setup_fusion"]
    assert [(loop.depth, loop.body, [k.name for k in loop.kernels]) for loop in found] == [
        (0, "outer_body", ["step_fusion", "skip_fusion"]), (1, "inner_body", ["solver_fusion"])]
    assert all(k.bytes == 2 * 8 * 1024 * 4 for k in outside + found[0].kernels)  # reads and writes (8, B) float32
    lines = report(NESTED, batch=1024)
    assert lines[0] == "4 kernels, 0 of them GEMM fusions"
    assert lines[1:] == ["outside the loops: 1 kernels, 64 B/instance", "  loop outer_body, a pass: 2 kernels, 128 B/instance",
                         "    loop fixed.py:iteration, a pass: 1 kernels, 64 B/instance"]


def test_each_loop_names_the_functions_it_moves_the_most_bytes_for():
    lines = report(NESTED, batch=1024, sources=2)
    assert lines[1:] == ["outside the loops: 1 kernels, 64 B/instance", "  ?: 1 kernels, 64 B/instance",
                         "  loop outer_body, a pass: 2 kernels, 128 B/instance", "    ?: 2 kernels, 128 B/instance",
                         "    loop fixed.py:iteration, a pass: 1 kernels, 64 B/instance",
                         "      fixed.py:iteration: 1 kernels, 64 B/instance"]
