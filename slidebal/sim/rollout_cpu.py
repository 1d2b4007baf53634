"""The cpu backend: MuJoCo C plant, controller quantities from the C API, Clarabel (or DAQP); float64.

A process runs up to LOCKSTEP episodes side by side (`episodes_cpu`); `rollout` spreads a batch
over a process pool, one worker per core, kept for the next batches. The arithmetic around the QP
(outputs, PD law, QP construction, sliding term, static controller, metrics) is the jax backend's
own functions, vmapped over the episodes and jitted once per process on the CPU: three compiled
calls a control step; the controller quantities (capi), the QP solves (cpu_qp) and the plant
steps run per episode on the host.
"""

from __future__ import annotations

import atexit
import concurrent.futures
import concurrent.futures.process
import dataclasses
import functools
import os
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import slidebal.workers
from slidebal import capi, kinematics, model, plant
from slidebal.params import BipedParams
from slidebal.plant import controller_joints
from slidebal.qp import solve_qp
from slidebal.qp.types import QP
from slidebal.sim import cpu_qp, episode, observe
from slidebal.sim.rollout_jax import Trace
from slidebal.simulator import Settings


# Episodes a process runs side by side (`episodes_cpu`): each compiled call of a control step computes
# all of them at about the cost of one (XLA on the CPU spends its time per kernel, ~2 us each and
# ~1,000 kernels a step, nearly independent of the batch). Fewer cells are padded up to it (their
# plants and QPs skipped), so each function compiles for this one shape.
LOCKSTEP = 4


class EpisodeFunctions(NamedTuple):
    """The JAX functions of a process's episodes, each jitted once per process and p. A control step
    of `episodes_cpu` calls `pose`, the host's QP solves, `act`, the plants' steps and `tally`:
    three compiled calls a step for LOCKSTEP episodes; (B,)-leading arguments and results."""

    context: Callable  # (B,)-array cells -> the episodes' contexts
    initial: Callable  # (q0 (B, 12), cop (B, 2)) -> (B, 19) plant qpos (plant.initial_qpos)
    velocity: Callable  # (qpos (B, 19), lean axes (B, 12, 2), v (B, 2)) -> (B, 18) qvel (plant.initial_qvel)
    start: Callable  # (ctx, observe.Fields, qvel, ids) -> (Tally, q, qdot): the tallies before the first step, the joints
    pose: Callable  # (ctx, qpos, kin, dyn, q) -> (ctx anchored at qpos, Problem, condensed QP) of a control step
    act: Callable  # (ctx, Problem, QP, x, solved, state, q, qdot, dt) -> (torques, controller state, StepInfo)
    tally: Callable  # (Tally, ctx, Fields, qvel, StepInfo, q, qdot, t, dt, tol, ids) -> (Tally, Observation, q', qdot')
    metrics: Callable  # (Tally, tol, dt) -> name -> (B,) episode.metrics
    prepare: Callable  # episode.prepare of one episode: (ctx, kin, dyn, q) -> (Problem, condensed QP), ctx as given
    finish: Callable  # episode.finish of one episode
    elastic: Callable  # QP of one episode -> the JAX solver's elastic-mode solution


def _start(ctx, fields: observe.Fields, qvel, ids: observe.Ids):
    def one(ctx, fields, qvel):
        return (episode.start_tally(ctx, observe.observation(fields, ids)),) + controller_joints(fields.qpos, qvel)

    return jax.vmap(one)(ctx, fields, qvel)


def _pose(ctx, qpos, kin, dyn, q):
    def one(ctx, qpos, kin, dyn, q):
        here = episode.anchored(ctx, qpos)
        return (here,) + episode.prepare(here, kin, dyn, q)

    return jax.vmap(one)(ctx, qpos, kin, dyn, q)


