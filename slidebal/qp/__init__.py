"""Batched dense QP solver in pure JAX (`solve_qp`), its fixed-iteration batch-minor variant for
inequalities and bounds (`solve_qp_fixed`), the same solver in two Pallas GPU kernels
(`solve_qp_pallas`), its Clarabel reference (`solve_reference`), and `per_problem`, which makes
a batch solver callable per problem under `jax.vmap`.

Usable without the rest of slidebal: it needs only jax, numpy and, for the reference, qpsolvers
with Clarabel.
"""

from slidebal.qp.fixed import solve_qp_fixed
from slidebal.qp.pallas import solve_qp_pallas
from slidebal.qp.per_problem import per_problem
from slidebal.qp.solver import solve_qp
from slidebal.qp.types import QP, Solution, Status

__all__ = ["QP", "Solution", "Status", "solve_qp", "solve_qp_fixed", "solve_qp_pallas", "solve_reference", "per_problem"]


def __getattr__(name):  # the reference imports qpsolvers only when asked for
    if name == "solve_reference":
        from slidebal.qp.reference import solve_reference

        return solve_reference
    raise AttributeError(name)
