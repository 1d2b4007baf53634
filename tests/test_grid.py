import numpy as np
import pytest

from slidebal import config, fake, grid
from slidebal.errors import InputError

AXES = {"dx": [-0.1, 0.0, 0.2], "dy": {"start": -0.05, "stop": 0.05, "num": 3}, "controller": ["sliding", "static"]}


def cells_of(table: dict, cases: list | None = None):
    return grid.expand(config.load({"grid": table, "case": cases or []}), fake.PARAMETERS)


def test_expansion_is_the_cartesian_product_with_defaults_filled():
    cells = cells_of(AXES)
    assert len(cells) == 3 * 3 * 2
    assert list(cells.columns) == ["cell_id"] + [p.name for p in fake.PARAMETERS]
    assert set(cells["controller"]) == {"sliding", "static"}
    assert (cells["mass_error"] == 1.0).all() and cells["cell_id"].is_unique


def test_cases_cross_the_grid_and_are_named():
    cases = [{"name": "lateral", "dx": 0.0, "dy": 0.07}, {"name": "forward", "dx": 0.25, "dy": 0.0}]
    cells = cells_of({"controller": ["sliding", "static"]}, cases)
    assert list(cells["case"]) == ["lateral", "lateral", "forward", "forward"]
    assert list(cells["dx"]) == [0.0, 0.0, 0.25, 0.25]



def test_a_following_parameter_takes_its_leaders_value_where_that_is_set_and_it_is_not():
    from slidebal.simulator import Parameter
    follower = Parameter("static_com_kd_ratio_y", 0.4, "s", "follows the ratio", 0.0, 10.0, follows="static_com_kd_ratio")
    parameters = fake.PARAMETERS + (follower,)
    expand = lambda table: grid.expand(config.load(table), parameters)  # noqa: E731
    led = expand({"grid": {"static_com_kd_ratio": [0.1, 0.5]}})
    assert list(led["static_com_kd_ratio_y"]) == [0.1, 0.5]  # from a grid axis
    cased = expand({"case": [{"name": "a", "static_com_kd_ratio": 0.7}], "grid": {"dx": [0.0]}})
    assert list(cased["static_com_kd_ratio_y"]) == [0.7]  # from a case
    drawn = expand({"sample": {"count": 4, "static_com_kd_ratio": {"low": 0.1, "high": 0.9}}})
    assert (drawn["static_com_kd_ratio_y"] == drawn["static_com_kd_ratio"]).all()  # from a draw
    both = expand({"grid": {"static_com_kd_ratio": [0.1, 0.5], "static_com_kd_ratio_y": [2.0]}})
    assert list(both["static_com_kd_ratio_y"]) == [2.0, 2.0] and list(both["static_com_kd_ratio"]) == [0.1, 0.5]
    assert (expand({"grid": {"dx": [0.0]}})["static_com_kd_ratio_y"] == 0.4).all()  # neither set: its own default

SAMPLE = {"count": 16, "seed": 5, "mass_error": {"low": 0.5, "high": 2.0, "log": True}, "dy": {"low": -0.1, "high": 0.1}}


def sampled(sample: dict, cases: list | None = None):
    table = {"grid": {"controller": ["sliding", "static"]}, "case": cases or [], "sample": sample}
    return grid.expand(config.load(table), fake.PARAMETERS)


def test_samples_cross_the_grid_and_the_cases():
    cells = sampled(SAMPLE, [{"name": "a", "dx": 0.0}, {"name": "b", "dx": 0.2}])
    assert len(cells) == 2 * 16 * 2 and cells["cell_id"].is_unique
    assert list(cells.columns[:3]) == ["cell_id", "case", "sample"]
    for _, one in cells.groupby(["case", "sample"]):  # a setting's cells share its drawn values
        assert list(one["controller"]) == ["sliding", "static"] and one["mass_error"].nunique() == 1
    a, b = (cells[cells["case"] == name].set_index(["sample", "controller"]) for name in "ab")
    assert (a["mass_error"] == b["mass_error"]).all()  # the same draws in every case


def test_samples_stratify_each_span_on_its_scale():
    values = sampled(SAMPLE).groupby("sample")[["mass_error", "dy"]].first()
    # a Latin hypercube: each of the count equal strata of a span (in log for log spans) holds one draw
    for column, u in (("dy", (values["dy"] + 0.1) / 0.2), ("mass_error", np.log(values["mass_error"] / 0.5) / np.log(4))):
        assert sorted(np.floor(u * 16).astype(int)) == list(range(16)), column


def test_samples_are_fixed_by_the_seed():
    first, again = sampled(SAMPLE), sampled(dict(SAMPLE))
    assert list(first["cell_id"]) == list(again["cell_id"])
    assert not set(first["cell_id"]) & set(sampled(SAMPLE | {"seed": 6})["cell_id"])


def test_ids_do_not_depend_on_grid_order():
    reordered = {"controller": ["static", "sliding"], "dy": [0.05, 0.0, -0.05], "dx": [0.2, -0.1, 0.0]}
    by_id = lambda cells: cells.set_index("cell_id").sort_index()[["dx", "dy", "controller"]]
    assert by_id(cells_of(AXES)).equals(by_id(cells_of(reordered)))


def test_ids_are_canonical():
    assert grid.cell_id({"dx": 0.1 + 0.2, "c": "a"}) == grid.cell_id({"c": "a", "dx": 0.3})
    assert grid.cell_id({"dx": -0.0}) == grid.cell_id({"dx": 0}) != grid.cell_id({"dx": 1e-9})


def test_ids_are_pinned_across_processes_and_machines(run_python):
    # A change here re-runs every stored cell of every results folder: only change it on purpose.
    values = {"dx": 0.1, "dy": -0.05, "controller": "static"}
    assert grid.cell_id(values) == "19ff95492e62"
    other = run_python(f"from slidebal import grid; print(grid.cell_id({values!r}))", env={"PYTHONHASHSEED": "7"})
    assert other.stdout.strip() == "19ff95492e62", other.stderr


def test_coinciding_cells_are_an_input_error():
    with pytest.raises(InputError, match="grid: 2 cells share their parameter values"):
        cells_of({"dx": [0.1, 0.1]})


def test_batches_are_fixed_size_and_padded_with_a_real_cell():
    cells = cells_of(AXES)  # 18 cells, the controller alternating
    batches = list(grid.batches(cells, fake.PARAMETERS, 8))
    assert [len(b.cells) for b in batches] == [8, 8, 2]
    assert all(len(v) == 8 for b in batches for v in b.arrays.values())
    last = batches[-1]
    real = grid.to_arrays(last.cells, fake.PARAMETERS)
    for name, values in last.arrays.items():
        np.testing.assert_array_equal(values, np.concatenate([real[name], np.repeat(real[name][-1:], 6)]))
    assert last.arrays["controller"].dtype == np.int32
    assert sorted(np.concatenate([b.cells["cell_id"] for b in batches])) == sorted(cells["cell_id"])


def test_batches_group_the_cells_of_one_controller():
    """9 sliding and 9 static cells in batches of 9: one controller a batch, each in grid order."""
    cells = cells_of(AXES)
    batches = list(grid.batches(cells, fake.PARAMETERS, 9))
    assert [set(b.cells["controller"]) for b in batches] == [{"sliding"}, {"static"}]
    for b in batches:
        assert list(b.cells["cell_id"]) == [i for i in cells["cell_id"] if i in set(b.cells["cell_id"])]
