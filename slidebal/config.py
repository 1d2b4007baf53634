"""Sweep configs: TOML files (or mappings) plus `--set key=value` overrides, validated.

Validation runs in two stages, both before anything is written:
1. structure (pydantic, strict types, unknown keys rejected, finite numbers only): `load`;
2. values against the simulator's parameter table (names, low/high bounds, choices): `check`.
pydantic is used for stage 1 because its declarative strict schema finds unknown keys, wrong types
and non-finite numbers with their exact location; its messages are rewritten here into
`FILE: KEY: problem; fix` lines. Every failure raises `InputError`.

A config (see docs/sweeps.md for the full reference):

    name = "quick"            # default: the file's stem
    plant = "biped"           # biped | fake
    backend = "auto"          # jax | cpu | auto
    batch_size = 64           # cells per simulator call
    out = "results/quick"     # default: results/<name>
    [settings]                # fields of slidebal.simulator.Settings
    duration = 2.0
    [grid]                    # one axis per varied parameter; the cells are their Cartesian product
    dx = {start = -0.1, stop = 0.1, num = 3}     # stop is inclusive
    dy = {start = -0.04, stop = 0.04, step = 0.04}
    controller = ["sliding", "static"]           # or an explicit list; a scalar fixes a parameter
    [[case]]                  # optional named cases, also crossed with the grid
    name = "lateral"
    dx = 0.0
    dy = 0.07
    [sample]                  # optional: `count` settings drawn at random (a Latin hypercube),
    count = 64                # each crossed with the grid and the cases
    seed = 0
    com_kp = {low = 15.0, high = 120.0, log = true}
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import re
import tomllib
import typing
from importlib.resources.abc import Traversable
from typing import Annotated, Any, Literal, Mapping, Union

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag
from scipy.stats import qmc

from slidebal import shipped
from slidebal.errors import InputError
from slidebal.plants import BACKENDS, PLANTS
from slidebal.simulator import SETTING_CHOICES, Parameter, Settings

_STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
_RELATIVE_TOLERANCE = 1e-9  # how close (stop - start) / step must be to a whole number
DECIMALS = 12  # numbers are rounded to this many decimals (0.1 * 3 -> 0.3, not 0.30000000000000004)


class Range(BaseModel):
    """Evenly spaced values from start to stop, both included: give exactly one of step or num."""

    model_config = _STRICT
    start: float
    stop: float
    step: float | None = Field(default=None, gt=0)
    num: int | None = Field(default=None, ge=1)

    @pydantic.model_validator(mode="after")
    def _one_spacing(self) -> Range:
        if (self.step is None) == (self.num is None):
            raise ValueError("give exactly one of step or num; e.g. {start = 0, stop = 0.1, num = 5}")
        if self.stop < self.start:
            raise ValueError(f"stop ({self.stop}) is below start ({self.start}); swap them")
        if self.num == 1 and self.stop != self.start:
            raise ValueError("num = 1 with stop != start is ambiguous; use num >= 2 or a list")
        if self.step is not None:
            steps = (self.stop - self.start) / self.step
            if abs(steps - round(steps)) > _RELATIVE_TOLERANCE * max(1.0, steps):
                fitting = self.start + math.floor(steps) * self.step
                raise ValueError(
                    f"stop - start ({self.stop - self.start:g}) is not a whole number of steps "
                    f"({self.step:g}); use stop = {fitting:g} or num instead of step"
                )
        return self

    def count(self) -> int:
        """How many values, counted without building them."""
        return self.num if self.num is not None else round((self.stop - self.start) / self.step) + 1

    def values(self) -> list[float]:
        return [float(v) for v in np.round(np.linspace(self.start, self.stop, self.count()), DECIMALS)]


def _folder_name(name: str) -> str:
    """A name that names a folder (of results/, or of a run's output): one path component."""
    if "/" in name or "\\" in name or name in (".", ".."):
        raise ValueError(f"{name!r} is not a folder name (it names the output folder, and would leave "
                         "results/); use letters, digits, '-' and '_', or give out for the folder")
    return name


FolderName = Annotated[str, Field(min_length=1), pydantic.AfterValidator(_folder_name)]


def _axis_kind(value: Any) -> str:
    return "range" if isinstance(value, (Mapping, Range)) else "list"


def _as_list(value: Any) -> Any:
    """A scalar fixes a parameter: it is the one-value list [scalar]."""
    return value if isinstance(value, (Mapping, list)) else [value]


# Item types of lists are checked against the parameter table (numbers or choice names) in `check`.
Axis = Annotated[
    Union[Annotated[Range, Tag("range")], Annotated[list[Any], Field(min_length=1), Tag("list")]],
    Discriminator(_axis_kind),
    pydantic.BeforeValidator(_as_list),
]
_AXIS_TAGS = ("range", "list")


class Case(BaseModel):
    """A named cell: parameter name -> value (checked against the parameter table in `check`)."""

    model_config = ConfigDict(strict=True, extra="allow", allow_inf_nan=False)
    name: FolderName
    __pydantic_extra__: dict[str, Any]

    def values(self) -> dict[str, Any]:
        return dict(self.__pydantic_extra__)


class Span(BaseModel):
    """A sampled parameter's interval [low, high); log: uniform in log(value) instead of value."""

    model_config = _STRICT
    low: float
    high: float
    log: bool = False

    @pydantic.model_validator(mode="after")
    def _ordered(self) -> Span:
        if not self.high > self.low:
            raise ValueError(f"high ({self.high:g}) must exceed low ({self.low:g}); swap them or widen the span")
        if self.log and self.low <= 0:
            raise ValueError(f"log = true needs low > 0 (got {self.low:g}); use a positive low or log = false")
        return self

    def values(self, u: np.ndarray) -> np.ndarray:
        """The span's points at fractions u in [0, 1)."""
        if self.log:
            return np.exp(np.log(self.low) + u * (np.log(self.high) - np.log(self.low)))
        return self.low + u * (self.high - self.low)


class Sample(BaseModel):
    """`count` settings of the parameters named (each name -> its Span), drawn together as a
    scrambled Latin hypercube (scipy.stats.qmc, seeded): every parameter's span is cut into `count`
    equal strata and each stratum is drawn once, so few draws still cover every span evenly."""

    model_config = ConfigDict(strict=True, extra="allow", allow_inf_nan=False)
    count: int = Field(ge=1)
    seed: int = Field(default=0, ge=0)
    __pydantic_extra__: dict[str, Span]

    @pydantic.model_validator(mode="after")
    def _some_parameter(self) -> Sample:
        if not self.__pydantic_extra__:
            raise ValueError("names no parameter to sample; add one, e.g. com_kp = {low = 15.0, high = 120.0}")
        return self

    def spans(self) -> dict[str, Span]:
        return dict(self.__pydantic_extra__)

    def draws(self) -> list[dict[str, float]]:
        """The `count` settings, each parameter name -> value (rounded to DECIMALS), in draw order."""
        spans = self.spans()
        u = qmc.LatinHypercube(d=len(spans), seed=self.seed).random(self.count)  # (count, d) in [0, 1)
        columns = {name: np.round(span.values(u[:, k]), DECIMALS) for k, (name, span) in enumerate(spans.items())}
        return [{name: float(v[i]) for name, v in columns.items()} for i in range(self.count)]


def _settings_fields() -> dict[str, Any]:
    """Settings' fields as a pydantic model's fields, with the constraints each needs."""
    constraints = {
        "duration": Field(gt=0),
        "sim_dt": Field(gt=0),
        "control_every": Field(ge=1),
        **{f.name: Field(gt=0) for f in dataclasses.fields(Settings) if f.name.endswith(("_tolerance", "_window"))},
        "trace_every": Field(ge=1),
    }
    hints = typing.get_type_hints(Settings)
    fields = {}
    for f in dataclasses.fields(Settings):
        kind = Literal[SETTING_CHOICES[f.name]] if f.name in SETTING_CHOICES else hints[f.name]
        fields[f.name] = (Annotated[kind, constraints.get(f.name, Field())], f.default)
    return fields


class _SettingsBase(BaseModel):
    model_config = _STRICT

    @pydantic.model_validator(mode="after")
    def _one_control_step(self) -> BaseModel:
        Settings(**self.model_dump()).check()
        return self


SettingsTable = pydantic.create_model("SettingsTable", __base__=_SettingsBase, **_settings_fields())


class Limits(BaseModel):
    """How large a sweep may be (slidebal.limits checks these from counts, before building anything)."""

    model_config = _STRICT
    cells: int = Field(default=1_000_000, ge=1)  # cells of the sweep (cell ids stay distinct far beyond)
    steps_per_cell: int = Field(default=1_000_000, ge=1)  # plant steps of one episode (2000 s at 2 ms)
    hours: float = Field(default=24.0, gt=0)  # [h] estimated time to run, where this machine has measured a rate


class Sourced(BaseModel):
    """A config that knows where its values came from (the file, and the keys overrides set), for
    error messages: `load` fills that in."""

    model_config = _STRICT
    _source: str = pydantic.PrivateAttr("<config>")
    _overridden: tuple[str, ...] = pydantic.PrivateAttr(())

    @property
    def source(self) -> str:
        return self._source

    @property
    def overridden(self) -> tuple[str, ...]:
        return self._overridden

    def fail(self, key: str, problem: str) -> InputError:
        return _fail(self._source, self._overridden, key, problem)


class SweepConfig(Sourced):
    """A whole sweep: what varies (grid, case) and what is fixed (everything else)."""

    name: FolderName = "sweep"
    plant: Literal[PLANTS] = "biped"
    backend: Literal[BACKENDS] = "auto"
    batch_size: int = Field(default=256, ge=1)
    out: str | None = Field(default=None, min_length=1)
    settings: SettingsTable = Field(default_factory=SettingsTable)
    grid: dict[str, Axis] = Field(default_factory=dict)
    case: list[Case] = Field(default_factory=list)
    sample: Sample | None = None
    limits: Limits = Field(default_factory=Limits)

    @property
    def out_dir(self) -> pathlib.Path:
        return pathlib.Path(self.out if self.out is not None else pathlib.Path("results") / self.name)

    def simulator_settings(self) -> Settings:
        return Settings(**self.settings.model_dump())

    def axes(self) -> dict[str, list]:
        """Varied parameter name -> its values, in config order."""
        return {name: axis.values() if isinstance(axis, Range) else list(axis) for name, axis in self.grid.items()}

    def sizes(self) -> dict[str, int]:
        """Varied parameter name -> its number of values, in config order, counted without building them."""
        return {name: axis.count() if isinstance(axis, Range) else len(axis) for name, axis in self.grid.items()}

    def cell_count(self) -> int:
        """Cells of the sweep: cases x sampled settings x the grid's product, counted without building them."""
        return max(1, len(self.case)) * (self.sample.count if self.sample else 1) * math.prod(self.sizes().values())


def _fail(source: str, overridden: tuple[str, ...], key: str, problem: str) -> InputError:
    """'SOURCE: KEY: problem; fix', SOURCE being '--set K' when an override set the key (or a part of it)."""
    for k in overridden:
        if key == k:
            return InputError(f"--set {key}: {problem}")
        if key.startswith((k + ".", k + "[")) or k.startswith(key + "."):
            source = f"--set {k}"
    return InputError(f"{source}: {key}: {problem}")


def parse_assignment(text: str) -> tuple[str, Any]:
    """'grid.dx.step=0.01' -> ('grid.dx.step', 0.01): the value is a TOML literal; a bare word is a string."""
    key, sep, literal = text.partition("=")
    key, literal = key.strip(), literal.strip()
    if not sep or not re.fullmatch(r"[A-Za-z_][\w\-]*(\.[A-Za-z_][\w\-]*)*", key):
        raise InputError(f"--set {text}: expected KEY=VALUE with a dotted KEY, e.g. --set settings.duration=2.0")
    try:
        return key, tomllib.loads(f"v = {literal}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][\w\-./]*", literal):
            return key, literal
        raise InputError(
            f"--set {text}: {literal!r} is not a TOML value; quote strings, e.g. --set {key}='\"{literal}\"'"
        ) from None


def _set_dotted(table: dict, key: str, value: Any) -> None:
    *parents, last = key.split(".")
    for i, part in enumerate(parents):
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            prefix = ".".join(parents[: i + 1])
            raise InputError(f"--set {key}: {prefix} is not a table; set {prefix} as a whole instead")
    table[last] = value


def load(config: str | pathlib.Path | Traversable | Mapping, overrides: Mapping[str, Any] = {},
         model: type[Sourced] = SweepConfig) -> Sourced:
    """Read and structurally validate a config (a TOML path, a shipped config's name such as "quick",
    or a mapping) with dotted-key overrides: a sweep's, or another `model`
    (slidebal.tune_config.TuneConfig)."""
    if isinstance(config, Mapping):
        source, raw = "<config>", _deep_copy(config)
    else:
        path = shipped.config_file(config)
        source = str(path)
        try:
            raw = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"{source}: no such file, nor the name of a shipped config ({', '.join(shipped.configs())}); "
                             "check the path, or give one of those names") from None
        except UnicodeDecodeError as e:
            raise InputError(f"{source}: not UTF-8 text (byte {e.object[e.start]:#04x} at offset {e.start}); "
                             "save it as UTF-8") from None
        except OSError as e:
            raise InputError(f"{source}: cannot read ({e.strerror}); check the path and its permissions") from None
        except tomllib.TOMLDecodeError as e:
            raise InputError(f"{source}: not valid TOML ({e}); fix the syntax there") from None
        raw.setdefault("name", pathlib.PurePath(path.name).stem)
    for key, value in overrides.items():
        _set_dotted(raw, key, value)
    try:
        config = model(**raw)
    except pydantic.ValidationError as e:
        first = e.errors()[0]
        key = _dotted([p for p in first["loc"] if p not in _AXIS_TAGS])
        raise _fail(source, tuple(overrides), key, _explain(first, key, model)) from None
    config._source, config._overridden = source, tuple(overrides)
    return config


