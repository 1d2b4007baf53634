"""The jax backend: MJX plant + JAX controller + batched JAX QP, vmap over instances, scan over time.

`rollout(cells, settings)` runs a batch of episodes in one compiled program: everything a cell
varies is a traced (B,) array; the episode length, rates, dtype and whether to keep traces are
static. Programs are cached per (settings, batch shape) and by JAX's persistent compilation cache.
Each control step solves the whole batch's QPs in one call of the batch-minor solver (SOLVE_BATCH:
solve_qp_fixed, or solve_qp_pallas, through qp.per_problem, warm-started from each instance's
previous solution).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco

from slidebal import kinematics, model, plant
from slidebal._mjx_import import mjx
from slidebal.errors import InputError
from slidebal.params import BipedParams
from slidebal.qp import Status, per_problem, solve_qp_fixed, solve_qp_pallas
from slidebal.sim import episode, observe
from slidebal.simulator import Settings


def _per_problem(solve):
    """solve (solve_qp_fixed or solve_qp_pallas) as solve(P, q, G, h, lb, ub, warm_x (n,), warm_z (m,),
    active ()) -> Solution of one instance's QP with the controller's options, which under jax.vmap
    is one call on the whole batch (qp.per_problem). An instance that is not `active` (a static
    controller's, or one that has fallen, whose metrics are frozen) needs no QP: its problem is
    swapped for min |x - warm_x|^2 / 2 with every row absent, which its warm start solves, so it
    returns warm_x after 0 iterations and costs the solver's loop no pass (its loop ends once no
    member moves: qp.fixed.while_moving). A batch with none active skips the solve and returns
    the warm start, unsolved after 0 iterations (grid.batches gives a sweep's cells of one
    controller their own batches where it can)."""
    def batch(P, q, G, h, lb, ub, warm_x, warm_z, active):
        def solved():
            def idle(real, stand_in):  # the stand-in problem where not active
                return jnp.where(jnp.reshape(active, active.shape + (1,) * (real.ndim - 1)), real, stand_in)

            stand_in = (jnp.broadcast_to(jnp.eye(q.shape[-1], dtype=P.dtype), P.shape), -warm_x, jnp.zeros_like(G),
                        jnp.full_like(h, jnp.inf), jnp.full_like(lb, -jnp.inf), jnp.full_like(ub, jnp.inf))
            qp = map(idle, (P, q, G, h, lb, ub), stand_in)
            return solve(*qp, warm_start=(warm_x, warm_z), **episode.fixed_qp_options(P.dtype))

        def skipped():
            zeros = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(solved))
            return zeros._replace(x=warm_x, z=warm_z, status=jnp.full_like(zeros.status, Status.MAX_ITER))

        return jax.lax.cond(jnp.any(active), solved, skipped)

    return per_problem(batch)


SOLVE_BATCH = {"fixed": _per_problem(solve_qp_fixed), "pallas": _per_problem(solve_qp_pallas)}  # Settings.qp_solver


def qp_call(settings: Settings) -> dict:
    """How the controller's QP is solved, as `slidebal bench rollout` records it."""
    return dict(solver=f"solve_qp_{settings.qp_solver}", warm_start=True, **episode.fixed_qp_options(settings.dtype))


class Carry(NamedTuple):
    data: mjx.Data
    state: object  # sliding.SlidingState
    tally: episode.Tally
    qp_start: tuple  # (x (n,), z (m,)) the previous control step's QP solution, the next one's warm start


class Trace(NamedTuple):
    """Kept every `trace_every` plant steps: (B, T, ...)."""

    t: jax.Array
    qpos: jax.Array  # (19,)
    com: jax.Array  # (3,)
    cop: jax.Array  # (2,)
    fri: jax.Array  # (2,)
    fz: jax.Array  # () [N] the model's
    yddot_des: jax.Array  # (12,)
    ycont: jax.Array  # (12,)
    slack: jax.Array  # (12,)
    y: jax.Array  # (12,) controller outputs
    tau: jax.Array  # (12,)


def initial_data(mx: mjx.Model, m: mujoco.MjModel, chain: kinematics.Chain, ctx: episode.Context, p: BipedParams):
    """MJX data of one instance at joint angles ctx.q0 (n,), stance foot on the floor at the origin
    with its pressure centred at ctx.cop0 (2,) [m] (plant.initial_qpos), at rest, its COM moving at
    ctx.v0 (plant.initial_qvel on the true model's chain)."""
    d = mjx.make_data(m)
    qpos = plant.initial_qpos(ctx.q0, p, ctx.cop0)
    qvel = plant.initial_qvel(chain, qpos, ctx.lean_axes, ctx.v0)
    d = d.replace(qpos=qpos.astype(d.qpos.dtype), qvel=qvel.astype(d.qvel.dtype))
    return mjx.kinematics(mx, d)


