import importlib.util
import pathlib
import tomllib

import pytest

from slidebal import config, fake, plants
from slidebal.errors import InputError

SWEEPS = pathlib.Path(__file__).resolve().parent.parent / "sweeps"
# The shipped sweep configs: sweeps/ but its `slidebal tune` configs (a [train] table; tests/test_tune.py checks them)
SHIPPED = [p for p in sorted(SWEEPS.glob("*.toml")) if "train" not in tomllib.loads(p.read_text())]

# (config text, substrings the error must contain: the key, the problem, the fix)
BAD = [
    ("bogus = 1", ["bogus: unknown key", "remove it", "batch_size"]),
    ("[settings]\ndurations = 1.0", ["settings.durations: unknown key", "duration, sim_dt"]),
    ("batch_size = '64'", ["batch_size: must be an integer (got '64')", "write an integer"]),
    ("[settings]\nduration = inf", ["settings.duration: must be a finite number", "got inf"]),
    ("[settings]\nduration = 0.0", ["settings.duration: must be > 0", "write a duration > 0"]),
    ("backend = 'gpu'", ["backend: must be one of 'jax', 'cpu' or 'auto'", "(got 'gpu')"]),
    ("[settings]\nqp_solver = 'triton'", ["settings.qp_solver: must be one of 'fixed' or 'pallas'", "(got 'triton')"]),
    ("[settings]\ncpu_qp_solver = 'osqp'", ["settings.cpu_qp_solver: must be one of 'clarabel' or 'daqp'", "(got 'osqp')"]),
    ("[grid]\ndx = {start = 0.0, stop = 0.1, step = -0.01}", ["grid.dx.step: must be > 0", "(got -0.01)"]),
    ("[grid]\ndx = {start = 0.1, stop = 0.0, num = 3}", ["grid.dx: stop (0.0) is below start (0.1); swap them"]),
    ("[grid]\ndx = {start = 0.0, stop = 0.1, num = 0}", ["grid.dx.num: must be >= 1"]),
    ("[grid]\ndx = []", ["grid.dx: must not be empty", "list at least one value"]),
    ("[grid]\ndx = {start = 0.0, stop = 0.1}", ["grid.dx: give exactly one of step or num"]),
    ("[grid]\ndx = {start = 0.0, stop = 0.1, step = 0.03}", ["not a whole number of steps", "use stop = 0.09"]),
    ("[grid]\ndx = {start = 0.0, stop = nan, num = 2}", ["grid.dx.stop: must be a finite number"]),
    ("[grid]\ndx = {start = 0.0, stop = 0.1, num = 2, by = 1}", ["grid.dx.by: unknown key", "start, stop, step, num"]),
    ("[[case]]\ndx = 0.1", ["case[0].name: required; add it"]),
    ("grid = 3", ["grid: must be a table"]),
    ("name = ", ["not valid TOML", "fix the syntax"]),
    ("[sample]\ndx = {low = 0.0, high = 0.1}", ["sample.count: required; add it"]),
    ("[sample]\ncount = 0\ndx = {low = 0.0, high = 0.1}", ["sample.count: must be >= 1"]),
    ("[sample]\ncount = 8", ["sample: names no parameter to sample", "add one"]),
    ("[sample]\ncount = 8\ndx = {low = 0.1, high = 0.0}", ["sample.dx: high (0) must exceed low (0.1)"]),
    ("[sample]\ncount = 8\ndx = {low = 0.0, high = 0.1, log = true}", ["sample.dx: log = true needs low > 0"]),
    ("[sample]\ncount = 8\ndx = {low = 0.0, high = 0.1, lg = true}", ["sample.dx.lg: unknown key", "low, high, log"]),
    ("[sample]\ncount = 8\ndx = [0.0, 0.1]", ["sample.dx: must be a table"]),
]


@pytest.mark.parametrize("text, expected", BAD, ids=[b[0] for b in BAD])
def test_structure_errors_name_file_key_and_fix(write_config, text, expected):
    path = write_config(text)
    with pytest.raises(InputError) as error:
        config.load(path)
    message = str(error.value)
    assert message.startswith(f"{path}: ")
    for part in expected:
        assert part in message


# (config text, substrings) for values checked against the fake plant's parameter table
BAD_VALUES = [
    ("[grid]\nfoo = [1.0]", ["grid.foo: unknown parameter of plant 'fake'", "use one of: dx, dy"]),
    ("[grid]\ndx = [0.9]", ["grid.dx: dx = 0.9 is outside [-0.5, 0.5] [m]"]),
    ("[grid]\ndx = ['a']", ["grid.dx: dx must be a number [m] (got 'a')"]),
    ("[grid]\ndx = [true]", ["grid.dx: dx must be a number"]),
    ("[grid]\ncontroller = ['slide']", ["grid.controller: 'slide' is not a controller", "['sliding', 'static']"]),
    ("[grid]\ncontroller = {start = 0, stop = 1, num = 2}", ["grid.controller: is categorical"]),
    ("[grid]\ndx = [0.1]\n[[case]]\nname = 'a'\ndx = 0.2", ["case[0].dx: dx is also in [grid]"]),
    ("[[case]]\nname = 'a'\ndx = 0.1\n[[case]]\nname = 'a'\ndx = 0.2", ["case[1].name: 'a' names two cases"]),
    ("[[case]]\nname = 'a'\ndy = inf", ["case[0].dy: dy must be a finite number"]),
    ("[sample]\ncount = 4\nfoo = {low = 0.0, high = 1.0}", ["sample.foo: unknown parameter of plant 'fake'"]),
    ("[sample]\ncount = 4\ncontroller = {low = 0.0, high = 1.0}", ["sample.controller: is categorical"]),
    ("[sample]\ncount = 4\ndx = {low = 0.0, high = 0.9}", ["sample.dx.high: dx = 0.9 is outside [-0.5, 0.5]"]),
    ("[grid]\ndx = [0.1]\n[sample]\ncount = 4\ndx = {low = 0.0, high = 0.2}", ["sample.dx: dx is also in [grid] or a case"]),
]