def _tally(tally, ctx, fields: observe.Fields, qvel, info, q, qdot, t, dt, tol, ids: observe.Ids):
    """The tallies after a control step ending at t [s] from the plants' states after it, and the
    controller's joints there."""
    def one(tally, ctx, fields, qvel, info, q, qdot):
        obs = observe.observation(fields, ids)
        return (episode.update(tally, ctx, obs, info, q, qdot, t, dt, tol), obs) + controller_joints(fields.qpos, qvel)

    return jax.vmap(one)(tally, ctx, fields, qvel, info, q, qdot)


@functools.lru_cache(maxsize=4)
def episode_functions(p: BipedParams) -> EpisodeFunctions:
    """Compiled once per process and p. A function run outside jit (a loop closing over its
    arguments, as initial_qpos's Newton solve) compiles again at every call, and every compiled
    program keeps its memory mappings (65530 a process): calling one per episode made a long
    sweep's workers fail after a few hundred episodes."""
    base = kinematics.chain_from_model(model.controller_model(p), jnp.float64)
    return EpisodeFunctions(
        context=jax.jit(lambda cells: episode.context(cells, p, base, jnp.float64)),
        initial=jax.jit(jax.vmap(lambda q0, cop: plant.initial_qpos(q0, p, cop))),
        velocity=jax.jit(jax.vmap(lambda qpos, axes, v: plant.initial_qvel(base, qpos, axes, v))),
        start=jax.jit(_start, static_argnums=(3,)),
        pose=jax.jit(_pose),
        act=jax.jit(jax.vmap(episode.finish, in_axes=(0,) * 8 + (None,))),  # dt shared
        tally=jax.jit(_tally, static_argnums=(8, 9, 10)),
        metrics=jax.jit(lambda tally, tol, dt: jax.vmap(lambda t: episode.metrics(t, tol, dt))(tally), static_argnums=(1, 2)),
        prepare=jax.jit(episode.prepare),
        finish=jax.jit(episode.finish),
        elastic=jax.jit(lambda qp: solve_qp(*qp, **episode.QP_OPTIONS)),
    )


def _solve(qp: QP, solver: str, elastic):
    """(x, solved): `solver`'s (cpu_qp.SOLVERS); where it reports no solution, the JAX solver's elastic mode's."""
    x, solved = cpu_qp.solve(qp, solver)
    if solved:
        return x, True
    relaxed = elastic(qp)
    return np.asarray(relaxed.x), bool(relaxed.converged)


class Step(NamedTuple):
    """One control step as `episode_cpu` logs it (float64 NumPy arrays)."""

    qpos: np.ndarray  # (19,) the plant's state at the step's start
    qvel: np.ndarray  # (18,)
    qp: QP  # the condensed QP the sliding controller built from it


def _stacked(records):
    """One record of (B, ...) arrays from B records of arrays."""
    return jax.tree.map(lambda *a: np.stack(a), *records)


def episode_cpu(cell: dict, settings: Settings, p: BipedParams = BipedParams(), keep_trace: bool = False,
                step_log: list | None = None):
    """One episode; cell maps parameter names to scalars. Returns (metrics dict, Trace or None).
    step_log: a list to append each control step's Step to."""
    return episodes_cpu([cell], settings, p, keep_trace, step_log)[0]


