"""solve_qp_fixed against Clarabel, the KKT conditions and solve_qp, on random QPs of the
controller shape (n = 12, 29 rows of G, 24 bounds). One batch per dtype and mode, so that each
program compiles once."""

import json

import jax
import numpy as np
import pytest

from slidebal import cli
from slidebal.qp import QP, Status, fixed, solve_qp, solve_qp_fixed, solve_reference
from slidebal.qp.checks import kkt_errors, objective
from slidebal.qp.random_qp import controller_qps

pytestmark = pytest.mark.slow  # a program per dtype and mode, the first 42 s of CPU, 170 s in all
FEASIBLE, ACTIVE_BOUNDS = 12, 4  # controller_qps members, then members with q scaled up


def _member(qp, i):  # member i, or the members at a slice or index array i
    return type(qp)(*[None if a is None else np.asarray(a)[i] for a in qp])


def _args(qp):  # solve_qp_fixed's positional arguments
    return qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub


def _infeasible(qp):  # each member's last row contradicts its first
    return qp._replace(G=np.concatenate([qp.G[:, :-1], -qp.G[:, :1]], axis=1),
                       h=np.concatenate([qp.h[:, :-1], -qp.h[:, :1] - 1.0], axis=1))


@pytest.fixture(scope="module")
def problems():
    """FEASIBLE controller QPs, then ACTIVE_BOUNDS with a large q (several bounds active), float64."""
    qp = controller_qps(np.random.default_rng(0), FEASIBLE + ACTIVE_BOUNDS)
    return qp._replace(q=np.where(np.arange(len(qp.q))[:, None] < FEASIBLE, 1.0, 30.0) * qp.q)


@pytest.fixture(scope="module")
def references(problems):
    return [solve_reference(*_member(problems, i)) for i in range(len(problems.q))]


@pytest.fixture(scope="module")
def solved64(x64, problems):
    return jax.tree.map(np.asarray, solve_qp_fixed(*_args(problems)))


@pytest.fixture(scope="module")
def solved32(problems):
    return jax.tree.map(np.asarray, solve_qp_fixed(*[a.astype(np.float32) for a in _args(problems)]))


def test_dtype_follows_inputs(solved64, solved32):
    assert solved64.x.dtype == np.float64 and solved32.x.dtype == np.float32
    assert solved64.x.shape == (FEASIBLE + ACTIVE_BOUNDS, 12) and solved64.z.shape == (FEASIBLE + ACTIVE_BOUNDS, 29)


def test_the_problems_have_active_bounds(references):
    assert sum(np.count_nonzero(np.abs(r.z_box) > 1e-6) for r in references[FEASIBLE:]) >= ACTIVE_BOUNDS


@pytest.mark.parametrize("dtype, tol", [("float64", 1e-6), ("float32", 1e-4)])
def test_matches_clarabel_objective_and_kkt(problems, references, solved64, solved32, dtype, tol):
    solved = solved64 if dtype == "float64" else solved32
    assert np.all(solved.converged) and np.all(solved.status == Status.SOLVED)
    assert np.all(solved.iterations <= 15)  # steps taken until solved
    for i, reference in enumerate(references):
        member = _member(problems, i)
        f, f_ref = objective(member, solved.x[i]), objective(member, reference.x)
        assert abs(f - f_ref) <= tol * max(1.0, abs(f_ref)), (dtype, i, f, f_ref)
        errors = kkt_errors(member, _member(solved, i))
        assert max(errors.values()) <= tol, (dtype, i, errors)
        assert solved.primal_residual[i] <= tol * (1 + np.max(np.abs(member.h)))


