"""Roll-pitch-yaw angles and their rates in the paper's convention (eq. 11-13).

Convention (paper section II.B): rotate by pitch beta about the fixed y axis, then by roll gamma
about the fixed x axis, then by yaw alpha about the fixed z axis:

    R = Rz(alpha) @ Rx(gamma) @ Ry(beta)

Angles are ordered (roll gamma, pitch beta, yaw alpha) everywhere in slidebal.

The angular velocity is omega = E(alpha, gamma) @ [gamma_dot, beta_dot, alpha_dot] (eq. 11) with

    E = [[c_a, -s_a c_g, 0],
         [s_a,  c_a c_g, 0],
         [0,    s_g,     1]]

Note: the paper prints the (3, 2) entry of eq. 11 as s_alpha; differentiating R gives s_gamma,
which is also what the paper's eq. 13 (third row, c_gamma beta_dot gamma_dot) implies. Eq. 12 is
omega_dot = Phi + E @ [gamma_ddot, beta_ddot, alpha_ddot] (the paper's first entry, printed as
gamma_dot, is gamma_ddot).

Pure jax.numpy functions: jit- and vmap-able; they also accept NumPy arrays.
"""

from __future__ import annotations

import jax.numpy as jnp

from slidebal.qp import unrolled


def angles(R):
    """(3, 3) rotation -> (3,) [rad] (roll gamma, pitch beta, yaw alpha)."""
    gamma = jnp.arcsin(jnp.clip(R[2, 1], -1.0, 1.0))
    beta = jnp.arctan2(-R[2, 0], R[2, 2])
    alpha = jnp.arctan2(-R[0, 1], R[1, 1])
    return jnp.stack([gamma, beta, alpha])


def matrix(e):
    """(3,) (roll, pitch, yaw) -> (3, 3) R = Rz(alpha) Rx(gamma) Ry(beta)."""
    g, b, a = e[0], e[1], e[2]
    cg, sg, cb, sb, ca, sa = jnp.cos(g), jnp.sin(g), jnp.cos(b), jnp.sin(b), jnp.cos(a), jnp.sin(a)
    rz = jnp.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    rx = jnp.array([[1.0, 0.0, 0.0], [0.0, cg, -sg], [0.0, sg, cg]])
    ry = jnp.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return unrolled.matmul(unrolled.matmul(rz, rx), ry)


def rate_matrix(e):
    """(3, 3) E of eq. 11: omega = E @ e_dot, e = (roll, pitch, yaw)."""
    g, a = e[0], e[2]
    cg, sg, ca, sa = jnp.cos(g), jnp.sin(g), jnp.cos(a), jnp.sin(a)
    zero, one = jnp.zeros_like(g), jnp.ones_like(g)
    return jnp.array([[ca, -sa * cg, zero], [sa, ca * cg, zero], [zero, sg, one]])


def phi(e, e_dot):
    """(3,) Phi of eq. 13 = (dE/dt) @ e_dot, the velocity part of omega_dot."""
    g, a = e[0], e[2]
    gd, bd, ad = e_dot[0], e_dot[1], e_dot[2]
    cg, sg, ca, sa = jnp.cos(g), jnp.sin(g), jnp.cos(a), jnp.sin(a)
    return jnp.stack([
        (-sa * gd - ca * cg * bd) * ad + (sa * sg * bd) * gd,
        (ca * gd - sa * cg * bd) * ad + (-ca * sg * bd) * gd,
        (cg * bd) * gd,
    ])


def rates(e, omega):
    """(3,) e_dot from the angular velocity omega (3,) [rad/s] (eq. 11 inverted)."""
    return unrolled.matmul(unrolled.inv3(rate_matrix(e)), omega)


def accel_map(e, omega):
    """e_ddot = M @ omega_dot + m (eq. 12 inverted): returns (M (3, 3), m (3,))."""
    E = rate_matrix(e)
    M = unrolled.inv3(E)
    return M, -unrolled.matmul(M, phi(e, unrolled.matmul(M, omega)))
