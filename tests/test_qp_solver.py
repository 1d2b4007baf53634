"""solve_qp against Clarabel and the KKT conditions on random QPs of the controller shape
(n = 12, 29 rows of G, bounds), in one batch per dtype so that each program compiles once."""

import jax
import numpy as np
import pytest

from slidebal.qp import QP, Status, solve_qp, solve_reference
from slidebal.qp.checks import kkt_errors, objective
from slidebal.qp.random_qp import random_qp

N, M, SEEDS = 12, 29, 5


def _feasible(rng):
    return random_qp(rng, N, M)


def _rank_deficient(rng):
    return random_qp(rng, N, M, rank=4, eps=0.0)


def _duplicate_rows(rng):
    qp = random_qp(rng, N, M)
    return qp._replace(G=np.vstack([qp.G[:15], qp.G[:14]]), h=np.concatenate([qp.h[:15], qp.h[:14]]))


def _lp(rng):  # P = 0, bounded by the box
    return random_qp(rng, N, M)._replace(P=np.zeros((N, N)))


def _active_bounds(rng):
    qp = random_qp(rng, N, M)
    return qp._replace(q=30.0 * qp.q)


def _infeasible(rng):  # the last row contradicts the first
    qp = random_qp(rng, N, M)
    return qp._replace(G=np.vstack([qp.G[:-1], -qp.G[:1]]), h=np.concatenate([qp.h[:-1], -qp.h[:1] - 1.0]))


def _unbounded(rng):  # an LP whose x_0 decreases the cost without limit
    qp = _lp(rng)
    G = qp.G.copy()
    G[:, 0] = -np.abs(G[:, 0])
    q = qp.q.copy()
    q[0] = -1.0
    return qp._replace(G=G, q=q, lb=np.where(np.arange(N) == 0, -np.inf, qp.lb),
                       ub=np.where(np.arange(N) == 0, np.inf, qp.ub))


FEASIBLE = {"feasible": _feasible, "rank_deficient": _rank_deficient, "duplicate_rows": _duplicate_rows,
            "lp": _lp, "active_bounds": _active_bounds}
KINDS = {**FEASIBLE, "infeasible": _infeasible, "unbounded": _unbounded}
EXPECTED = {Status.SOLVED: list(FEASIBLE), Status.PRIMAL_INFEASIBLE: ["infeasible"],
            Status.DUAL_INFEASIBLE: ["unbounded"]}


def _stack(qps):
    return QP(*[None if blocks[0] is None else np.stack(blocks) for blocks in zip(*qps)])


def _member(qp, i):
    return type(qp)(*[None if a is None else np.asarray(a)[i] for a in qp])


@pytest.fixture(scope="module")
def problems():
    """(kind of every member, the batch as float64 NumPy arrays)."""
    kinds, qps = [], []
    for seed in range(SEEDS):
        for k, (kind, make) in enumerate(KINDS.items()):
            kinds.append(kind)
            qps.append(make(np.random.default_rng([seed, k])))
    return kinds, _stack(qps)


@pytest.fixture(scope="module")
def references(problems):
    kinds, qp = problems
    return [solve_reference(*_member(qp, i)) for i in range(len(kinds))]


@pytest.fixture(scope="module")
def solved64(x64, problems):
    return jax.tree.map(np.asarray, solve_qp(*problems[1]))


@pytest.fixture(scope="module")
def solved32(problems):
    qp32 = QP(*[None if a is None else np.asarray(a, np.float32) for a in problems[1]])
    return jax.tree.map(np.asarray, solve_qp(*qp32))


def test_the_package_leaves_x64_off():
    assert not jax.config.jax_enable_x64


def test_float64_dtype_follows_inputs(solved64, solved32):
    assert solved64.x.dtype == np.float64 and solved32.x.dtype == np.float32


@pytest.mark.parametrize("dtype, tol", [("float64", 1e-6), ("float32", 1e-4)])
def test_statuses_match_clarabel_and_the_construction(problems, references, solved64, solved32, dtype, tol):
    solved = solved64 if dtype == "float64" else solved32
    kinds, _ = problems
    for i, kind in enumerate(kinds):
        expected = next(status for status, names in EXPECTED.items() if kind in names)
        assert references[i].status == expected, kind
        assert solved.status[i] == expected, (dtype, kind, i)
        assert solved.converged[i] == (expected == Status.SOLVED)
    assert np.all(np.isfinite(solved.x)) and np.all(np.isfinite(solved.z)) and np.all(np.isfinite(solved.z_box))


@pytest.mark.parametrize("dtype, tol", [("float64", 1e-6), ("float32", 1e-4)])
def test_solved_members_match_clarabel_objective_and_kkt(problems, references, solved64, solved32, dtype, tol):
    solved = solved64 if dtype == "float64" else solved32
    kinds, qp = problems
    for i, kind in enumerate(kinds):
        if kind not in FEASIBLE:
            continue
        member = _member(qp, i)
        f, f_ref = objective(member, solved.x[i]), objective(member, references[i].x)
        assert abs(f - f_ref) <= tol * max(1.0, abs(f_ref)), (dtype, kind, f, f_ref)
        errors = kkt_errors(member, _member(solved, i))
        assert max(errors.values()) <= tol, (dtype, kind, errors)


