"""The files slidebal ships inside the package, read through importlib.resources: the plant's MJCF
(`slidebal/assets/biped.xml`) and the sweep configs (`slidebal/sweeps/*.toml`). The repository's
assets/ and sweeps/ are links to these two folders, so that `slidebal sweep sweeps/quick.toml`
works from a checkout and `slidebal sweep quick` anywhere.

A shipped config goes by its name, the file's stem; its description is the first line of its
leading comment.
"""

from __future__ import annotations

import pathlib
from importlib.resources import files
from importlib.resources.abc import Traversable

ASSET = files("slidebal") / "assets" / "biped.xml"  # the plant, as `python -m slidebal.model` writes it
SWEEPS = files("slidebal") / "sweeps"


def configs() -> dict[str, Traversable]:
    """name -> file of every shipped config, by name."""
    found = {entry.name.removesuffix(".toml"): entry for entry in SWEEPS.iterdir() if entry.name.endswith(".toml")}
    return dict(sorted(found.items()))


def description(config: Traversable) -> str:
    """The first line of a config's leading comment, without its '#' ('' where it starts with none)."""
    first = config.read_text().lstrip().partition("\n")[0]
    return first.removeprefix("#").strip() if first.startswith("#") else ""


def config_file(config: str | pathlib.Path | Traversable) -> pathlib.Path | Traversable:
    """The file a config argument names: an existing path, else the shipped config of that name,
    else the path itself (whose reading then fails with "no such file")."""
    if not isinstance(config, (str, pathlib.PurePath)):
        return config  # a resource already, e.g. SWEEPS / "paper.toml"
    path = pathlib.Path(config)
    if not path.is_file() and str(config) in configs():
        return configs()[str(config)]
    return path
