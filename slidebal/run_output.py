"""The output folder of `slidebal run`: a new or empty folder, or the run's own earlier output,
which a run replaces whole (never a folder holding other files: they would be mixed with its own).

A run's folder lists what the run wrote in MANIFEST; it is written in a staging folder beside it
and put in its place once complete, so a killed run leaves the earlier output as it was.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
from typing import Callable

from slidebal.errors import InputError
from slidebal.store import check_writable

MANIFEST = ".slidebal-run.json"  # {"command": [...], "entries": [the names the run wrote into the folder]}
_STAGING = ".tmp-"  # prefix of the staging folder beside the output folder


def check(out: pathlib.Path, option: str = "--out") -> None:
    """InputError unless a run may write `out`: a writable new or empty folder, or its own earlier output."""
    if out.resolve() in (pathlib.Path.cwd(), *pathlib.Path.cwd().parents):
        raise InputError(f"{option} {str(out)!r}: is the working folder or one above it; give a folder for the "
                         f"run's files, e.g. {option} results/run")
    check_writable(out)
    foreign = _foreign(out)
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise InputError(f"{out}: holds {', '.join(foreign[:3])}{more}, which no earlier slidebal run wrote there; "
                         f"choose another {option} folder, or empty this one")


def _foreign(out: pathlib.Path) -> list[str]:
    """The entries of folder `out` that are not its earlier run's (all of them without a manifest)."""
    if not out.is_dir():
        return []
    try:
        own = set(json.loads((out / MANIFEST).read_text())["entries"]) | {MANIFEST}
    except (OSError, ValueError, KeyError, TypeError):
        own = set()
    return sorted(set(os.listdir(out)) - own)


def replace(out: pathlib.Path, write: Callable[[pathlib.Path], None], command: list[str]) -> None:
    """write(a staging folder), then put that folder in `out`'s place: the earlier output goes whole."""
    staging = out.resolve().with_name(_STAGING + out.resolve().name)
    shutil.rmtree(staging, ignore_errors=True)  # a killed run's
    staging.mkdir(parents=True)
    write(staging)
    (staging / MANIFEST).write_text(json.dumps({"command": command, "entries": sorted(os.listdir(staging))}))
    if out.exists():
        shutil.rmtree(out)
    os.replace(staging, out)
