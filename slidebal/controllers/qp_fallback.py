"""What the sliding controller acts on when its QP solve did not succeed (pure JAX, per instance).

Where the solver reports the condensed QP solved and its x is finite, the controller acts on x.
Otherwise (the solver's iterate cap reached, a problem it certified infeasible, a numerical error,
or a non-finite x) it takes the fallback: the first finite one of

    clip(x, lb, ub)   the solver's last iterate held in the QP's joint-limit box, where x is finite
                      (the controller's solvers are elastic, so that iterate trades the cost against
                      the violation of G qddot <= h; the box, which they keep hard, is never empty)
    clip(0, lb, ub)   no joint acceleration beyond what the box demands (tau = the model's bias)
    0                 where even the box is not finite (a plant state that is no longer finite)

so that no NaN or infinity leaves the QP solve. The metric qp_unsolved counts the control steps that
took the fallback (sim/episode.py).
"""

from __future__ import annotations

import jax.numpy as jnp

from slidebal.qp.types import QP


def qddot(qp: QP, x, solved):
    """(qddot (n,) [rad/s^2] finite, fallback () bool) from the solver's x (n,) and verdict solved ()
    on the condensed QP qp (its box lb, ub (n,))."""
    finite = lambda v: jnp.all(jnp.isfinite(v))  # noqa: E731
    fallback = ~(solved & finite(x))
    held = jnp.where(finite(x), jnp.clip(x, qp.lb, qp.ub), jnp.nan)
    rest = jnp.clip(jnp.zeros_like(x), qp.lb, qp.ub)
    chosen = jnp.where(finite(held), held, jnp.where(finite(rest), rest, 0.0))
    return jnp.where(fallback, chosen, x), fallback
