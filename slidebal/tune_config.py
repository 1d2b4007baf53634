"""Tune configs: which controller parameters `slidebal tune` searches, on which displacements, how.

Read like sweep configs (slidebal.config.load: TOML plus `--set` overrides, unknown keys and bad
types refused with `FILE: KEY: problem; fix`), then checked against the plant's parameter table and
its controllers' tunable spans (`check`). docs/tune.md is the full reference:

    plant = "biped"                 # biped | fake
    backend = "jax"
    controller = "sliding"
    tune = ["com_kp", "com_kd"]     # default: every tunable parameter of the controller
    generations = 30                # the budget: generations x population settings
    population = 64
    sampler = "cmaes"               # cmaes | tpe
    seed = 0
    model_error = [0.8, 1.0, 1.2]   # each variant sets every *_error parameter; scores average over them
    [span]                          # narrower spans than the parameter table's
    com_kp = {low = 10.0, high = 40.0, log = true}
    [fixed]                         # other parameters, fixed for every cell
    sliding = 1
    [train]                         # displacements the score counts: a dx x dy grid, or points
    points = [[0.235, 0.0], [-0.06, 0.0]]
    [held_out]                      # displacements reported beside it (training points left out)
    dx = {start = -0.15, stop = 0.35, num = 41}
    dy = {start = -0.15, stop = 0.15, num = 41}
"""

from __future__ import annotations

import itertools
import pathlib
from typing import Annotated, Any, Literal

import pydantic
from pydantic import BaseModel, Field

from slidebal.config import _STRICT, DECIMALS, Axis, FolderName, Range, SettingsTable, Sourced, Span, _check_value
from slidebal.plants import BACKENDS, PLANTS
from slidebal.simulator import Parameter, Settings

MAP = ("dx", "dy")  # [m] the displacement of a point
ERROR_SUFFIX = "_error"  # the plant's model-error parameters: controller model / truth
SAMPLERS = ("cmaes", "tpe")


class Points(BaseModel):
    """Initial COM displacements [m]: a dx x dy grid (each a range or a list), or a list of points."""

    model_config = _STRICT
    dx: Axis | None = None
    dy: Axis | None = None
    points: list[Annotated[list[float], Field(min_length=2, max_length=2)]] | None = Field(default=None, min_length=1)  # [[dx, dy], ...]

    @pydantic.model_validator(mode="after")
    def _one_form(self) -> Points:
        grid = self.dx is not None or self.dy is not None
        if grid == (self.points is not None):
            raise ValueError("give either dx and dy (a grid) or points (a list of [dx, dy]), not both nor neither")
        if grid and (self.dx is None or self.dy is None):
            raise ValueError("a grid needs both dx and dy; add the missing one, e.g. dy = [0.0]")
        return self

    def values(self) -> list[tuple[float, float]]:
        """The points (dx, dy) [m], rounded to DECIMALS: the grid's in dx-major order, or the list's."""
        if self.points is not None:
            pairs = self.points
        else:
            axes = [axis.values() if isinstance(axis, Range) else list(axis) for axis in (self.dx, self.dy)]
            pairs = itertools.product(*axes)
        return [(round(float(x), DECIMALS), round(float(y), DECIMALS)) for x, y in pairs]


