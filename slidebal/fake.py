"""A tiny fake plant that lets the sweep engine, CLI and reports be tested in seconds.

Each instance is a linear inverted pendulum (COM at height HEIGHT over a point foot) balanced by
an ankle torque, i.e. a ZMP bounded by a rectangular foot. Two "controllers" pick an acceleration
command for the COM; the torque that realises it assumes the nominal mass, so `mass_error` (true
mass / nominal) leaves part of gravity uncompensated:
  - "static":  PD with stiffness static_com_kp [N/m] and damping static_com_kd_ratio x stiffness;
  - "sliding": a stiffer PD plus (if `sliding` = 1) a saturated sliding-surface term that fights the
    model error, and a wider reach (CMP beyond the foot, as with hip angular momentum).
Only +, -, *, /, sqrt, clip and comparisons are used, so results are bit-identical however the batch
is split over devices. Everything is arrays of shape (B,) or (B, 2) (x, y); one jit per Settings.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from slidebal import devices
from slidebal.dynamics import GRAVITY
from slidebal.simulator import CORE_METRICS, Parameter, Settings

HEIGHT = 0.8  # [m] COM height
MASS = 30.0  # [kg] nominal mass
OMEGA2 = GRAVITY / HEIGHT  # [1/s^2] pendulum constant
FOOT_LOW = (-0.05, -0.05)  # [m] (x, y) lowest ZMP the foot allows
FOOT_HIGH = (0.20, 0.05)  # [m] (x, y) highest ZMP
SLIDING_REACH = 0.03  # [m] how far beyond the foot the sliding controller's CMP may go
FALL_DISTANCE = 0.3  # [m] horizontal COM distance that counts as a fall
SLIDING_KP = 12.0  # [1/s^2]
SLIDING_KD = 7.0  # [1/s]
SLIDING_GAIN = 3.0  # [m/s^2] sliding term amplitude
SLIDING_LAMBDA = 4.0  # [1/s] sliding surface s = v + lambda x
SLIDING_PHI = 0.2  # [m/s] boundary layer width of the saturation

CONTROLLERS = ("sliding", "static")
PARAMETERS = (
    Parameter("dx", 0.0, "m", "initial COM displacement, forward", -0.5, 0.5),
    Parameter("dy", 0.0, "m", "initial COM displacement, left", -0.5, 0.5),
    Parameter("controller", 0, "", "balance controller", choices=CONTROLLERS),
    Parameter("sliding", 1.0, "-", "sliding controller: 1 = sliding term on, 0 = off", 0.0, 1.0),
    Parameter("static_com_kp", 1000.0, "N/m", "static controller: COM stiffness", 1.0, 1e5),
    Parameter("static_com_kd_ratio", 0.3, "s", "static controller: COM damping / stiffness", 0.0, 10.0),
    Parameter("mass_error", 1.0, "-", "true mass / the controller's nominal mass", 0.2, 5.0),
)
# Each controller's tunable parameters and default search spans: name -> (low, high, log).
TUNABLE = {
    "sliding": {"sliding": (0.0, 1.0, False)},
    "static": {"static_com_kp": (50.0, 1e4, True), "static_com_kd_ratio": (0.01, 3.0, True)},  # [N/m], [s]
}
METRICS = CORE_METRICS + ("max_com_error", "final_com_error")


def _command(p: dict[str, jax.Array], pos: jax.Array, vel: jax.Array) -> jax.Array:
    """(B, 2) COM acceleration command [m/s^2] of each instance's controller."""
    kp = (p["static_com_kp"] / MASS)[:, None]  # [1/s^2]
    kd = p["static_com_kd_ratio"][:, None] * kp  # [1/s]
    static = -kp * pos - kd * vel
    surface = jnp.clip((vel + SLIDING_LAMBDA * pos) / SLIDING_PHI, -1.0, 1.0)
    sliding = -SLIDING_KP * pos - SLIDING_KD * vel - p["sliding"][:, None] * SLIDING_GAIN * surface
    return jnp.where((p["controller"] == CONTROLLERS.index("sliding"))[:, None], sliding, static)


