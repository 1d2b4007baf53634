"""`slidebal validate`: the jax backend's parts against the cpu reference, with a verdict per check.

    qp          the JAX QP solver vs Clarabel on the controller's QPs at real episode states, float64
                and float32 (the QP's data rounded to float32, solved in float32)
    kinematics  JAX kinematics + dynamics vs MuJoCo's C API (slidebal.capi) at random states, float64
    plant       up to PLANT_STEPS steps of the MJX plant vs C MuJoCo's mj_step from the same states
                and torques, float32 and float64 (only when the backend resolves to jax)
    episode     the paper's three cases x both controllers on the cpu and jax backends: COM
                trajectories up to a fall and outcomes (only when the backend to validate resolves
                to jax: MJX compiles for minutes on a CPU)

Exit code 0 when every check that ran passed, else 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from slidebal import capi, dynamics, kinematics, model, plant, posture
from slidebal._mjx_import import mjx
from slidebal.params import JOINTS, BipedParams
from slidebal.plants import resolve_backend
from slidebal.qp import Status, solve_qp
from slidebal.qp.reference import solve_reference
from slidebal.sim import cell, episode
from slidebal.simulator import Settings

QP_TOLERANCE = {"float64": 1e-6, "float32": 1e-4}  # relative objective difference (tests/test_qp_solver.py's)
KINEMATICS_TOLERANCE = 1e-8  # max |jax - C| per field, relative to max(1, max |C|) of the field
COM_TOLERANCE_MM = 5.0  # [mm] COM trajectory deviation over the first COM_WINDOW
COM_WINDOW = 1.0  # [s]
QP_CELL = dict(dx=0.1, dy=0.04)  # [m] a disturbance that makes the QP work
# The QP weights of slidebal 0.1, which float32 solves at QP_CELL; the shipped ones (docs/paper_claims.md)
# it does not: their float32 QP check fails (MAX_ITER), and float32 runs of them leave 6 % of the
# control steps unsolved (the 41 x 41 basin on an H100).
FLOAT32_WEIGHTS = dict(slack_weight_com=1e4, slack_weight_height=1000.0, slack_weight_roll=40.0,
                       slack_weight_pitch=1000.0, slack_weight_swing=1.0, torque_weight=1e-4)
QP_STEPS = (10, 25)  # plant steps into the episode after which QPs are taken (besides the initial posture)
EPISODE_CASES = ((0.0, 0.07), (0.23, 0.0), (0.2, 0.06))  # [m] the paper's lateral, forward, combined (sweeps/paper.toml)
PLANT_STEPS = 300
# (dx [m], dy [m], crossing [rad]) of the rigid-lean postures the plant check starts from; crossing
# turns the swing hip in by that much more: at 0.1 rad the swing foot sinks 4 mm into the stance
# shank, so the legs' contact is in the check from its first step.
PLANT_CELLS = ((0.0, 0.0, 0.0), (0.05, 0.01, 0.0), (0.0, 0.0, 0.1))
PLANT_TOLERANCE_MM = {"float32": 1.0, "float64": 1e-3}  # [mm] max body-position deviation over PLANT_STEPS
N_RANDOM_STATES = 5


class Check(NamedTuple):
    name: str
    value: float  # the worst case found
    tolerance: float
    unit: str
    passed: bool
    detail: str


def _episode_states(cell_: dict, steps, settings: Settings):
    """(q, qdot) (n,) of the controller after each number of plant steps of a cpu episode (qdot by differences)."""
    from slidebal.sim.rollout_cpu import episode_cpu

    settings = dataclasses.replace(settings, duration=(max(steps) + 1) * settings.sim_dt, trace_every=1)
    _, trace = episode_cpu(cell_, settings, keep_trace=True)
    q = trace.qpos[:, 7:]  # [rad] joint angles after steps 1, 2, ... (the free joint's 7 coordinates first)
    return [(q[k - 1], (q[k] - q[k - 1]) / settings.sim_dt) for k in steps]


def check_qp(dtype: str = "float64", steps=QP_STEPS, cell_values=QP_CELL) -> Check:
    """JAX `solve_qp` in `dtype`, with the controller's options (episode.QP_OPTIONS), vs Clarabel
    (float64) on the sliding controller's QP of the cell `cell_values` (the defaults elsewhere) at
    the initial posture (at rest) and after each number of plant steps of a cpu episode."""
    from slidebal.sim.rollout_cpu import episode_functions

    settings = Settings()
    p = dataclasses.replace(BipedParams(), timestep=settings.sim_dt)
    cell_ = cell.scalars(cell_values | dict(controller=cell.CONTROLLERS.index("sliding")))
    cm = model.controller_model(p)
    cd = mujoco.MjData(cm)
    objective_gaps, x_gaps = [], []
    with jax.enable_x64(True):
        fn = episode_functions(p)
        ctx = jax.tree.map(lambda x: x[0], fn.context({k: np.asarray([v]) for k, v in cell_.items()}))
        solve = jax.jit(lambda qp: solve_qp(*(None if a is None else a.astype(dtype) for a in qp),
                                            **episode.QP_OPTIONS))
        q0 = np.asarray(ctx.q0)
        states = [(q0, np.zeros_like(q0)), *_episode_states(cell_, steps, settings)]
        for q, qdot in states:
            kin, dyn = capi.evaluate(cm, cd, q, qdot)
            _, qp = fn.prepare(ctx, kin, dyn, q)
            qp = tuple(None if a is None else np.asarray(a) for a in qp)
            ours, ref = solve(qp), solve_reference(*qp)
            if int(ours.status) != Status.SOLVED or ref.status != Status.SOLVED:
                return Check("qp", np.inf, QP_TOLERANCE[dtype], "rel", False,
                             f"{dtype}, not solved: jax {Status(int(ours.status)).name}, "
                             f"clarabel {Status(int(ref.status)).name}")
            f = lambda x: 0.5 * x @ qp[0] @ x + qp[1] @ x  # noqa: E731  the objective
            x_ours = np.asarray(ours.x, np.float64)
            objective_gaps.append(abs(f(x_ours) - f(ref.x)) / max(1.0, abs(f(ref.x))))
            x_gaps.append(np.max(np.abs(x_ours - ref.x)))
    worst = float(max(objective_gaps))
    return Check("qp", worst, QP_TOLERANCE[dtype], "rel", worst <= QP_TOLERANCE[dtype],
                 f"{dtype}, {len(states)} QPs (n = {len(qp[1])}) at rest and after "
                 f"{', '.join(map(str, steps))} plant steps; "
                 f"max |x_jax - x_clarabel| = {max(x_gaps):.2e}")


def check_kinematics(n_states: int = N_RANDOM_STATES, seed: int = 0) -> Check:
    """JAX kinematics and dynamics vs `capi.evaluate` at random states within the joint ranges."""
    cm = model.controller_model()
    cd = mujoco.MjData(cm)
    low, high = np.array([j.range for j in JOINTS]).T  # [rad]
    rng = np.random.default_rng(seed)
    worst, worst_field = 0.0, ""
    with jax.enable_x64(True):
        chain = kinematics.chain_from_model(cm, jnp.float64)

        @jax.jit
        def evaluate(q, qdot):
            kin = kinematics.kinematics(chain, q, qdot)
            return kin, dynamics.dynamics(kin, chain.mass, chain.inertia)

        for _ in range(n_states):
            q, qdot = rng.uniform(low, high), rng.normal(0.0, 1.5, len(JOINTS))  # [rad], [rad/s]
            ours, ref = evaluate(q, qdot), capi.evaluate(cm, cd, q, qdot)
            for group_ours, group_ref in zip(ours, ref):
                for name in group_ref._fields:
                    a, b = np.asarray(getattr(group_ours, name)), np.asarray(getattr(group_ref, name))
                    gap = np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))
                    if gap > worst:
                        worst, worst_field = gap, name
    return Check("kinematics", float(worst), KINEMATICS_TOLERANCE, "rel", bool(worst <= KINEMATICS_TOLERANCE),
                 f"{n_states} random states; largest in {worst_field or '-'}")


def check_episode(duration: float) -> Check:
    """The paper's three cases x both controllers on cpu and jax (one jax batch): the largest COM
    deviation [mm] over the first COM_WINDOW, up to the earlier fall of the two backends (what follows
    is a body tumbling on the floor), and each episode's outcome."""
    from slidebal.sim.rollout_cpu import episode_cpu
    from slidebal.sim.rollout_jax import rollout

    settings = Settings(duration=duration, trace_every=5)
    cells = [cell.scalars(dict(dx=dx, dy=dy, controller=k)) for dx, dy in EPISODE_CASES for k in range(len(cell.CONTROLLERS))]
    batch = {k: np.asarray([c[k] for c in cells], np.int32 if k in cell.CHOICES else np.float32) for k in cells[0]}
    jax_metrics, jax_trace = jax.device_get(rollout(batch, settings, keep_trace=True))
    steps = lambda t: np.round(np.asarray(t) / settings.sim_dt).astype(int)  # noqa: E731  sample times as steps
    outcome = lambda m: (bool(np.asarray(m["fell"]).item()), bool(np.asarray(m["success"]).item()))  # noqa: E731
    worst, same, details = 0.0, True, []
    for i, cell_ in enumerate(cells):
        cpu_metrics, cpu_trace = episode_cpu(cell_, settings, keep_trace=True)
        jax_one = {k: v[i] for k, v in jax_metrics.items()}
        common, i_cpu, i_jax = np.intersect1d(steps(cpu_trace.t), steps(jax_trace.t[i]), return_indices=True)
        until = np.nanmin([COM_WINDOW, cpu_metrics["fall_time"], jax_one["fall_time"]])  # [s]
        window = common * settings.sim_dt <= until + 1e-9
        deviation = 1e3 * np.max(np.linalg.norm(cpu_trace.com[i_cpu][window] - jax_trace.com[i][i_jax][window], axis=-1),
                                 initial=0.0)  # [mm]
        worst, same = max(worst, deviation), same and outcome(cpu_metrics) == outcome(jax_one)
        details.append(f"({cell_['dx']}, {cell_['dy']}) {cell.CONTROLLERS[cell_['controller']]} {deviation:.3f} mm to "
                       f"{until:.3f} s, (fell, success) cpu {outcome(cpu_metrics)} jax {outcome(jax_one)}")
    return Check("episode", float(worst), COM_TOLERANCE_MM, "mm", bool(worst <= COM_TOLERANCE_MM and same),
                 f"{duration} s episodes; " + "; ".join(details))