class TuneConfig(Sourced):
    """A whole tuning run."""

    name: FolderName = "tune"
    plant: Literal[PLANTS] = "biped"
    backend: Literal[BACKENDS] = "auto"
    batch_size: int = Field(default=8192, ge=1)  # cells per simulator call; a generation's sweep is split into such calls
    out: str | None = Field(default=None, min_length=1)
    controller: str = "sliding"
    tune: list[str] | None = Field(default=None, min_length=1)
    span: dict[str, Span] = Field(default_factory=dict)
    fixed: dict[str, Any] = Field(default_factory=dict)
    generations: int = Field(default=30, ge=1)
    population: int = Field(default=64, ge=2)
    sampler: Literal[SAMPLERS] = "cmaes"
    seed: int = Field(default=0, ge=0)
    model_error: list[float] = Field(default=[1.0], min_length=1)
    settings: SettingsTable = Field(default_factory=SettingsTable)
    train: Points
    held_out: Points

    @property
    def out_dir(self) -> pathlib.Path:
        return pathlib.Path(self.out if self.out is not None else pathlib.Path("results") / self.name)

    def simulator_settings(self) -> Settings:
        return Settings(**self.settings.model_dump())

    def searched(self, tunable: dict[str, tuple[float, float, bool]]) -> dict[str, Span]:
        """The tuned parameters, each -> its span: the config's [span] where it gives one, else the
        plant's default (tunable: the controller's name -> (low, high, log))."""
        names = self.tune if self.tune is not None else list(tunable)
        return {name: self.span.get(name) or Span(low=tunable[name][0], high=tunable[name][1], log=tunable[name][2])
                for name in names}

    def held_out_points(self) -> list[tuple[float, float]]:
        """The held-out points but those that are also training points."""
        train = set(self.train.values())
        return [p for p in self.held_out.values() if p not in train]

    def origin(self) -> dict:
        """What decides the trials and their scores: all but the budget (generations), the output
        folder and the batching. A study continues only under the same origin."""
        return self.model_dump(mode="json", exclude={"generations", "out", "batch_size", "name"})


def load(config, overrides={}) -> TuneConfig:
    from slidebal import config as sweep_config

    return sweep_config.load(config, overrides, model=TuneConfig)


def check(config: TuneConfig, parameters: tuple[Parameter, ...], tunable: dict, plant: str) -> None:
    """Check names and values against the plant's parameter table and tunable spans; InputError naming the key."""
    table = {p.name: p for p in parameters}
    controllers = table["controller"].choices
    if config.controller not in controllers:
        raise config.fail("controller", f"{config.controller!r} is not a controller of plant {plant!r}; "
                                        f"write one of {list(controllers)}")
    own = tunable[config.controller]
    for i, name in enumerate(config.tune or []):
        if name not in own:
            raise config.fail(f"tune[{i}]", f"{name!r} is not a tunable parameter of the {config.controller} "
                                            f"controller ({plant}); use some of: {', '.join(own)}")
        if name in config.tune[:i]:
            raise config.fail(f"tune[{i}]", f"names {name} twice; give each parameter once")
    searched = config.searched(own)
    for name, span in config.span.items():
        if name not in searched:
            raise config.fail(f"span.{name}", f"{name} is not tuned; add it to tune, or remove its span")
        for end in ("low", "high"):
            _check_value(config, f"span.{name}.{end}", table[name], getattr(span, end))
    errors = [name for name in table if name.endswith(ERROR_SUFFIX)]
    for name, value in config.fixed.items():
        key = f"fixed.{name}"
        if name not in table:
            raise config.fail(key, f"unknown parameter of plant {plant!r}; use one of: {', '.join(table)}")
        if name in (*MAP, "controller", *errors) or name in searched:
            where = "searched" if name in searched else "set by controller, train, held_out or model_error"
            raise config.fail(key, f"{name} is {where}; remove it from [fixed]")
        _check_value(config, key, table[name], value)
    if config.model_error != [1.0] and not errors:
        raise config.fail("model_error", f"plant {plant!r} has no *{ERROR_SUFFIX} parameter; remove model_error")
    for i, value in enumerate(config.model_error):
        for name in errors:
            _check_value(config, f"model_error[{i}]", table[name], value)
    if len(set(config.model_error)) < len(config.model_error):
        raise config.fail("model_error", "holds a value twice; give each variant once")
    for part in ("train", "held_out"):
        seen = set()
        for point in getattr(config, part).values():
            for name, value in zip(MAP, point):
                _check_value(config, f"{part}.{'points' if getattr(config, part).points else name}", table[name], value)
            if point in seen:
                raise config.fail(part, f"holds the point {point} twice; give each point once")
            seen.add(point)
    if not config.held_out_points():
        raise config.fail("held_out", "every held-out point is a training point; give points the training leaves out")
