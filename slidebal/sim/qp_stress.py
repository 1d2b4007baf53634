"""The sliding controller's QP under stress: plant states reached along cpu episodes, perturbed,
each posed as the controller's condensed QP, solved by one of the controller's solvers with its
options and passed through the controller's fallback (controllers/qp_fallback.py).

    states = episode_states(cells, settings)     the plant's state at each control step (cpu backend)
    drawn = perturbed(states, count, rng)         `count` states near them (hinge angles and speeds)
    qp = qps(cells, drawn, dtype)                 the condensed QP of each (NumPy, (count, ...))
    outcome = solve(qp, solver)                   solver status and x, the qddot the controller acts on
    counts(outcome)                               per solver status, fallbacks, non-finite answers

Every QP is solved cold (from zeros, as an episode's first control step; the closed loop starts
each later step from the one before's solution), so the stress is harsher than an episode.
tests/test_qp_stress.py drives 10^4 states on the CPU; `slidebal bench qp --problems states`
drives as many as its --batches (10^6 on a GPU).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from slidebal import kinematics, model, plant
from slidebal.controllers import qp_fallback
from slidebal.params import BipedParams
from slidebal.qp import bench as qp_bench
from slidebal.qp.types import QP, Status
from slidebal.sim import cell, episode, rollout_cpu
from slidebal.simulator import Settings

ANGLE_NOISE = 0.02  # [rad] standard deviation of the perturbation of each hinge angle
SPEED_NOISE = 0.3  # [rad/s] of each hinge speed
BUILD_CHUNK = 65536  # QPs built per compiled call
SOLVE_CHUNK = 1000  # QPs solved per compiled call (solve_qp_fixed on the CPU: 1.5 ms a QP at 10^3, 2 ms at 10^4)


class States(NamedTuple):
    """Plant states of the biped, each with the cell whose episode reached it."""

    cell: np.ndarray  # (S,) int index into the list of cells
    qpos: np.ndarray  # (S, 19)
    qvel: np.ndarray  # (S, 18)


class Outcome(NamedTuple):
    status: np.ndarray  # (S,) int, a Status
    x: np.ndarray  # (S, n) the solver's answer
    qddot: np.ndarray  # (S, n) [rad/s^2] what the controller acts on
    fallback: np.ndarray  # (S,) bool, qddot is qp_fallback's


def episode_states(cells: list[dict], settings: Settings, p: BipedParams = BipedParams()) -> States:
    """The plant's state at the start of each control step of the cpu episodes of `cells` (each
    until its fall)."""
    index, log = [], []
    for k, c in enumerate(cells):
        before = len(log)
        rollout_cpu.episode_cpu(c, settings, p, step_log=log)
        index += [k] * (len(log) - before)
    return States(np.asarray(index), np.stack([s.qpos for s in log]), np.stack([s.qvel for s in log]))


def perturbed(states: States, count: int, rng: np.random.Generator, angle: float = ANGLE_NOISE,
              speed: float = SPEED_NOISE) -> States:
    """`count` states, each a random one of `states` with Gaussian noise of `angle` [rad] and
    `speed` [rad/s] on every hinge's angle and speed (the stance foot's free joint left as reached)."""
    pick = rng.integers(0, len(states.cell), count)
    qpos, qvel = states.qpos[pick].copy(), states.qvel[pick].copy()
    qpos[:, plant.N_FREE_Q:] += rng.normal(0.0, angle, qpos[:, plant.N_FREE_Q:].shape)
    qvel[:, plant.N_FREE_V:] += rng.normal(0.0, speed, qvel[:, plant.N_FREE_V:].shape)
    return States(states.cell[pick], qpos, qvel)


def _chunked(fn, arrays, chunk: int):
    """fn over the leading axis of `arrays` in calls of `chunk` members (the last padded with
    copies of the first), the results concatenated as NumPy arrays."""
    total = len(arrays[0])
    chunk = min(chunk, total)
    parts = []
    for start in range(0, total, chunk):
        stop = min(start + chunk, total)
        pad = np.zeros(chunk - (stop - start), int)
        parts.append(jax.tree.map(lambda a: np.asarray(a)[: stop - start],
                                  fn(*(np.concatenate([a[start:stop], a[pad]]) for a in arrays))))
    return jax.tree.map(lambda *a: np.concatenate(a), *parts)


def qps(cells: list[dict], states: States, dtype: str = "float64", p: BipedParams = BipedParams(),
        chunk: int = BUILD_CHUNK) -> QP:
    """The condensed QP the sliding controller of cell states.cell[i] builds at state i, from the
    jax backend's controller quantities in `dtype`: a QP of (S, ...) NumPy arrays."""
    with jax.enable_x64(dtype == "float64"):
        base = kinematics.chain_from_model(model.controller_model(p), jnp.dtype(dtype))
        ctxs = episode.context({k: np.asarray([c[k] for c in cells]) for k in cells[0]}, p, base, jnp.dtype(dtype))

        def one(k, qpos, qvel):
            ctx = jax.tree.map(lambda a: a[k], ctxs)
            q, qdot = plant.controller_joints(qpos, qvel)
            kin, dyn = episode.quantities(ctx, q, qdot)
            return episode.prepare(episode.anchored(ctx, qpos), kin, dyn, q)[1]

        build = jax.jit(jax.vmap(one))
        return _chunked(build, (states.cell, states.qpos.astype(dtype), states.qvel.astype(dtype)), chunk)


def solve(qp: QP, solver: str = "fixed", chunk: int = SOLVE_CHUNK) -> Outcome:
    """Each QP of the batch `qp` solved cold by a solver of the controller's, with its options
    (qp.bench.SOLVERS, controller_options: "fixed" or "pallas", the jax backend's; "ipm", the cpu
    backend's where Clarabel fails), and the qddot the controller would act on."""
    options = qp_bench.controller_options(solver, qp.q.dtype.name)
    with jax.enable_x64(qp.q.dtype == np.float64):
        def batch(P, q, G, h, lb, ub):
            member = QP(P=P, q=q, G=G, h=h, lb=lb, ub=ub)
            sol = qp_bench.SOLVERS[solver](member, **options)
            qddot, fallback = jax.vmap(qp_fallback.qddot)(member, sol.x, sol.converged)
            return Outcome(sol.status, sol.x, qddot, fallback)

        return _chunked(jax.jit(batch), (qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub), chunk)


def counts(status, qddot, fallback) -> dict:
    """How a batch of solves ended: members per solver status (every Status named, zeros included),
    fallbacks taken, and answers the controller would act on with a non-finite entry."""
    status = np.asarray(status)
    return dict(statuses={s.name: int(np.sum(status == s)) for s in Status},
                fallbacks=int(np.sum(fallback)),
                nonfinite=int(np.sum(~np.all(np.isfinite(np.asarray(qddot)), axis=-1))))


def state_qps(count: int, seconds: float, cases, seed: int = 0, dtype: str = "float64") -> QP:
    """`count` QPs of perturbed states of cpu episodes of `cases` ((dx, dy) [m] pairs), `seconds` each."""
    cells = [cell.scalars(dict(dx=dx, dy=dy)) for dx, dy in cases]
    states = episode_states(cells, Settings(duration=seconds))
    return qps(cells, perturbed(states, count, np.random.default_rng(seed)), dtype)