def plant_start(dx: float, dy: float, crossing: float = 0.0):
    """(qpos (19,), ctrl (12,)) float64: the rigid-lean posture of (dx, dy) [m] at rest on the floor,
    the swing hip turned in by crossing [rad] more, and the controller model's gravity torques there
    [N m], held constant: open loop, the body tips over its foot, a motion with the contacts loaded
    and shifting, over hundreds of steps."""
    cm = model.controller_model()
    with jax.enable_x64(True):
        chain = kinematics.chain_from_model(cm, jnp.float64)
        q = np.array(jax.jit(posture.displaced)(chain, jax.jit(posture.nominal)(chain), dx, dy))
        q[[j.name for j in JOINTS].index("swing_hip_adduction")] += crossing
        qpos = np.asarray(plant.initial_qpos(jnp.asarray(q)))
    _, dyn = capi.evaluate(cm, mujoco.MjData(cm), q, np.zeros(len(q)))
    return qpos, np.asarray(dyn.gravity)


def c_plant_run(qpos, ctrl, n: int = PLANT_STEPS):
    """C MuJoCo from qpos (19,) under constant ctrl (12,) [N m]: qpos (n, 19) after each step and the
    root contact force (n, 3) [N] of each step's forward pass."""
    m = model.plant_model()
    d = mujoco.MjData(m)
    d.qpos[:], d.ctrl[:] = qpos, ctrl
    qs, forces = [], []
    for _ in range(n):
        mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
        forces.append(np.array(plant.root_wrench(d)[0]))  # a copy: on MjData it is a view of qfrc_constraint
    return np.stack(qs), np.stack(forces)