def test_agrees_with_solve_qp(x64, problems, solved64):
    ipm = solve_qp(*problems)
    np.testing.assert_allclose(solved64.x, ipm.x, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(solved64.z, ipm.z, rtol=1e-5, atol=1e-5)


def test_batched_equals_one_at_a_time(x64, problems, solved64):
    single = solve_qp_fixed(*[a[1:2] for a in _args(problems)])
    assert int(single.status[0]) == solved64.status[1] and int(single.iterations[0]) == solved64.iterations[1]
    np.testing.assert_allclose(single.x[0], solved64.x[1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(single.z[0], solved64.z[1], rtol=1e-9, atol=1e-9)


def test_a_large_batch_in_two_phases_equals_small_batches_in_one(x64, monkeypatch):
    """B = 512 (with the second phase's least size lowered to 16, so that a small batch has one): the
    whole batch until at most B / COMPACT members move, then those alone; the same QPs (infeasible
    ones among them, which run the whole budget) in batches of 32, too small for a second phase,
    give the same results."""
    monkeypatch.setattr(fixed, "COMPACT_LEAST", 16)
    qp = controller_qps(np.random.default_rng(5), 512)
    qp = type(qp)(*[None if a is None else np.concatenate([a[:-24], b[-24:]]) for a, b in zip(qp, _infeasible(qp))])
    assert 512 // fixed.COMPACT >= fixed.COMPACT_LEAST > 32 // fixed.COMPACT
    assert "sort" in str(jax.make_jaxpr(solve_qp_fixed)(*_args(qp)))  # the second phase's gather
    large = solve_qp_fixed(*_args(qp))
    small = [solve_qp_fixed(*[a[i:i + 32] for a in _args(qp)]) for i in range(0, 512, 32)]
    for field in ("status", "iterations"):
        np.testing.assert_array_equal(getattr(large, field), np.concatenate([getattr(s, field) for s in small]))
    assert (np.asarray(large.status[-24:]) == Status.PRIMAL_INFEASIBLE).all() and np.asarray(large.converged[:-24]).all()
    for field in ("x", "z"):
        np.testing.assert_allclose(getattr(large, field), np.concatenate([getattr(s, field) for s in small]),
                                   rtol=1e-8, atol=1e-8)


def test_too_few_iterations_give_max_iter_with_finite_output(x64, problems):
    capped = solve_qp_fixed(*_args(problems), iterations=2)  # traced: no new compilation
    assert np.all(np.asarray(capped.status) == Status.MAX_ITER) and np.all(np.isfinite(capped.x))


def test_infeasible_members_are_reported(x64, problems):
    solved = solve_qp_fixed(*_args(_infeasible(problems)), iterations=30)  # the same program
    assert np.all(np.asarray(solved.status) == Status.PRIMAL_INFEASIBLE) and np.all(np.isfinite(solved.x))


def test_elastic_mode_matches_solve_qp(x64, problems, solved64):
    """Infeasible members (the first half): the relaxed solution of solve_qp(elastic=True), with
    slack, where solve_qp finds it in as many iterations; feasible members: the unrelaxed
    solution, no slack; at the default penalty and at the controller's."""
    half = len(problems.q) // 2
    batch = QP(*[None if a is None else np.concatenate([a[:half], b[half:]])
                 for a, b in zip(_infeasible(problems), problems)])
    for penalty in (1e4, 1e7):
        # the relaxed problems take 16-22 iterations, and at 1e7 some more than 100 (either solver)
        fixed = jax.tree.map(np.asarray, solve_qp_fixed(*_args(batch), iterations=30, elastic=True, penalty=penalty))
        ipm = jax.tree.map(np.asarray, solve_qp(*batch, max_iter=30, elastic=True, penalty=penalty))
        np.testing.assert_array_equal(fixed.status, ipm.status)
        assert np.all(fixed.status[half:] == Status.SOLVED) and np.mean(fixed.status == Status.SOLVED) >= 0.75
        for i in np.flatnonzero(fixed.status == Status.SOLVED):
            member = _member(batch, i)
            f, f_ipm = (objective(member, x) + penalty * np.sum(np.maximum(member.G @ x - member.h, 0.0))
                        for x in (fixed.x[i], ipm.x[i]))  # the relaxed objective at the least slack
            assert abs(f - f_ipm) <= 1e-6 * max(1.0, abs(f_ipm)), (penalty, i, f, f_ipm)
            if i < half:
                assert fixed.elastic_slack[i] > 0.1
                assert np.max(member.G @ fixed.x[i] - member.h) <= fixed.elastic_slack[i] + 1e-6
            else:
                assert fixed.elastic_slack[i] < 1e-6
                np.testing.assert_allclose(fixed.x[i], solved64.x[i], rtol=1e-6, atol=1e-6)


def test_warm_start_from_a_nearby_solution_saves_iterations(x64, problems, solved64):
    nearby = problems._replace(q=problems.q + 1e-2 * np.random.default_rng(7).standard_normal(problems.q.shape))
    cold = solve_qp_fixed(*_args(nearby))
    warm = solve_qp_fixed(*_args(nearby), warm_start=(solved64.x, solved64.z))
    assert np.all(np.asarray(warm.converged)) and np.all(np.asarray(cold.converged))
    assert np.mean(warm.iterations) < np.mean(cold.iterations)
    for i in range(len(nearby.q)):
        member = _member(nearby, i)
        f_cold, f_warm = objective(member, cold.x[i]), objective(member, warm.x[i])
        assert abs(f_cold - f_warm) <= 1e-7 * max(1.0, abs(f_cold))


def test_slidebal_bench_qp_runs_the_fixed_solver_and_exits_0(tmp_path):
    out = tmp_path / "qp.jsonl"
    assert cli.main(["bench", "qp", "--solver", "fixed", "--iterations", "15", "--batches", "2", "--dtypes",
                     "float32", "--repeats", "1", "--reference-count", "0", "--json", str(out)]) == 0
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(records) == 1 and records[0]["solver"] == "jax-fixed" and records[0]["options"] == {"iterations": 15}
    assert records[0]["converged_fraction"] == 1.0


def test_the_loop_ends_after_the_first_pass_that_moves_no_member():
    # a toy iteration: member i counts up to stop[i], then stays (as a solved member does)
    stop = jax.numpy.array([2, 5, 3])

    def count(carry):
        move = carry < stop
        return carry + move, move

    def run(iterations):
        return jax.jit(lambda k: fixed.while_moving(k, count, jax.numpy.zeros(3, "int32")))(iterations)

    (counts, passes), (capped_counts, capped_passes) = run(10), run(3)
    np.testing.assert_array_equal(counts, stop)
    assert passes == 6  # the sixth pass moved nobody
    np.testing.assert_array_equal(capped_counts, [2, 3, 3])  # the budget ends it first
    assert capped_passes == 3