def _deep_copy(table: Mapping) -> dict:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in table.items()}


def _dotted(loc: list) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".")


_TYPE_NAMES = {
    "float_type": "a number",
    "int_type": "an integer",
    "string_type": "a string (in quotes)",
    "dict_type": "a table, e.g. {start = 0, stop = 1, num = 5}",
    "model_type": "a table",
    "list_type": "a list",
}


def _explain(error: Mapping, key: str, model: type[BaseModel]) -> str:
    """A pydantic error as 'problem (got X); fix'."""
    kind, ctx, got = error["type"], error.get("ctx", {}), error.get("input")
    if kind == "extra_forbidden":
        return f"unknown key; remove it or use one of: {', '.join(_known_keys(key, model))}"
    if kind == "missing":
        return "required; add it"
    if kind == "model_type" and re.fullmatch(r"sample\.[^.]+", key):
        return (f"must be a table, a sampled parameter's span, as is every key of [sample] but count and seed "
                f"(got {got!r}); "
                f"write e.g. {key.split('.')[1]} = {{low = 0.1, high = 1.0}}, or correct the key's spelling")
    if kind in _TYPE_NAMES:
        return f"must be {_TYPE_NAMES[kind]} (got {got!r}); write {_TYPE_NAMES[kind]}"
    if kind == "finite_number":
        return f"must be a finite number (got {got!r}); write a finite number"
    if kind in ("greater_than", "greater_than_equal"):
        bound = ctx.get("gt", ctx.get("ge"))
        op = ">" if kind == "greater_than" else ">="
        noun = key.rsplit(".", 1)[-1]
        return f"must be {op} {bound} (got {got!r}); write a {noun} {op} {bound}"
    if kind == "literal_error":
        return f"must be one of {ctx['expected']} (got {got!r}); write one of them"
    if kind in ("too_short", "too_long") and ctx.get("min_length", 1) > 1 or kind == "too_long":
        count = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        return f"must hold {'at least' if kind == 'too_short' else 'at most'} {count} values (got {got!r}); write {count}"
    if kind in ("too_short", "string_too_short"):
        return "must not be empty; list at least one value" if kind == "too_short" else "must not be empty; write one"
    if kind == "value_error":
        return str(ctx.get("error", error["msg"]))
    return f"{error['msg']} (got {got!r})"