def mjx_plant_run(qpos, ctrl, dtype, n: int = PLANT_STEPS):
    """The MJX plant, vmapped over the leading axis of qpos (B, 19) and ctrl (B, 12), one jitted scan
    in `dtype`: (qpos (B, n, 19), root force (B, n, 3) [N], compile seconds)."""
    m = plant.put_model()
    d0 = jax.vmap(lambda q: mjx.make_data(m).replace(qpos=q))(jnp.asarray(qpos, dtype))  # under the caller's x64 mode

    def run(d, u):
        def body(d, _):
            d = plant.step(m, d, u)
            return d, (d.qpos, plant.root_wrench(d)[0])

        return jax.lax.scan(body, d, None, length=n)[1]

    start = time.perf_counter()
    compiled = jax.jit(jax.vmap(run)).lower(d0, jnp.asarray(ctrl, dtype)).compile()
    seconds = time.perf_counter() - start
    qs, forces = compiled(d0, jnp.asarray(ctrl, dtype))
    return np.asarray(qs, np.float64), np.asarray(forces, np.float64), seconds


def body_positions(qs):
    """(n, nbody, 3) [m] world body positions of plant qpos rows (n, 19) (C forward kinematics)."""
    m = model.plant_model()
    d = mujoco.MjData(m)
    out = []
    for q in qs:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out.append(d.xpos.copy())
    return np.stack(out)


