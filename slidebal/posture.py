"""Postures: the balanced nominal stance and the disturbed initial states of paper section III.

- nominal: the joint table's angles (swing leg lifted), with the stance ankle roll and pitch
  chosen so that the whole-body COM is above the stance ankle and the stance hip set to
  -(ankle + knee) so that the torso is upright.
- displaced: the nominal posture leaned about the stance ankle until the COM's ground projection
  is displaced by (dx, dy); stance foot flat, all velocities zero. Two ways (the paper shows the
  displaced posture only as a picture): `rigid`, the whole body tilts (only the two stance-ankle
  angles change; the torso leans with it), or `upright`, the stance leg tilts and the stance hip
  takes the tilt back, so the torso and swing leg keep their nominal orientation (`lean`).

Both are small Newton solves in the two ankle angles, pure JAX (vmap over (dx, dy)); the cpu and
jax backends call the same jitted function, so both start from identical states.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from slidebal import kinematics, outputs
from slidebal.params import BipedParams
from slidebal.qp.unrolled import matmul

ROLL, PITCH, KNEE, HIP_FLEX, HIP_ADD = 0, 1, 2, 3, 4  # stance joint indices (params.JOINTS)
NEWTON_STEPS = 12


def com_xy(chain, q):
    """(2,) [m] the whole-body COM's ground projection at joint angles q (n,)."""
    com = kinematics.link_coms(chain, kinematics.forward(chain, q))
    return matmul(chain.mass / jnp.sum(chain.mass), com[:, :2])


def _solve_ankle(chain, q_of_ankle, target, ankle0):
    """Newton iterations on the ankle (roll, pitch) so that COM xy = target (2,) [m]."""
    residual = lambda a: com_xy(chain, q_of_ankle(a)) - target  # noqa: E731

    def newton(_, a):
        return a - jnp.linalg.solve(jax.jacfwd(residual)(a), residual(a))

    return jax.lax.fori_loop(0, NEWTON_STEPS, newton, ankle0)


def _upright(table):
    """Ankle (roll, pitch) (2,) [rad] -> posture: the stance hip cancels the leg's tilt (torso upright)."""
    def q_of(a):
        q = table.at[ROLL].set(a[0]).at[PITCH].set(a[1])
        return q.at[HIP_ADD].set(-a[0]).at[HIP_FLEX].set(-(a[1] + table[KNEE]))

    return q_of


def nominal(chain: kinematics.Chain, p: BipedParams = BipedParams()):
    """(n,) [rad] balanced single-leg stance, COM above the stance ankle, torso upright."""
    table = jnp.asarray(np.array([j.nominal for j in p.joints]), chain.mass.dtype)
    zero = jnp.zeros(2, table.dtype)
    return _upright(table)(_solve_ankle(chain, _upright(table), zero, zero))


def lean(q_nominal, upright=False):
    """The lean family: ankle (roll, pitch) (2,) [rad] -> posture (n,) [rad]; `upright` (a bool, may
    be traced) has the stance hip take the tilt back, else only the two ankle angles change. One map,
    not one for each: one Newton loop in a compiled sweep."""
    def q_of(a):
        return jnp.where(upright, _upright(q_nominal)(a), q_nominal.at[ROLL].set(a[0]).at[PITCH].set(a[1]))

    return q_of


def lean_axes(q_nominal, upright=False):
    """(n, 2) the joint rates [rad/s] of the lean per unit ankle (roll, pitch) rate: the Jacobian of
    `lean` (an affine map, so the same at every lean)."""
    return jax.jacfwd(lean(q_nominal, upright))(q_nominal[jnp.array([ROLL, PITCH])])


def displaced(chain: kinematics.Chain, q_nominal, dx, dy, upright=False):
    """(n,) [rad] the nominal posture leaned about the stance ankle: COM xy at (dx, dy) [m]; `upright`
    (a bool, may be traced) keeps the torso and swing leg at their nominal orientation."""
    base = q_nominal[jnp.array([ROLL, PITCH])]
    q_of = lean(q_nominal, upright)
    return q_of(_solve_ankle(chain, q_of, jnp.stack([dx, dy]), base))


def setpoint(chain: kinematics.Chain, q_nominal):
    """(12,) output setpoint y_set = h(q_nominal): COM above the ankle, the nominal body and swing foot."""
    kin = kinematics.kinematics(chain, q_nominal, jnp.zeros_like(q_nominal))
    return outputs.outputs(kin, chain.mass).y
