"""`mjx`: mujoco.mjx, imported without the lines its optional Warp backend prints to stdout
("Failed to import warp: ...") where the warp package is absent. slidebal runs MJX's JAX
implementation only, so those lines are noise in a command's output; anything else printed on
import is passed on."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()) as _printed:
    from mujoco import mjx  # noqa: F401

for _line in _printed.getvalue().splitlines():
    if not _line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:")):
        print(_line)