def loaded_steps(c_forces, p: BipedParams = BipedParams()) -> int:
    """Steps before C MuJoCo's stance foot first unloads (normal force < 5 % of the weight): beyond,
    the body is in free flight and impacts, where two contact solvers part however exact (an episode
    counts it as a fall)."""
    unloaded = np.nonzero(c_forces[:, 2] < 0.05 * p.mass * dynamics.GRAVITY)[0]
    return int(unloaded[0]) if len(unloaded) else len(c_forces)


def check_plant(dtype: str, cells=PLANT_CELLS, n: int = PLANT_STEPS) -> Check:
    """MJX vs C MuJoCo: the largest body-position gap [mm] from each cell's posture, over the steps
    while the stance foot carries the body (at most n)."""
    starts = [plant_start(*c) for c in cells]
    qpos, ctrl = (np.stack(a) for a in zip(*starts))
    with jax.enable_x64(dtype == "float64"):
        mjx_qs, mjx_forces, seconds = mjx_plant_run(qpos, ctrl, getattr(jnp, dtype), n)
    gaps, moved, windows = [], [], []
    for k, (q0, u) in enumerate(starts):
        c_qs, c_forces = c_plant_run(q0, u, n)
        w = loaded_steps(c_forces)
        if not np.all(np.isfinite(mjx_qs[k, :w])):
            return Check("plant", np.inf, PLANT_TOLERANCE_MM[dtype], "mm", False, f"MJX went non-finite from {cells[k]}")
        gaps.append(1e3 * np.linalg.norm(body_positions(mjx_qs[k, :w]) - body_positions(c_qs[:w]), axis=-1).max())
        moved.append(1e3 * np.linalg.norm(body_positions(c_qs[w - 1:w]) - body_positions(q0[None]), axis=-1).max())
        windows.append(w)
    worst = float(max(gaps))
    return Check("plant", worst, PLANT_TOLERANCE_MM[dtype], "mm", worst <= PLANT_TOLERANCE_MM[dtype],
                 f"{dtype}, from (dx, dy, crossing) = {list(cells)} over {windows} steps (foot loaded; at most {n}); "
                 f"the bodies moved {', '.join(f'{v:.0f}' for v in moved)} mm; compiled in {seconds:.0f} s on {jax.default_backend()}")


def print_table(checks: list[Check]) -> None:
    print(f"{'check':<12} {'worst':>10} {'tolerance':>10} {'unit':<5} verdict  detail")
    for c in checks:
        print(f"{c.name:<12} {c.value:>10.3g} {c.tolerance:>10.3g} {c.unit:<5} "
              f"{'PASS' if c.passed else 'FAIL':<8} {c.detail}")


def main(args: argparse.Namespace) -> int:
    backend = resolve_backend(args.backend)
    checks = [check_qp("float64"), check_qp("float32"), check_kinematics()]
    if backend == "jax":
        checks += [check_plant("float32"), check_plant("float64")]
        duration = 0.1 if args.quick else COM_WINDOW  # [s]
        print(f"episode check: {duration} s on cpu and jax (MJX compiles first; minutes on a CPU)", flush=True)
        checks.append(check_episode(duration))
    print_table(checks)
    skipped = [] if backend == "jax" else ["plant float32", "plant float64", "episode"]
    print("overall:", verdict(checks, skipped))
    if skipped:
        print(f"(backend {args.backend!r} resolves to {backend}; --backend jax runs the skipped checks, "
              "MJX compiling for minutes on a CPU)")
    return 0 if all(c.passed for c in checks) else 1


def verdict(checks: list[Check], skipped: list[str]) -> str:
    """FAIL if a check failed; PASS only if none was skipped; else what passed and what did not run."""
    if not all(c.passed for c in checks):
        return "FAIL"
    return f"PASS of the {len(checks)} checks run; not run: {', '.join(skipped)}" if skipped else "PASS"
