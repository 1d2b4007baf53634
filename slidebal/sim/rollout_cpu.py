"""The cpu backend: MuJoCo C plant, controller quantities from the C API, Clarabel; float64.

One episode at a time in a process; `rollout` spreads a batch over a process pool, one worker per
core, kept for the next batches. The arithmetic around the QP (outputs, PD law, QP construction,
sliding term, static controller, metrics) is the jax backend's own functions, jitted once per
process on the CPU.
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
from slidebal.qp.reference import solve_reference
from slidebal.qp.types import QP, Status
from slidebal.sim import episode, observe
from slidebal.sim.rollout_jax import Trace
from slidebal.simulator import Settings


class EpisodeFunctions(NamedTuple):
    """An episode's JAX functions (jitted)."""

    context: Callable  # (1,)-array cells -> the episode's context
    initial: Callable  # (q0 (12,), cop (2,)) -> (19,) plant qpos (plant.initial_qpos)
    velocity: Callable  # (qpos (19,), lean axes (12, 2), v (2,)) -> (18,) plant qvel (plant.initial_qvel)
    joints: Callable  # plant (qpos, qvel) -> the controller's (q, qdot)
    anchored: Callable  # (context, qpos) -> the context at the stance foot's current pose
    prepare: Callable
    finish: Callable
    observe: Callable  # (observe.Fields, observe.Ids) -> episode.Observation
    update: Callable
    elastic: Callable  # QP -> the JAX solver's elastic-mode solution


@functools.lru_cache(maxsize=4)
def episode_functions(p: BipedParams) -> EpisodeFunctions:
    """Compiled once per process and p. A function run outside jit (a loop closing over its
    arguments, as initial_qpos's Newton solve) compiles again at every call, and every compiled
    program keeps its memory mappings (65530 a process): calling one per episode made a long
    sweep's workers fail after a few hundred episodes."""
    base = kinematics.chain_from_model(model.controller_model(p), jnp.float64)
    return EpisodeFunctions(
        context=jax.jit(lambda cells: episode.context(cells, p, base, jnp.float64)),
        initial=jax.jit(lambda q0, cop: plant.initial_qpos(q0, p, cop)),
        velocity=jax.jit(lambda qpos, axes, v: plant.initial_qvel(base, qpos, axes, v)),
        joints=jax.jit(controller_joints),
        anchored=jax.jit(episode.anchored),
        prepare=jax.jit(episode.prepare),
        finish=jax.jit(episode.finish),
        observe=jax.jit(observe.observation, static_argnums=(1,)),
        update=jax.jit(episode.update, static_argnums=(8,)),
        elastic=jax.jit(lambda qp: solve_qp(*qp, **episode.QP_OPTIONS)),
    )


def _solve(qp, elastic):
    """(x, solved): Clarabel's; where the hard constraints are infeasible, the JAX solver's elastic mode's."""
    sol = solve_reference(*(None if a is None else np.asarray(a) for a in qp))
    if sol.status == Status.SOLVED:
        return np.asarray(sol.x), True
    relaxed = elastic(qp)
    return np.asarray(relaxed.x), bool(relaxed.converged)


class Step(NamedTuple):
    """One control step as `episode_cpu` logs it (float64 NumPy arrays)."""

    qpos: np.ndarray  # (19,) the plant's state at the step's start
    qvel: np.ndarray  # (18,)
    qp: QP  # the condensed QP the sliding controller built from it