def _known_keys(key: str, model: type[BaseModel]) -> list[str]:
    """The keys the table holding `key` accepts: `model`'s own, one of its tables' (fields that are
    models, e.g. settings), a span's (in sample. or span.), else a range's (a grid axis)."""
    parent = key.rsplit(".", 1)[0] if "." in key else ""
    tables = {name: f.annotation for name, f in model.model_fields.items()
              if isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel)}
    table = {"": model, **tables}.get(parent, Span if parent.startswith(("sample.", "span.")) else Range)
    return list(table.model_fields)


def check(config: SweepConfig, parameters: tuple[Parameter, ...], plant: str) -> None:
    """Check every grid and case value against the simulator's parameter table."""
    table = {p.name: p for p in parameters}
    known = ", ".join(table)
    for name, axis in config.grid.items():
        if name not in table:
            raise config.fail(f"grid.{name}", f"unknown parameter of plant {plant!r}; use one of: {known}")
        if isinstance(axis, Range) and table[name].choices:
            raise config.fail(f"grid.{name}", f"is categorical; list its values, e.g. {list(table[name].choices)}")
        seen = set()
        for value in config.axes()[name]:
            _check_value(config, f"grid.{name}", table[name], value)
            if value in seen:
                raise config.fail(f"grid.{name}", f"holds {value!r} twice, which would make two cells alike; give each value once")
            seen.add(value)
    names = [case.name for case in config.case]
    for i, case in enumerate(config.case):
        if case.name in names[:i]:
            raise config.fail(f"case[{i}].name", f"{case.name!r} names two cases; rename one")
        for name, value in case.values().items():
            key = f"case[{i}].{name}"
            if name not in table:
                raise config.fail(key, f"unknown parameter of plant {plant!r}; use one of: {known}")
            if name in config.grid:
                raise config.fail(key, f"{name} is also in [grid]; set it in one place")
            _check_value(config, key, table[name], value)
    for name, span in (config.sample.spans() if config.sample else {}).items():
        key = f"sample.{name}"
        if name not in table:
            raise config.fail(key, f"unknown parameter of plant {plant!r}; use one of: {known}")
        if table[name].choices:
            raise config.fail(key, f"is categorical; list its values in [grid] instead, e.g. {list(table[name].choices)}")
        if name in config.grid or any(name in case.values() for case in config.case):
            raise config.fail(key, f"{name} is also in [grid] or a case; set it in one place")
        for end in ("low", "high"):
            _check_value(config, f"{key}.{end}", table[name], getattr(span, end))


def _check_value(config: SweepConfig, key: str, p: Parameter, value: Any) -> None:
    if p.choices:
        if value not in p.choices:
            raise config.fail(key, f"{value!r} is not a {p.name}; write one of {list(p.choices)}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise config.fail(key, f"{p.name} must be a number [{p.unit}] (got {value!r}); write a number")
    if not math.isfinite(value):
        raise config.fail(key, f"{p.name} must be a finite number (got {value!r}); write a finite number")
    if not p.low <= value <= p.high:
        raise config.fail(
            key, f"{p.name} = {value:g} is outside [{p.low:g}, {p.high:g}] [{p.unit}]; use a value within"
        )
