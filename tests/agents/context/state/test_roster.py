"""The roster: k-nearest over the active rows, and which tracked things are terminals."""

from __future__ import annotations

import pytest

from roomsense.agents.context.errors import QueryError
from roomsense.agents.context.state import ContextState
from roomsense.protocol.location.algorithms import ALGORITHMS
from roomsense.protocol.messages import Pose

from .conftest import Poser


def test_k_nearest_to_a_point_and_to_an_object() -> None:
    state = ContextState()
    for i in range(10):
        state.update_pose(Poser(f"o{i}")(i * 10.0, 0.0))
    assert [o for o, _ in state.nearest(31.0, 0.0, 3)] == ["o3", "o4", "o2"]
    assert [o for o, _ in state.nearest_to("o0", 2)] == ["o1", "o2"]
    assert len(state.nearest(0.0, 0.0, 50)) == 10
    with pytest.raises(QueryError, match="k must be"):
        state.nearest(0.0, 0.0, 0)
    with pytest.raises(QueryError, match="unknown object 'zz'"):
        state.nearest_to("zz", 1)


def test_nearest_to_an_object_without_a_pose_is_refused() -> None:
    state = ContextState()
    state.set_token("a", True)
    with pytest.raises(QueryError, match="object 'a' has no pose yet"):
        state.nearest_to("a", 1)


def terminal_pose(object_id: str, estimator: str) -> Pose:
    return Pose(
        object=object_id,
        seq=1,
        time=1.0,
        x=1.0,
        y=2.0,
        heading=None,
        sigma_xy=30.0,
        sigma_heading=None,
        readers=(),
        estimator=estimator,
    )


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_terminals_are_recognised_by_the_location_servers_algorithms(algorithm: str) -> None:
    state = ContextState()
    state.update_pose(terminal_pose("t1", algorithm))
    state.update_pose(terminal_pose("o1", "rigid"))
    assert [v["id"] for v in state.views(kind="terminal")] == ["t1"]
    assert [v["id"] for v in state.views(kind="object")] == ["o1"]
    assert "location" in state.changed


def test_terminals_listed_by_the_deployment_are_terminals_whatever_made_their_pose() -> None:
    state = ContextState(terminals=["phone"])
    state.update_pose(terminal_pose("phone", "kqml"))
    assert state.tracked("phone").kind == "terminal"
