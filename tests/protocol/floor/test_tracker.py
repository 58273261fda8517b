"""The occupancy state machine: hysteresis, moves, duplicates, and error frames that never become players."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.floor.frame import ErrorCode, TileReading
from roomsense.protocol.floor.tracker import OccupancyTracker, Transition

AMIRA, OMAR = "0A00B1C2D3", "0A00B1C2D4"
PLAYERS = {AMIRA: "amira", OMAR: "omar"}


def cycle(tiles: int, **on: str | ErrorCode) -> list[TileReading]:
    """Readings of tiles 1..N; ``t3=TAG`` puts a tag on tile 3, ``t3=ErrorCode.NO_ACK`` an error."""
    readings = []
    for tile in range(1, tiles + 1):
        value = on.get(f"t{tile}")
        if isinstance(value, ErrorCode):
            readings.append(TileReading(tile, error=value))
        else:
            readings.append(TileReading(tile, tag=value))
    return readings


def tracker(leave_after: int = 3) -> OccupancyTracker:
    return OccupancyTracker(PLAYERS.get, leave_after=leave_after, decode_time_s=0.1)


def test_a_step_is_one_left_then_one_entered() -> None:
    t = tracker()
    assert t.update(cycle(4, t1=AMIRA), now=0.0) == [Transition("entered", "amira", 1, AMIRA)]
    assert t.update(cycle(4, t1=AMIRA), now=0.1) == []
    assert t.update(cycle(4, t2=AMIRA), now=0.2) == [
        Transition("left", "amira", 1, AMIRA),
        Transition("entered", "amira", 2, AMIRA),
    ]
    assert t.occupancy() == [(2, "amira", AMIRA)]


def test_leaving_the_floor_waits_for_the_hysteresis() -> None:
    t = tracker(leave_after=3)
    t.update(cycle(4, t3=AMIRA), now=0.0)
    assert t.update(cycle(4), now=0.1) == []
    assert t.update(cycle(4), now=0.2) == []
    assert t.update(cycle(4), now=0.3) == [Transition("left", "amira", 3, AMIRA)]
    assert t.occupancy() == []


def test_a_jump_shorter_than_the_hysteresis_is_no_event() -> None:
    t = tracker(leave_after=3)
    t.update(cycle(4, t3=AMIRA), now=0.0)
    t.update(cycle(4), now=0.1)
    t.update(cycle(4), now=0.2)
    assert t.update(cycle(4, t3=AMIRA), now=0.3) == []
    assert t.update(cycle(4), now=0.4) == []  # the missing count started over


def test_error_frames_neither_confirm_nor_remove_nor_create_players() -> None:
    t = tracker(leave_after=2)
    t.update(cycle(4, t1=AMIRA), now=0.0)
    for k in range(1, 10):
        assert t.update(cycle(4, t1=ErrorCode.NO_ACK, t2=ErrorCode.GARBLED), now=0.1 * k) == []
    assert t.occupancy() == [(1, "amira", AMIRA)]
    assert t.stats.errors == 18


def test_duplicates_within_the_decode_time_do_not_advance_the_hysteresis() -> None:
    t = tracker(leave_after=2)
    t.update(cycle(2, t1=AMIRA), now=0.0)
    assert t.update(cycle(2), now=0.1) == []
    # Scanned faster than the reader decodes: the same empty reading again, not a fresh observation.
    assert t.update(cycle(2), now=0.13) == []
    assert t.update(cycle(2), now=0.16) == []
    assert t.stats.duplicates == 4
    assert t.update(cycle(2), now=0.2) == [Transition("left", "amira", 1, AMIRA)]


def test_two_players_and_unknown_tags() -> None:
    t = OccupancyTracker(lambda tag: PLAYERS.get(tag), leave_after=1, decode_time_s=0.0)
    events = t.update(cycle(4, t1=AMIRA, t4=OMAR, t2="FFFFFFFFFF"), now=0.0)
    assert [e.player for e in events] == ["amira", "omar"]
    assert t.stats.unknown == {"FFFFFFFFFF"}


def test_a_tag_on_two_tiles_stays_where_it_was() -> None:
    t = tracker()
    t.update(cycle(4, t2=AMIRA), now=0.0)
    assert t.update(cycle(4, t2=AMIRA, t3=AMIRA), now=0.1) == []
    assert t.tile_of(AMIRA) == 2
    assert t.stats.conflicts == 1


def _walk(path: list[int], errors: list[bool], leave_after: int) -> tuple[list[Transition], OccupancyTracker]:
    """The child stands on each tile of ``path`` for 5 cycles; ``errors`` marks the cycles whose reading erred."""
    t = tracker(leave_after=leave_after)
    events: list[Transition] = []
    k = 0
    for tile in path:
        for _ in range(5):
            error = errors[k % len(errors)]
            events += t.update(cycle(6, **{f"t{tile}": ErrorCode.NO_ACK if error else AMIRA}), now=0.1 * k)
            k += 1
    for _ in range(leave_after + 1):  # an error-free tail, so the last tile is read
        events += t.update(cycle(6, **{f"t{path[-1]}": AMIRA}), now=0.1 * k)
        k += 1
    return events, t


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 6), min_size=2, max_size=12), st.integers(1, 4))
def test_without_errors_each_step_is_exactly_one_left_and_one_entered(path: list[int], leave_after: int) -> None:
    events, t = _walk(path, [False], leave_after)
    steps = [tile for i, tile in enumerate(path) if i == 0 or tile != path[i - 1]]
    assert [e.tile for e in events if e.kind == "entered"] == steps
    assert [e.tile for e in events if e.kind == "left"] == steps[:-1]
    assert [e.kind for e in events] == ["entered"] + ["left", "entered"] * (len(steps) - 1)
    assert t.occupancy() == [(path[-1], "amira", AMIRA)]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(1, 6), min_size=2, max_size=12),
    st.lists(st.booleans(), min_size=60, max_size=60),
    st.integers(1, 4),
)
def test_with_any_error_pattern_events_stay_paired_and_errors_never_become_players(
    path: list[int], errors: list[bool], leave_after: int
) -> None:
    events, t = _walk(path, errors, leave_after)
    assert all(e.player == "amira" and e.tag == AMIRA for e in events)
    kinds = [e.kind for e in events]
    assert kinds == ["entered", "left"] * (len(kinds) // 2) + ["entered"] * (len(kinds) % 2)
    for entered, left in zip(events[::2], events[1::2], strict=False):
        assert left.tile == entered.tile
    assert events[-1].kind == "entered" and events[-1].tile == path[-1]
    assert t.occupancy() == [(path[-1], "amira", AMIRA)]
