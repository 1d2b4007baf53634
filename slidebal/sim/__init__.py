"""Closed-loop episodes of the biped: the jax (MJX) and cpu (MuJoCo C + Clarabel) backends."""