def episode_cpu(cell: dict, settings: Settings, p: BipedParams = BipedParams(), keep_trace: bool = False,
                step_log: list | None = None):
    """One episode; cell maps parameter names to scalars. Returns (metrics dict, Trace or None).
    step_log: a list to append each control step's Step to."""
    p = dataclasses.replace(p, timestep=settings.sim_dt)
    with jax.enable_x64(True):
        fn = episode_functions(p)
        ctx = jax.tree.map(lambda x: x[0], fn.context({k: np.asarray([v]) for k, v in cell.items()}))
        m = model.plant_model(p)
        d = mujoco.MjData(m)
        cm = model.scaled_controller_model(p, float(cell["mass_error"]), float(cell["inertia_error"]))
        cd = mujoco.MjData(cm)
        d.qpos[:] = np.asarray(fn.initial(ctx.q0, ctx.cop0))
        d.qvel[:] = np.asarray(fn.velocity(d.qpos, ctx.lean_axes, ctx.v0))
        push = episode.Push(*(np.asarray(x) for x in ctx.push))
        mujoco.mj_forward(m, d)
        ids = observe.Ids.of(m)
        state = episode.sliding.initial_state(ctx.q0)
        tally = episode.start_tally(ctx, fn.observe(observe.fields(d), ids))
        dt = settings.sim_dt * settings.control_every
        tol = episode.Tolerances.of(settings)
        n_control = settings.control_steps
        per_trace = max(1, settings.trace_every // settings.control_every)
        samples = []
        for k in range(n_control):
            q, qdot = (np.asarray(x) for x in fn.joints(d.qpos, d.qvel))
            kin, dyn = capi.evaluate(cm, cd, q, qdot)
            here = fn.anchored(ctx, d.qpos)
            pr, qp = fn.prepare(here, kin, dyn, q)
            if step_log is not None:
                step_log.append(Step(d.qpos.copy(), d.qvel.copy(), QP(*(None if a is None else np.asarray(a) for a in qp))))
            x, solved = _solve(qp, fn.elastic)
            tau, state, info = fn.finish(here, pr, qp, x, solved, state, q, qdot, dt)
            d.ctrl[:] = np.asarray(tau)
            for i in range(settings.control_every):
                d.xfrc_applied[ids.trunk, :3] = episode.push_force(push, k * settings.control_every + i)
                mujoco.mj_step(m, d)
            obs = fn.observe(observe.fields(d), ids)
            tally = fn.update(tally, ctx, obs, info, q, qdot, (k + 1) * dt, dt, tol)
            if keep_trace and (k + 1) % per_trace == 0:
                samples.append(Trace(t=(k + 1) * dt, qpos=d.qpos.copy(), com=obs.com, cop=obs.cop, fri=info.fri,
                                     fz=info.fz, yddot_des=info.yddot_des, ycont=info.ycont, slack=info.slack,
                                     y=pr.out.y, tau=info.tau))
            if bool(tally.fell) and not keep_trace:
                break  # metrics are frozen after a fall
        result = episode.metrics(tally, tol, dt)
        metrics = {k: np.asarray(v).item() for k, v in result.items()}
        trace = Trace(*(np.stack([np.asarray(getattr(s, f)) for s in samples]) for f in Trace._fields)) if samples else None
        return metrics, trace


EPISODES_PER_CALL_PER_WORKER = 4  # a sweep's calls on this backend (BipedSimulator.max_batch)


def worker_count() -> int:
    """Worker processes of a batch: one per core."""
    return os.cpu_count() or 1


def _worker(args):
    cell, settings, p = args
    return episode_cpu(cell, settings, p)[0]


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
    if workers <= 1:
        results = [episode_cpu(r, settings, p)[0] for r in rows]
    else:
        results = _in_pool(rows, settings, p, workers)
    return {k: np.array([r[k] for r in results]) for k in episode.METRICS}


def _in_pool(rows: list[dict], settings: Settings, p: BipedParams, workers: int, attempts: int = 2) -> list[dict]:
    """Each row's episode metrics, run on the kept pool of `workers`. Where a worker dies (killed for
    memory?), the pool is replaced and the episodes that had not finished run again on the new one,
    up to `attempts` pools in all; the finished ones are kept."""
    done: dict[int, dict] = {}
    for _ in range(attempts):
        pool, futures = _pool(workers), {}
        try:
            futures = {pool.submit(_worker, (rows[i], settings, p)): i for i in range(len(rows)) if i not in done}
            for future in concurrent.futures.as_completed(futures):
                done[futures[future]] = future.result()
            return [done[i] for i in range(len(rows))]
        except concurrent.futures.process.BrokenProcessPool:
            _pools.pop(workers).shutdown(wait=False)
            done |= {i: f.result() for f, i in futures.items() if f.done() and f.exception() is None}
    raise RuntimeError(f"cpu backend: a worker process died in each of {attempts} pools of {workers} "
                       f"({len(rows) - len(done)} of {len(rows)} episodes unfinished); the system log says "
                       f"whether it was killed for memory; rerun to resume (stored batches are kept)")


def recorded_qps(cells: list[dict], settings: Settings, p: BipedParams = BipedParams()) -> QP:
    """The condensed QPs the sliding controller builds in the cpu episodes of `cells` (each until
    its fall), stacked: a QP of (B, ...) float64 NumPy arrays."""
    log = []
    for c in cells:
        episode_cpu(c, settings, p, step_log=log)
    return QP(*(None if log[0].qp[k] is None else np.stack([s.qp[k] for s in log]) for k in range(len(QP._fields))))
