"""slidebal: batched single-leg humanoid balance with the sliding controller of the paper."""

from slidebal import _jax_setup  # noqa: F401  (precision and compilation cache, before any jit)

__version__ = "0.2.0"


def sweep(config, **overrides):
    """Run a sweep config (path or mapping) and return its cells as a pandas.DataFrame."""
    from slidebal.engine import run_sweep

    return run_sweep(config, **overrides)
