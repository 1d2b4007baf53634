"""solve_qp_pallas: its kernel run by Pallas's interpreter on the CPU against solve_qp_fixed (the
same iteration in XLA) and Clarabel, and its lowering to Triton (built here, compiled only on a
GPU)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slidebal.qp import Status, bench, solve_qp_fixed, solve_qp_pallas, solve_reference
from slidebal.qp import fixed as fixed_module
from slidebal.qp import pallas as pallas_module
from slidebal.qp.checks import objective
from slidebal.qp.random_qp import controller_qps, random_qp
from slidebal.qp.types import QP

pytestmark = [pytest.mark.usefixtures("x64"),
              pytest.mark.slow]  # the kernel in Pallas's interpreter on a CPU: 54 s of CPU a program

# iterations is an argument of every call, so that one program serves every count
pallas = jax.jit(lambda P, q, G, h, lb, ub, iterations: solve_qp_pallas(
    P, q, G, h, lb, ub, iterations=iterations, block=32, interpret=True))
fixed = jax.jit(lambda P, q, G, h, lb, ub, iterations: solve_qp_fixed(
    P, q, G, h, lb, ub, iterations=iterations))
ELASTIC = dict(iterations=25, elastic=True, penalty=1e5)
elastic_pallas = jax.jit(lambda P, q, G, h, lb, ub, warm: solve_qp_pallas(
    P, q, G, h, lb, ub, warm_start=warm, block=32, interpret=True, **ELASTIC))
elastic_fixed = jax.jit(lambda P, q, G, h, lb, ub, warm: solve_qp_fixed(
    P, q, G, h, lb, ub, warm_start=warm, **ELASTIC))


def _member(qp, i):
    return type(qp)(*[None if a is None else np.asarray(a)[i] for a in qp])


def _args(qp):
    return qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub


def _numpy(solution):
    return jax.tree.map(np.asarray, solution)


def _infeasible(qp):
    """qp with its last row of G replaced by the negated first, 1 beyond it: no x satisfies both
    where the first row is present."""
    G = np.concatenate([qp.G[:, :-1], -qp.G[:, :1]], axis=1)
    h = np.concatenate([qp.h[:, :-1], -qp.h[:, :1] - 1.0], axis=1)
    return qp._replace(G=G, h=h)


def _assert_same(a, b, tol):
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    for name in ("x", "z", "z_box"):
        u, v = getattr(a, name), getattr(b, name)
        assert np.all(np.abs(u - v) <= tol * (1.0 + np.abs(v))), (name, np.max(np.abs(u - v)))


@pytest.fixture(scope="module", autouse=True)
def _on_cpu():  # the interpreter runs on the CPU even where a GPU is the default device
    with jax.default_device(jax.devices("cpu")[0]):
        yield


@pytest.fixture(scope="module")
def problems():
    """60 controller QPs in float64 (two blocks of 32, the second padded): 20 as drawn, 10 with
    q scaled up (several bounds active), 30 with about a quarter of the entries of h, lb and ub
    infinite (those rows absent)."""
    rng = np.random.default_rng(1)
    qp = controller_qps(rng, 60)
    index = np.arange(60)[:, None]
    q = np.where((index >= 20) & (index < 30), 30.0, 1.0) * qp.q

    def drop(v, sign):
        return np.where((index >= 30) & (rng.random(v.shape) < 0.25), sign * np.inf, v)

    return qp._replace(q=q, h=drop(qp.h, 1.0), lb=drop(qp.lb, -1.0), ub=drop(qp.ub, 1.0))


@pytest.fixture(scope="module")
def solved(problems):
    return _numpy(pallas(*_args(problems), 15))


def test_the_problems_have_absent_rows(problems):
    for v in (problems.h, problems.lb, problems.ub):
        assert 0.1 < np.mean(~np.isfinite(v[30:])) < 0.4 and np.all(np.isfinite(v[:30]))


def test_agrees_with_solve_qp_fixed(problems, solved):
    assert solved.x.dtype == np.float64 and solved.x.shape == (60, 12) and solved.z.shape == (60, 29)
    assert np.all(solved.status == Status.SOLVED)
    _assert_same(solved, _numpy(fixed(*_args(problems), 15)), 1e-6)


def test_matches_clarabel_objective(problems, solved):
    for i in range(len(problems.q)):
        member = _member(problems, i)
        f, f_ref = objective(member, solved.x[i]), objective(member, solve_reference(*member).x)
        assert abs(f - f_ref) <= 1e-6 * max(1.0, abs(f_ref)), (i, f, f_ref)


@pytest.mark.parametrize("elastic", [False, True])
def test_the_scaling_and_start_are_fixed_pys(problems, elastic):
    """No iteration: the scaled problem, its scaling and the starting point of the two kernels
    against scaling.equilibrate's and fixed._initial_iterate's, cold (plain) and warm (elastic)."""
    B, n = problems.q.shape
    qp = QP(*(jnp.asarray(a) for a in (problems.P, problems.q, problems.G, problems.h)),
            jnp.zeros((B, 0, n)), jnp.zeros((B, 0)), jnp.asarray(problems.lb), jnp.asarray(problems.ub))
    warm = (jnp.asarray(0.1 * problems.q), jnp.ones_like(problems.h)) if elastic else (None, None)
    options = dict(iterations=0, tol=1e-8, delta=1e-9, penalty=1e5, elastic=elastic, ruiz_passes=3, scale_cost=True)
    kernels, xla = [_numpy(jax.jit(lambda qp, warm: solve(qp, *warm, **options))(qp, warm))
                    for solve in (pallas_module._PallasSolve(32, 1, True), fixed_module._scale_and_iterate)]
    assert jax.tree.structure(kernels) == jax.tree.structure(xla)
    for a, b in zip(jax.tree.leaves(kernels), jax.tree.leaves(xla)):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_traced_iteration_counts_agree_with_solve_qp_fixed(problems):
    """Too few iterations: MAX_ITER with finite output; infeasible members (their last row
    contradicts the first, where the first is present): PRIMAL_INFEASIBLE, from the last
    direction; both without recompiling."""
    capped = _numpy(pallas(*_args(problems), 2))
    assert np.all(capped.status == Status.MAX_ITER) and np.all(np.isfinite(capped.x))
    _assert_same(capped, _numpy(fixed(*_args(problems), 2)), 1e-6)
    infeasible = _infeasible(problems)
    solved = _numpy(pallas(*_args(infeasible), 30))
    assert np.all(solved.status[np.isfinite(problems.h[:, 0])] == Status.PRIMAL_INFEASIBLE)
    _assert_same(solved, _numpy(fixed(*_args(infeasible), 30)), 1e-6)


def test_float32_agrees_with_solve_qp_fixed():
    qp = random_qp(np.random.default_rng(2), n=4, m=6, batch=(40,))
    args = [a.astype(np.float32) for a in _args(qp)]
    solved, reference = _numpy(pallas(*args, 15)), _numpy(fixed(*args, 15))
    assert solved.x.dtype == np.float32 and np.all(solved.status == Status.SOLVED)
    np.testing.assert_array_equal(solved.status, reference.status)
    np.testing.assert_allclose(solved.x, reference.x, rtol=1e-3, atol=1e-3)


def test_elastic_mode_agrees_with_solve_qp_fixed(problems):
    """The elastic mode, as the controller runs it (penalty far above the multipliers, warm
    start): on the feasible problems the hard solution, on the infeasible ones (the last row
    contradicts the first) a solved relaxation; the kernel's iterates as fixed.py's."""
    infeasible = _infeasible(problems)
    warm = (np.zeros_like(problems.q), np.zeros_like(problems.h))
    relaxed = [_numpy(elastic_pallas(*_args(qp), warm)) for qp in (problems, infeasible)]
    for qp, solution in zip((problems, infeasible), relaxed):
        assert np.all(solution.status == Status.SOLVED)
        _assert_same(solution, _numpy(elastic_fixed(*_args(qp), warm)), 1e-6)
    hard = _numpy(fixed(*_args(problems), 30))
    for i in range(len(problems.q)):  # the penalty is exact: the hard problem's objective
        member = _member(problems, i)
        f, f_hard = objective(member, relaxed[0].x[i]), objective(member, hard.x[i])
        assert abs(f - f_hard) <= 1e-6 * max(1.0, abs(f_hard)), (i, f, f_hard)
    violation = np.max(np.einsum("bij,bj->bi", infeasible.G, relaxed[1].x) - infeasible.h, axis=1)
    assert np.all(violation[np.isfinite(problems.h[:, 0])] > 1e-3)  # the relaxation breaks a row


def test_the_controllers_own_qps_agree_with_solve_qp_fixed(monkeypatch):
    """The QPs the sliding controller builds in cpu episodes of the three paper cases (48 rows of
    G, padded to 64 in the kernel), with the controller's options (elastic, unscaled, 20
    iterations): the kernel's statuses, iteration counts and x are solve_qp_fixed's."""
    monkeypatch.setattr(bench, "EPISODE_SECONDS", 0.02)  # 10 control steps per case
    qp, options = bench.episode_qps(), bench.controller_options("pallas")
    assert qp.G.shape[1:] == (48, 12)
    kernel = jax.jit(lambda qp: solve_qp_pallas(*_args(qp), block=32, interpret=True, **options))
    reference = jax.jit(lambda qp: solve_qp_fixed(*_args(qp), **options))
    a, b = _numpy(kernel(qp)), _numpy(reference(qp))
    assert np.mean(b.status == Status.SOLVED) > 0.9
    _assert_same(a, b, 1e-6)


def test_rejects_what_the_kernel_cannot_run(problems):
    with pytest.raises(ValueError, match="power of 2"):
        solve_qp_pallas(*_args(problems), block=48, interpret=True)
    with pytest.raises(ValueError, match="warps must be a power of 2"):
        solve_qp_pallas(*_args(problems), warps=3, interpret=True)
    with pytest.raises(ValueError, match="row of G"):
        solve_qp_pallas(problems.P, problems.q, problems.G[:, :0], problems.h[:, :0], problems.lb, problems.ub)


@pytest.mark.parametrize("dtype, elastic", [("float32", False), ("float64", False), ("float32", True)])
def test_the_benchmarks_solver_lowers_to_triton(dtype, elastic):
    """Every operation of the kernels (the cold start's and the iterations') has a Triton
    lowering and loads and stores (block,) vectors: the Triton modules are built on any machine
    (compiling them needs a GPU)."""
    qp = controller_qps(np.random.default_rng(0), 300, dtype)
    solve = jax.jit(lambda qp: bench.SOLVERS["pallas"](qp, iterations=15, elastic=elastic))
    try:
        text = solve.trace(qp).lower(lowering_platforms=("cuda",)).as_text()
    except RuntimeError as error:  # jaxlib after 0.10.2 compiles the module while lowering
        if "Triton compilation handler" not in str(error):
            raise
        pytest.skip("this jaxlib compiles Triton modules while lowering, which needs a GPU")
    assert text.count("__gpu$xla.gpu.triton") == 2


ON_GPU = pytest.mark.skipif(jax.default_backend() != "gpu", reason="the kernel itself runs on a GPU")


@ON_GPU
@pytest.mark.parametrize("dtype, options, layout", [("float32", {}, {}), ("float64", {}, {}), ("float32", ELASTIC, {}),
                                                    ("float32", {}, {"block": 128, "warps": 4})])
def test_the_compiled_kernel_agrees_with_solve_qp_fixed_on_the_gpu(dtype, options, layout):
    """Triton's arithmetic (FMA contraction, float32 division within 2 ulp) against XLA's on the
    same GPU: the same statuses on nearly every member and, where both solved, the same
    objective (1e-4 relative in float32, 1e-6 in float64, the solver's own test tolerances)."""
    qp = controller_qps(np.random.default_rng(4), 5000, dtype)
    with jax.default_device(jax.devices("gpu")[0]):
        a = _numpy(jax.jit(lambda qp: solve_qp_pallas(*_args(qp), **layout, **options))(qp))
        b = _numpy(jax.jit(lambda qp: solve_qp_fixed(*_args(qp), **options))(qp))
    both = (a.status == Status.SOLVED) & (b.status == Status.SOLVED)
    assert np.mean(a.status == b.status) > 0.999 and np.mean(both) > 0.99
    tol = 1e-4 if dtype == "float32" else 1e-6
    for i in np.flatnonzero(both)[:500]:
        member = _member(qp, i)
        f, f_fixed = objective(member, a.x[i]), objective(member, b.x[i])
        assert abs(f - f_fixed) <= tol * max(1.0, abs(f_fixed)), (i, f, f_fixed)


@ON_GPU
def test_the_benchmark_runs_the_pallas_solver():
    with jax.default_device(jax.devices("gpu")[0]):
        records = bench.measure(["--solver", "pallas", "--iterations", "15", "--batches", "1000", "--dtypes", "float32",
                              "--repeats", "1", "--reference-count", "0"])
    assert records[0]["solver"] == "jax-pallas" and records[0]["converged_fraction"] > 0.99
