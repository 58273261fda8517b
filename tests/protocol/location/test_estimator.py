"""The tag repository and TagList -> LocationEstimate, including bad input."""

from __future__ import annotations

import re

import pytest

from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.errors import ConfigError
from roomsense.protocol.location.config import TagGridConfig
from roomsense.protocol.location.errors import NoTagsError, RepositoryError
from roomsense.protocol.location.estimator import LocationEstimator
from roomsense.protocol.location.pathloss import PathLossModel
from roomsense.protocol.location.repository import TagRepository, grid_positions, parse_tag_csv
from roomsense.protocol.location.validate import validate_location
from roomsense.protocol.messages import DetectedTag, TagList

GRID = TagGridConfig(id="g", length=300.0, width=200.0, spacing=100.0, origin=(10.0, 20.0), prefix="t")


def taglist(*tags: tuple[str, float | None], terminal: str = "phone") -> TagList:
    return TagList(terminal=terminal, seq=7, time=12.5, tags=tuple(DetectedTag(tag=t, rss=r) for t, r in tags))


def test_grid_ids_are_row_column_from_the_origin() -> None:
    positions = grid_positions(GRID)
    assert len(positions) == 4 * 3
    assert positions["t1-1"] == (10.0, 20.0)
    assert positions["t1-4"] == (310.0, 20.0)
    assert positions["t3-2"] == (110.0, 220.0)


def test_csv_repository_and_its_errors_name_the_line() -> None:
    text = "tag,x,y\n# a comment\nA,0,0\nB,100,0\n"
    assert parse_tag_csv(text) == {"A": (0.0, 0.0), "B": (100.0, 0.0)}
    with pytest.raises(RepositoryError, match=r"tags\.csv: line 2: x and y must be numbers"):
        parse_tag_csv("A,0,0\nB,one,0\n", source="tags.csv")
    with pytest.raises(RepositoryError, match="line 2: duplicate tag 'A'"):
        parse_tag_csv("A,0,0\nA,1,1\n")
    with pytest.raises(RepositoryError, match="line 1: expected tag,x,y, got 2 fields"):
        parse_tag_csv("A,0\n")


def test_merging_grids_rejects_a_tag_in_two_grids() -> None:
    other = TagGridConfig(id="h", length=100.0, width=100.0, spacing=100.0, prefix="t")
    with pytest.raises(RepositoryError, match="already in grid 'g'"):
        TagRepository.from_grids([(GRID, None), (other, None)])


def estimator() -> LocationEstimator:
    return LocationEstimator(TagRepository.from_grids([(GRID, None)]), PathLossModel())


def test_estimate_carries_the_taglist_identity_and_the_tags_used() -> None:
    est = estimator().estimate(taglist(("t1-1", -40.0), ("t1-2", -40.0), ("t2-1", -40.0), ("t2-2", -40.0)), "sa")
    assert (est.terminal, est.seq, est.time, est.algorithm) == ("phone", 7, 12.5, "sa")
    assert (est.x, est.y) == pytest.approx((60.0, 70.0))
    assert set(est.tags_used) == {"t1-1", "t1-2", "t2-1", "t2-2"}
    assert est.quality == ()
    assert est.error_estimate == pytest.approx(70.710678 / 2)  # rms offset 70.7 cm over sqrt(4)


def test_multilateration_ranges_come_from_the_path_loss_model_in_cm() -> None:
    model = PathLossModel()
    truth = (130.0, 95.0)
    tags = ["t1-1", "t1-2", "t2-1", "t2-2", "t1-3"]
    positions = TagRepository.from_grids([(GRID, None)]).positions
    readings = [
        (t, float(model.rss(((positions[t][0] - truth[0]) ** 2 + (positions[t][1] - truth[1]) ** 2) ** 0.5 / 100)))
        for t in tags
    ]
    for algorithm in ("ml", "nls"):
        est = estimator().estimate(taglist(*readings), algorithm)
        assert (est.x, est.y) == pytest.approx(truth, abs=1e-6)
        assert est.error_estimate == pytest.approx(0.0, abs=1e-6)


def test_unknown_and_duplicate_tags_are_flagged_not_fatal() -> None:
    est = estimator().estimate(taglist(("t1-1", -40.0), ("zz", -30.0), ("t1-1", -50.0), ("t1-2", -40.0)), "wa")
    assert est.quality == ("unknown-tags:1", "duplicate-tags:1")
    assert est.tags_used == ("t1-1", "t1-2")


def test_missing_rss_falls_back_and_says_so() -> None:
    est = estimator().estimate(taglist(("t1-1", None), ("t1-2", None)), "ml")
    assert "fallback:sa" in est.quality
    assert (est.x, est.y) == pytest.approx((60.0, 20.0))
    two = estimator().estimate(taglist(("t1-1", -40.0), ("t1-2", -60.0)), "ml")
    assert "fallback:wa" in two.quality


def test_a_taglist_without_known_tags_is_a_clear_error() -> None:
    with pytest.raises(NoTagsError, match="terminal 'phone' seq 7: none of its 2 tags"):
        estimator().estimate(taglist(("x", -40.0), ("y", -41.0)), "wa")
    with pytest.raises(NoTagsError):
        estimator().estimate(taglist(), "sa")


def test_implausible_rss_is_dropped_and_flagged() -> None:
    est = estimator().estimate(
        taglist(("t1-1", -1e300), ("t1-2", 1e9), ("t2-1", float("nan")), ("t2-2", float("inf"))), "ml"
    )
    assert est.quality == ("bad-rss:4", "fallback:sa")
    assert (est.x, est.y) == pytest.approx((60.0, 70.0))
    mixed = estimator().estimate(taglist(("t1-1", -40.0), ("t1-2", -1e300)), "wa")
    assert mixed.quality == ("bad-rss:1", "no-rss:1")
    assert (mixed.x, mixed.y) == pytest.approx((10.0, 20.0))


@pytest.mark.parametrize(
    ("terminal", "path", "message"),
    [
        ('{ id = "estimate" }', "$.terminals[0].id", "reserved"),
        ('{ id = "a b" }', "$.terminals[0].id", "not a valid key chunk"),
        ('{ id = "t", grid = "roof" }', "$.terminals[0].grid", "no tag grid 'roof' (known: floor)"),
        ('{ id = "t", sim = { scan_hz = 0.0 } }', "$.terminals[0].sim", "scan_hz must be > 0"),
    ],
)
def test_bad_terminals_are_config_errors_with_their_path(terminal: str, path: str, message: str) -> None:
    text = f"""
site = "lab"
room = "r"
tag_grids = [{{ id = "floor", length = 100.0, width = 100.0, spacing = 50.0 }}]
terminals = [{terminal}]
"""
    deployment = parse_deployment(text, source="d.toml")
    with pytest.raises(ConfigError, match=re.escape(message)) as info:
        validate_location(deployment.tag_grids, deployment.terminals, source="d.toml")
    assert info.value.path == path