def _zmp(p: dict[str, jax.Array], pos: jax.Array, vel: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(B, 2) realised ZMP [m] and (B,) margin [m] of the wanted ZMP to the foot's edge (< 0: outside)."""
    wanted = (pos - _command(p, pos, vel) / OMEGA2) / p["mass_error"][:, None]
    low, high = jnp.asarray(FOOT_LOW, pos.dtype), jnp.asarray(FOOT_HIGH, pos.dtype)
    reach = jnp.where(p["controller"] == CONTROLLERS.index("sliding"), SLIDING_REACH, 0.0)[:, None]
    margin = jnp.minimum(wanted - low, high - wanted).min(axis=1)
    return jnp.clip(wanted, low - reach, high + reach), margin


@functools.partial(jax.jit, static_argnames="settings")
def simulate(p: dict[str, jax.Array], settings: Settings) -> dict[str, jax.Array]:
    """Parameters name -> (B,) to metrics name -> (B,); semi-implicit Euler at settings.sim_dt."""
    dtype = jnp.dtype(settings.dtype)
    p = {name: v if name == "controller" else v.astype(dtype) for name, v in p.items()}
    dt = settings.sim_dt
    n_control = settings.control_steps
    pos = jnp.stack([p["dx"], p["dy"]], axis=1)  # (B, 2) [m]
    nan = jnp.full(pos.shape[:1], jnp.nan, dtype)

    def plant_step(carry, step):
        pos, vel, zmp, fall_time, unsettled_until, max_err = carry
        vel = vel + dt * OMEGA2 * (pos - zmp)
        pos = pos + dt * vel
        t = (step + 1) * dt  # [s]
        err, speed = jnp.sqrt((pos**2).sum(axis=1)), jnp.sqrt((vel**2).sum(axis=1))
        fall_time = jnp.where(jnp.isnan(fall_time) & (err > FALL_DISTANCE), t, fall_time)
        inside = (err < settings.com_tolerance) & (speed < settings.velocity_tolerance)
        unsettled_until = jnp.where(inside, unsettled_until, t)
        return (pos, vel, zmp, fall_time, unsettled_until, jnp.maximum(max_err, err)), None

    def control_step(carry, k):
        state, min_margin = carry
        zmp, margin = _zmp(p, state[0], state[1])  # held for control_every plant steps
        steps = k * settings.control_every + jnp.arange(settings.control_every)
        state, _ = jax.lax.scan(plant_step, (state[0], state[1], zmp, *state[3:]), steps)
        return (state, jnp.minimum(min_margin, margin)), None

    zero = jnp.zeros_like(nan)
    start = (pos, jnp.zeros_like(pos), jnp.zeros_like(pos), nan, zero, zero)
    (state, min_margin), _ = jax.lax.scan(control_step, (start, jnp.full_like(nan, jnp.inf)), jnp.arange(n_control))
    pos, _, _, fall_time, unsettled_until, max_err = state
    fell = ~jnp.isnan(fall_time)
    settled = (unsettled_until < n_control * settings.control_every * dt) & ~fell
    return {
        "success": settled,
        "fell": fell,
        "fall_time": fall_time,  # [s], nan if it never fell
        "settle_time": jnp.where(settled, unsettled_until, jnp.nan),  # [s], nan if not settled
        "min_fri_margin": min_margin,  # [m] here: ZMP margin to the foot's edge
        "max_com_error": max_err,  # [m]
        "final_com_error": jnp.sqrt((pos**2).sum(axis=1)),  # [m]
    }


class FakeSimulator:
    """The fake plant behind the Simulator contract; `backend` is only recorded (it is always JAX)."""

    name = "fake"
    parameters = PARAMETERS
    tunable = TUNABLE
    metrics = METRICS
    max_batch = None

    def __init__(self, backend: str = "jax"):
        self.backend = backend

    def run(self, cells, settings: Settings) -> dict[str, np.ndarray]:
        with jax.enable_x64(settings.dtype == "float64"):
            arrays = devices.shard({p.name: np.asarray(cells[p.name]) for p in PARAMETERS})
            return {name: np.asarray(v) for name, v in simulate(arrays, settings).items()}
