"""Whether an episode's initial state is possible (initial_state.problem): the paper's starts are, in
either lean; a lean the ankle cannot reach and a body part inside the floor are each named."""

import pytest

from slidebal import initial_state, runcase


@pytest.mark.parametrize("case", list(runcase.paper_cases()))
@pytest.mark.parametrize("upright", [False, True])
def test_the_paper_cases_start_possible(case, upright):
    dx, dy = runcase.paper_cases()[case]
    assert initial_state.problem(dx, dy, upright) is None


def test_an_upright_lean_into_the_floor_is_named_with_its_depth():
    """(0.3, 0.1) upright: the lean reaches the COM, but lowers the swing foot into the floor."""
    assert initial_state.problem(0.3, 0.1, True) == "swing_foot_geom starts 21 mm inside the floor"
    assert initial_state.problem(0.3, 0.1, False) is None


def test_an_unreachable_lean_is_named():
    found = initial_state.problem(0.5, 0.5, True)
    assert found.startswith("the lean puts the COM above (0.5, 0.467) m, not (0.5, 0.5), and ")

