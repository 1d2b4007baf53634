"""Process-wide JAX settings, applied once on import of the package.

- float32 matrix products at full precision: JAX's default on GPUs is TF32, which made MJX go NaN
  within a few steps on an H100 (DESIGN.md section 7).
- the persistent compilation cache under the user's cache folder (SLIDEBAL_CACHE_DIR overrides),
  because compiling MJX programs takes tens of seconds to minutes on small CPUs.
"""

import os
import pathlib

import jax

jax.config.update("jax_default_matmul_precision", "highest")

_cache = pathlib.Path(
    os.environ.get("SLIDEBAL_CACHE_DIR")
    or pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache")) / "slidebal" / "jax"
)
try:
    _cache.mkdir(parents=True, exist_ok=True)
except OSError:  # read-only home: run without a persistent cache
    pass
else:
    jax.config.update("jax_compilation_cache_dir", str(_cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