def _control_step(mx, ids: observe.Ids, ctx, carry: Carry, k, dt, settings: Settings):
    """Control step k (from t = k dt), its plant steps pushed as ctx.push says."""
    d, t = carry.data, (k + 1) * dt
    q, qdot = plant.controller_joints(d.qpos, d.qvel)
    kin, dyn = episode.quantities(ctx, q, qdot)
    here = episode.anchored(ctx, d.qpos)
    pr, qp = episode.prepare(here, kin, dyn, q)
    sol = SOLVE_BATCH[settings.qp_solver](qp.P, qp.q, qp.G, qp.h, qp.lb, qp.ub, *carry.qp_start,
                                          ~ctx.use_static & ~carry.tally.fell)
    tau, state, info = episode.finish(here, pr, qp, sol.x, sol.converged, carry.state, q, qdot, dt)
    for i in range(settings.control_every):
        push = episode.push_force(ctx.push, k * settings.control_every + i).astype(d.xfrc_applied.dtype)
        d = plant.step(mx, d.replace(xfrc_applied=d.xfrc_applied.at[ids.trunk, :3].set(push)), tau.astype(d.ctrl.dtype))
    obs = observe.observation(observe.fields(d), ids)
    tally = episode.update(carry.tally, ctx, obs, info, q, qdot, t, dt, episode.Tolerances.of(settings))
    start = jax.tree.map(lambda v: jnp.where(jnp.all(jnp.isfinite(v)), v, 0.0), (sol.x, sol.z))  # NaN: from zeros
    return Carry(d, state, tally, start), (info, pr.out.y, obs)


def _zero_start(ctx, d: mjx.Data):
    """Zeros shaped like the QP solution's (x, z): the first control step's warm start."""
    q, qdot = plant.controller_joints(d.qpos, d.qvel)
    _, qp = jax.eval_shape(lambda: episode.prepare(ctx, *episode.quantities(ctx, q, qdot), q))
    return jnp.zeros(qp.q.shape, qp.q.dtype), jnp.zeros(qp.h.shape, qp.h.dtype)


@functools.lru_cache(maxsize=16)
def _program(settings: Settings, p: BipedParams, keep_trace: bool):
    dtype = jnp.dtype(settings.dtype)
    m = model.plant_model(p)
    mx = mjx.put_model(m)
    ids = observe.Ids.of(m)
    base = kinematics.chain_from_model(model.controller_model(p), dtype)
    dt = settings.sim_dt * settings.control_every
    n_control = settings.control_steps
    per_trace = max(1, settings.trace_every // settings.control_every)
    n_trace = n_control // per_trace

    def one(ctx):
        d0 = initial_data(mx, m, base, ctx, p)
        obs0 = observe.observation(observe.fields(d0), ids)
        carry = Carry(d0, episode.sliding.initial_state(ctx.q0), episode.start_tally(ctx, obs0), _zero_start(ctx, d0))

        def inner(carry, k):
            return _control_step(mx, ids, ctx, carry, k, dt, settings)

        def outer(carry, k0):
            carry, (info, y, obs) = jax.lax.scan(inner, carry, k0 + jnp.arange(per_trace))
            last = lambda x: x[-1]  # noqa: E731
            sample = Trace(t=(k0 + per_trace) * dt, qpos=carry.data.qpos, com=obs.com[-1], cop=obs.cop[-1],
                           fri=last(info.fri), fz=last(info.fz), yddot_des=last(info.yddot_des),
                           ycont=last(info.ycont),
                           slack=last(info.slack), y=last(y), tau=last(info.tau))
            return carry, (sample if keep_trace else None)

        carry, trace = jax.lax.scan(outer, carry, jnp.arange(n_trace) * per_trace)
        return episode.metrics(carry.tally, episode.Tolerances.of(settings), dt), trace

    def run(cells):
        ctx = episode.context(cells, p, base, dtype)
        return jax.vmap(one)(ctx)

    return jax.jit(run)


def rollout(cells, settings: Settings, p: BipedParams = BipedParams(), keep_trace: bool = False):
    """cells: parameter name -> (B,) arrays (NumPy or sharded jax.Array). Returns (metrics, trace)."""
    if settings.qp_solver == "pallas" and jax.default_backend() != "gpu":
        raise InputError(f"settings.qp_solver = \"pallas\" runs on a CUDA GPU, and JAX's backend here is "
                         f"{jax.default_backend()}: set qp_solver = \"fixed\" (the default)")
    with jax.enable_x64(settings.dtype == "float64"):
        return program(settings, p, keep_trace)(dict(cells))


def program(settings: Settings, p: BipedParams = BipedParams(), keep_trace: bool = False):
    """The jitted function of cells -> (metrics, trace) that `rollout` runs (call it, or lower it,
    under jax.enable_x64 for float64)."""
    return _program(settings, dataclasses.replace(p, timestep=settings.sim_dt), keep_trace)
