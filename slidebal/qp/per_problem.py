"""`per_problem(solve_batch)`: a batch-first solver (solve_qp_fixed, solve_qp_pallas) as a function
of ONE problem whose `jax.vmap` is a single call of the batch solver on the stacked problems.

Why: code that handles one instance and is vmapped over many (the jax backend's control step, under
`vmap` and `lax.scan`) would otherwise batch the solver by vmapping its per-problem operations, which
gives XLA's batched small linear algebra (fixed.py's module docstring says what that costs). With
this wrapper the vmapped program calls the batch-minor, fused solver once per control step. Arguments
that are not batched (shared by all instances) are broadcast. Without vmap it solves a batch of one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap


def per_problem(solve_batch):
    """solve_batch(*arrays) -> pytree of arrays, every argument and output with a leading batch axis.
    Returns the function of one problem (the same arguments and outputs without that axis)."""

    @custom_vmap
    def solve_one(*arrays):
        out = solve_batch(*(jnp.asarray(a)[None] for a in arrays))
        return jax.tree.map(lambda a: a[0], out)

    @solve_one.def_vmap
    def solve_stacked(batch, batched, *arrays):
        arrays = [a if b else jnp.broadcast_to(a, (batch,) + jnp.shape(a)) for a, b in zip(arrays, batched)]
        out = solve_batch(*arrays)
        return out, jax.tree.map(lambda _: True, out)

    return solve_one