def episodes_cpu(cells: list[dict], settings: Settings, p: BipedParams = BipedParams(), keep_trace: bool = False,
                 step_log: list | None = None) -> list[tuple[dict, Trace | None]]:
    """Up to LOCKSTEP episodes side by side, each cell a map of parameter names to scalars: a
    (metrics dict, Trace or None) each. Each episode's plant and QP stop at its fall (its metrics
    are frozen there) unless keep_trace. step_log: a list to append each control step's Step to,
    the episodes' in turn."""
    assert 0 < len(cells) <= LOCKSTEP, f"{len(cells)} cells for {LOCKSTEP} lanes"
    p = dataclasses.replace(p, timestep=settings.sim_dt)
    lanes = cells + [cells[0]] * (LOCKSTEP - len(cells))  # padding: computed, never stepped
    with jax.enable_x64(True):
        fn = episode_functions(p)
        ctx = fn.context({k: np.asarray([c[k] for c in lanes]) for k in cells[0]})
        m = model.plant_model(p)
        plants = [mujoco.MjData(m) for _ in lanes]
        controllers = [(cm, mujoco.MjData(cm)) for cm in
                       (model.scaled_controller_model(p, float(c["mass_error"]), float(c["inertia_error"])) for c in lanes)]
        qpos0 = np.asarray(fn.initial(ctx.q0, ctx.cop0))  # (B, 19)
        qvel0 = np.asarray(fn.velocity(qpos0, ctx.lean_axes, ctx.v0))  # (B, 18)
        for d, qpos, qvel_start in zip(plants, qpos0, qvel0):
            d.qpos[:], d.qvel[:] = qpos, qvel_start
            mujoco.mj_forward(m, d)
        pushes = [episode.Push(*(np.asarray(a)[i] for a in ctx.push)) for i in range(LOCKSTEP)]  # each lane's
        ids = observe.Ids.of(m)
        fields = lambda: _stacked([observe.fields(d) for d in plants])  # noqa: E731
        qvel = lambda: np.stack([d.qvel for d in plants])  # noqa: E731
        state = episode.sliding.initial_state(ctx.q0)
        tally, q, qdot = fn.start(ctx, fields(), qvel(), ids)
        dt = settings.sim_dt * settings.control_every
        tol = episode.Tolerances.of(settings)
        per_trace = max(1, settings.trace_every // settings.control_every)
        live = np.arange(LOCKSTEP) < len(cells)  # (B,) bool: the episodes whose plants still step
        quantities = [capi.evaluate(cm, cd, np.asarray(q[i]), np.asarray(qdot[i])) for i, (cm, cd) in enumerate(controllers)]
        x = np.zeros(q.shape)  # (B, n) each lane's last QP answer
        solved = np.zeros(LOCKSTEP, bool)
        samples = []
        for k in range(settings.control_steps):
            q, qdot = np.asarray(q), np.asarray(qdot)
            for i in np.flatnonzero(live):
                quantities[i] = capi.evaluate(*controllers[i], q[i], qdot[i])
            here, pr, qp = fn.pose(ctx, np.stack([d.qpos for d in plants]), *_stacked(quantities), q)
            qp = QP(*(None if a is None else np.array(a) for a in qp))
            for i in np.flatnonzero(live):
                member = QP(*(None if a is None else a[i] for a in qp))
                if step_log is not None:
                    step_log.append(Step(plants[i].qpos.copy(), plants[i].qvel.copy(), member))
                x[i], solved[i] = _solve(member, settings.cpu_qp_solver, fn.elastic)
            tau, state, info = fn.act(here, pr, qp, x, solved, state, q, qdot, dt)
            tau = np.asarray(tau)
            for i in np.flatnonzero(live):
                plants[i].ctrl[:] = tau[i]
                for j in range(settings.control_every):
                    plants[i].xfrc_applied[ids.trunk, :3] = episode.push_force(pushes[i], k * settings.control_every + j)
                    mujoco.mj_step(m, plants[i])
            tally, obs, q, qdot = fn.tally(tally, ctx, fields(), qvel(), info, q, qdot, (k + 1) * dt, dt, tol, ids)
            if keep_trace and (k + 1) % per_trace == 0:
                samples.append(Trace(t=np.full(LOCKSTEP, (k + 1) * dt), qpos=np.stack([d.qpos for d in plants]),
                                     com=obs.com, cop=obs.cop, fri=info.fri, fz=info.fz, yddot_des=info.yddot_des,
                                     ycont=info.ycont, slack=info.slack, y=pr.out.y, tau=info.tau))
            if not keep_trace:
                live &= ~np.asarray(tally.fell)  # metrics are frozen after a fall
                if not live.any():
                    break
        result = jax.tree.map(np.asarray, fn.metrics(tally, tol, dt))
        trace = Trace(*(np.stack([np.asarray(getattr(s, f)) for s in samples], axis=1) for f in Trace._fields)) if samples else None
        return [({k: v[i].item() for k, v in result.items()}, None if trace is None else jax.tree.map(lambda a: a[i], trace))
                for i in range(len(cells))]


EPISODES_PER_CALL_PER_WORKER = LOCKSTEP  # a sweep's calls on this backend (BipedSimulator.max_batch)


def worker_count() -> int:
    """Worker processes of a batch: one per core."""
    return os.cpu_count() or 1


def groups(rows: list, workers: int) -> list[list]:
    """rows in consecutive groups of at most LOCKSTEP, as even as `workers` processes allow: the
    calls of `episodes_cpu` that run them."""
    size = min(LOCKSTEP, -(-len(rows) // max(1, workers)))
    return [rows[i:i + size] for i in range(0, len(rows), size)]


def _worker(args):
    cells, settings, p = args
    return [metrics for metrics, _ in episodes_cpu(cells, settings, p)]


_pools: dict[int, concurrent.futures.ProcessPoolExecutor] = {}  # workers -> the pool kept for later batches


def _pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """A pool of `workers` spawned processes, kept for the process's later batches: a fresh pool
    per batch cost ~9 s on the 2-core machine (each worker imports jax and MuJoCo and jits the
    controller again), a kept one's workers stay warm."""
    if workers not in _pools:
        _pools[workers] = slidebal.workers.pool(workers)
    return _pools[workers]


@atexit.register
def _close_pools():
    for pool in _pools.values():
        pool.shutdown(wait=False, cancel_futures=True)


def rollout(cells, settings: Settings, p: BipedParams = BipedParams(), workers: int | None = None):
    """cells: name -> (B,) arrays. Returns name -> (B,) metric arrays, episodes run in parallel."""
    B = len(next(iter(cells.values())))
    rows = [{k: np.asarray(v)[i].item() for k, v in cells.items()} for i in range(B)]
    workers = min(B, workers or worker_count())
    calls = groups(rows, workers)
    if workers <= 1:
        results = [_worker((group, settings, p)) for group in calls]
    else:
        results = _in_pool(calls, settings, p, workers)
    return {k: np.array([r[k] for group in results for r in group]) for k in episode.METRICS}


def _in_pool(calls: list[list[dict]], settings: Settings, p: BipedParams, workers: int,
             attempts: int = 2) -> list[list[dict]]:
    """Each group's episode metrics, run on the kept pool of `workers`. Where a worker dies (killed
    for memory?), the pool is replaced and the groups that had not finished run again on the new
    one, up to `attempts` pools in all; the finished ones are kept."""
    done: dict[int, list[dict]] = {}
    for _ in range(attempts):
        pool, futures = _pool(workers), {}
        try:
            futures = {pool.submit(_worker, (calls[i], settings, p)): i for i in range(len(calls)) if i not in done}
            for future in concurrent.futures.as_completed(futures):
                done[futures[future]] = future.result()
            return [done[i] for i in range(len(calls))]
        except concurrent.futures.process.BrokenProcessPool:
            _pools.pop(workers).shutdown(wait=False)
            done |= {i: f.result() for f, i in futures.items() if f.done() and f.exception() is None}
    unfinished = sum(len(calls[i]) for i in range(len(calls)) if i not in done)
    raise RuntimeError(f"cpu backend: a worker process died in each of {attempts} pools of {workers} "
                       f"({unfinished} of {sum(map(len, calls))} episodes unfinished); the system log says "
                       f"whether it was killed for memory; rerun to resume (stored batches are kept)")


def recorded_qps(cells: list[dict], settings: Settings, p: BipedParams = BipedParams()) -> QP:
    """The condensed QPs the sliding controller builds in the cpu episodes of `cells` (each until
    its fall), stacked: a QP of (B, ...) float64 NumPy arrays."""
    log = []
    for c in cells:  # one at a time: each episode's QPs in their order
        episode_cpu(c, settings, p, step_log=log)
    return QP(*(None if log[0].qp[k] is None else np.stack([s.qp[k] for s in log]) for k in range(len(QP._fields))))