@pytest.mark.parametrize("text, expected", BAD_VALUES, ids=[b[0] for b in BAD_VALUES])
def test_value_errors_name_file_key_and_fix(write_config, text, expected):
    path = write_config(text)
    cfg = config.load(path)
    with pytest.raises(InputError) as error:
        config.check(cfg, fake.PARAMETERS, "fake")
    assert str(error.value).startswith(f"{path}: ")
    for part in expected:
        assert part in str(error.value)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(InputError, match="no_such.toml: no such file"):
        config.load(tmp_path / "no_such.toml")


def test_ranges_include_stop_and_land_on_round_values():
    cfg = config.load({"grid": {"dx": {"start": 0.0, "stop": 0.3, "step": 0.1}, "dy": {"start": -1, "stop": 1, "num": 3}}})
    assert cfg.axes() == {"dx": [0.0, 0.1, 0.2, 0.3], "dy": [-1.0, 0.0, 1.0]}


def test_a_scalar_fixes_a_parameter():
    assert config.load({"grid": {"dx": 0.1, "controller": "static"}}).axes() == {"dx": [0.1], "controller": ["static"]}


def test_defaults_name_and_out_folder(write_config):
    cfg = config.load(write_config("", name="mysweep.toml"))
    assert (cfg.name, cfg.plant, cfg.backend, cfg.out_dir) == ("mysweep", "biped", "auto", pathlib.Path("results/mysweep"))
    assert cfg.simulator_settings() == config.Settings()


@pytest.mark.parametrize(
    "text, expected",
    [
        ("plant=fake", ("plant", "fake")),
        ("settings.duration=2", ("settings.duration", 2)),
        ("grid.dx=[0.0, 0.1]", ("grid.dx", [0.0, 0.1])),
        ("grid.dx={start=0, stop=1, num=3}", ("grid.dx", {"start": 0, "stop": 1, "num": 3})),
        ('out="results/a b"', ("out", "results/a b")),
        ("out=results/x", ("out", "results/x")),
    ],
)
def test_assignments_are_toml_literals(text, expected):
    assert config.parse_assignment(text) == expected


@pytest.mark.parametrize("text", ["duration", "=3", "a..b=1", "grid.dx=[0,"])
def test_bad_assignments_say_how(text):
    with pytest.raises(InputError) as error:
        config.parse_assignment(text)
    assert str(error.value).startswith(f"--set {text}: ")


def test_overrides_are_validated_and_blamed_on_set(write_config):
    path = write_config("[grid]\ndx = {start = 0.0, stop = 0.2, step = 0.1}")
    assert config.load(path, {"grid.dx.step": 0.05}).axes()["dx"] == [0.0, 0.05, 0.1, 0.15, 0.2]
    with pytest.raises(InputError) as error:
        config.load(path, {"grid.dx.step": -1.0})
    assert str(error.value).startswith("--set grid.dx.step: must be > 0")
    with pytest.raises(InputError, match="^--set grid.dx: grid.dx.step: must be > 0"):
        config.load(path, {"grid.dx": {"start": 0.0, "stop": 0.1, "step": -1.0}})
    with pytest.raises(InputError, match="^--set grid.dx: dx = 0.9 is outside"):
        config.check(config.load(path, {"grid.dx": [0.9]}), fake.PARAMETERS, "fake")
    with pytest.raises(InputError, match="grid.dx.step.x: grid.dx.step is not a table"):
        config.load(path, {"grid.dx.step.x": 1})


def _fake_plant_sweeps():
    """Shipped sweeps that vary only what the fake plant has (the others name biped-only parameters)."""
    names = {p.name for p in fake.PARAMETERS}
    def keys(path):
        doc = tomllib.loads(path.read_text())
        sampled = set(doc.get("sample", {})) - {"count", "seed"}
        return set(doc.get("grid", {})) | sampled | {k for case in doc.get("case", []) for k in case if k != "name"}
    return [p for p in SHIPPED if keys(p) <= names]


@pytest.mark.parametrize("path", _fake_plant_sweeps(), ids=lambda p: p.name)
def test_shipped_sweeps_are_valid_for_the_fake_plant(path):
    cfg = config.load(path, {"plant": "fake"})
    config.check(cfg, fake.PARAMETERS, "fake")


@pytest.mark.skipif(importlib.util.find_spec("slidebal.sim.simulator") is None, reason="slidebal.sim.simulator is not written yet")
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_sweeps_are_valid_for_the_biped(path):
    cfg = config.load(path)
    config.check(cfg, plants.get_simulator("biped", "cpu").parameters, "biped")