def test_reported_residuals_agree_with_an_independent_check(problems, solved64):
    kinds, qp = problems
    for i, kind in enumerate(kinds):
        if kind in FEASIBLE:
            assert solved64.primal_residual[i] <= 1e-6 * (1 + np.max(np.abs(qp.h[i])))
            errors = kkt_errors(_member(qp, i), _member(solved64, i))
            scale = 1 + np.max(np.abs(qp.q[i]))  # below the stationarity scale
            assert solved64.dual_residual[i] <= errors["stationarity"] * 1e3 * scale + 1e-12


def test_batched_equals_one_at_a_time(x64, problems, solved64):
    kinds, qp = problems
    for i in (0, 1, kinds.index("infeasible"), kinds.index("unbounded")):
        single = solve_qp(*_member(qp, i))
        assert int(single.status) == solved64.status[i] and int(single.iterations) == solved64.iterations[i]
        np.testing.assert_allclose(single.x, solved64.x[i], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(single.z, solved64.z[i], rtol=1e-9, atol=1e-9)


def test_shared_blocks_broadcast_over_the_batch(x64, problems):
    _, qp = problems
    shared = solve_qp(qp.P[:4], qp.q[:4], qp.G[0], qp.h[:4], lb=qp.lb[0], ub=qp.ub[0])
    for i in range(4):
        single = solve_qp(qp.P[i], qp.q[i], qp.G[0], qp.h[i], lb=qp.lb[0], ub=qp.ub[0])
        np.testing.assert_allclose(shared.x[i], single.x, rtol=1e-9, atol=1e-9)


def test_unscaled_solves_give_the_same_solutions(x64, problems, solved64):
    """Equilibration (Ruiz columns, cost scale) changes the path, not the answer: without it the
    statuses are the same and solved members' x agree to the tolerance's scale."""
    bare = jax.tree.map(np.asarray, solve_qp(*problems[1], ruiz_passes=0, scale_cost=False))
    np.testing.assert_array_equal(bare.status, solved64.status)
    solved = solved64.status == Status.SOLVED
    np.testing.assert_allclose(bare.x[solved], solved64.x[solved], atol=1e-5 * (1 + np.abs(solved64.x).max()))


def test_iteration_cap_gives_max_iter_with_finite_output(x64, problems):
    capped = solve_qp(*problems[1], max_iter=2)
    assert np.all(np.asarray(capped.status) == Status.MAX_ITER)
    assert np.all(np.asarray(capped.iterations) == 2) and np.all(np.isfinite(capped.x))


def test_elastic_mode(x64, problems, solved64):
    """Feasible members: the unrelaxed solution, no slack used. Infeasible: a finite answer with
    slack; the unbounded member stays unbounded (relaxing rows cannot bound it)."""
    kinds, qp = problems
    elastic = jax.tree.map(np.asarray, solve_qp(*qp, elastic=True, penalty=1e4))
    for i, kind in enumerate(kinds):
        assert np.all(np.isfinite(elastic.x[i]))
        if kind in FEASIBLE:
            assert elastic.status[i] == Status.SOLVED and elastic.elastic_slack[i] < 1e-6, kind
            member = _member(qp, i)
            f, f_plain = objective(member, elastic.x[i]), objective(member, solved64.x[i])
            assert abs(f - f_plain) <= 1e-6 * max(1.0, abs(f_plain)), kind
        elif kind == "infeasible":
            assert elastic.status[i] == Status.SOLVED and elastic.elastic_slack[i] > 0.1
            violation = qp.G[i] @ elastic.x[i] - qp.h[i]
            assert np.max(violation) <= elastic.elastic_slack[i] + 1e-6
        else:
            assert elastic.status[i] == Status.DUAL_INFEASIBLE


def test_warm_start_from_a_nearby_solution_saves_iterations(x64, problems, solved64):
    kinds, qp = problems
    rows = [i for i, kind in enumerate(kinds) if kind == "feasible"]
    nearby = qp._replace(q=qp.q + 1e-2 * np.random.default_rng(7).standard_normal(qp.q.shape))
    nearby = QP(*[None if a is None else a[rows] for a in nearby])
    cold = solve_qp(*nearby)
    warm = solve_qp(*nearby, warm_start=(solved64.x[rows], solved64.z[rows]))
    assert np.all(np.asarray(warm.converged)) and np.all(np.asarray(cold.converged))
    assert np.mean(warm.iterations) < np.mean(cold.iterations)
    for i in range(len(rows)):
        member = _member(nearby, i)
        f_cold, f_warm = objective(member, cold.x[i]), objective(member, warm.x[i])
        assert abs(f_cold - f_warm) <= 1e-7 * max(1.0, abs(f_cold))


def test_equalities(x64):
    """Equalities with inequalities and bounds, one of them a duplicate row."""
    qps = []
    for seed in range(SEEDS):
        qp = random_qp(np.random.default_rng([seed, 99]), N, M, p=4)
        qps.append(qp._replace(A=np.vstack([qp.A[:3], qp.A[:1]]), b=np.concatenate([qp.b[:3], qp.b[:1]])))
    batch = _stack(qps)
    solved = jax.tree.map(np.asarray, solve_qp(*batch))
    for i, member in enumerate(qps):
        assert solved.status[i] == Status.SOLVED
        reference = solve_reference(*member)
        f, f_ref = objective(member, solved.x[i]), objective(member, reference.x)
        assert abs(f - f_ref) <= 1e-6 * max(1.0, abs(f_ref))
        assert max(kkt_errors(member, _member(solved, i)).values()) <= 1e-6
