"""Who speaks for an object: bound while its token lives, others refused, late samples of a gone agent taken."""

from __future__ import annotations

import pytest

from roomsense.protocol.validation import SampleRefused, SourceRegistry, reasons

from .conftest import NOW, OTHER, SOURCE

THIRD = "0123456789abcdef0123456789abcdef"


def spoofed(registry: SourceRegistry, object_id: str, source: str, seq: int, now: float) -> SampleRefused:
    with pytest.raises(SampleRefused) as caught:
        registry.check(object_id, source, seq, now)
    assert caught.value.reason == reasons.SPOOFED
    return caught.value


def test_the_first_source_heard_while_the_token_lives_speaks_for_the_object() -> None:
    registry = SourceRegistry()
    assert registry.check("stand", SOURCE, 1, NOW) is False  # no token known yet
    registry.token("object", "stand", True, NOW)
    assert registry.alive("stand") and registry.source_of("stand") == ""
    assert registry.check("stand", SOURCE, 1, NOW) is True
    assert registry.source_of("stand") == SOURCE
    why = spoofed(registry, "stand", OTHER, 2, NOW + 0.1)
    assert SOURCE in str(why) and OTHER in str(why)
    spoofed(registry, "stand", OTHER, 3, NOW + 0.2)
    assert registry.check("stand", SOURCE, 2, NOW + 0.3) is True
    assert registry.conflicts() == {"stand": {"source": SOURCE, "others": {OTHER: 2}, "rebound": 0}}
    notices = registry.take_notices()
    assert len(notices) == 1 and "a second agent with the id 'stand', or a stray publisher" in notices[0]
    assert registry.take_notices() == []


def test_when_the_token_goes_the_binding_goes_and_late_samples_linger() -> None:
    registry = SourceRegistry(linger_s=5.0)
    registry.token("object", "stand", True, NOW)
    assert registry.check("stand", SOURCE, 10, NOW)
    spoofed(registry, "stand", OTHER, 11, NOW)
    registry.token("object", "stand", False, NOW + 1)
    assert not registry.alive("stand") and registry.source_of("stand") == "" and registry.conflicts() == {}
    assert registry.check("stand", SOURCE, 11, NOW + 2) is True  # published before it went, arriving late
    assert registry.check("stand", OTHER, 12, NOW + 2) is False  # nobody speaks for it
    assert registry.check("stand", SOURCE, 12, NOW + 7) is False  # past the linger: no live agent
    # a restarted agent: a new session, a new token; the old one's late samples bind nothing
    registry.token("object", "stand", True, NOW + 10)
    registry.token("object", "stand", False, NOW + 10.5)
    registry.token("object", "stand", True, NOW + 11)
    assert registry.check("stand", THIRD, 20_000, NOW + 11.1) is True
    assert registry.source_of("stand") == THIRD


def test_a_late_sample_of_the_old_run_does_not_take_the_restarted_agents_place() -> None:
    registry = SourceRegistry(linger_s=5.0)
    registry.token("object", "stand", True, NOW)
    assert registry.check("stand", SOURCE, 10, NOW)
    registry.token("object", "stand", False, NOW + 1)
    registry.token("object", "stand", True, NOW + 1.5)  # the new agent's token, before its first sample
    assert registry.check("stand", SOURCE, 11, NOW + 1.6) is True  # the old run's last sample, still on its way
    assert registry.source_of("stand") == ""
    assert registry.check("stand", OTHER, 5_000, NOW + 1.7) is True  # the new run binds
    assert registry.source_of("stand") == OTHER
    spoofed(registry, "stand", SOURCE, 12, NOW + 7)


def test_a_router_restart_takes_the_same_source_back() -> None:
    registry = SourceRegistry(linger_s=5.0)
    registry.token("object", "stand", True, NOW)
    assert registry.check("stand", SOURCE, 10, NOW)
    registry.token("object", "stand", False, NOW + 1)
    registry.token("object", "stand", True, NOW + 3)
    assert registry.check("stand", SOURCE, 11, NOW + 3.1) is True
    assert registry.check("stand", SOURCE, 12, NOW + 9) is True  # past the linger: bound again


def test_a_silent_binding_gives_way_to_a_source_counting_on_above_it() -> None:
    registry = SourceRegistry(rebind_after_s=10.0)
    registry.token("object", "stand", True, NOW)
    assert registry.check("stand", SOURCE, 1000, NOW)
    spoofed(registry, "stand", OTHER, 2000, NOW + 5)  # still heard recently
    spoofed(registry, "stand", OTHER, 999, NOW + 20)  # silent, but this one counts below it
    assert registry.check("stand", OTHER, 2001, NOW + 20) is True
    assert registry.source_of("stand") == OTHER and registry.conflicts()["stand"]["rebound"] == 1
    assert any("speaks for it now" in notice for notice in registry.take_notices())


def test_tokens_of_two_kinds_both_count() -> None:
    registry = SourceRegistry()
    registry.token("terminal", "t1", True, NOW)
    registry.token("object", "t1", True, NOW)
    registry.token("object", "t1", False, NOW)
    assert registry.alive("t1")
    assert registry.check("t1", SOURCE, 1, NOW)
    registry.token("terminal", "t1", False, NOW)
    assert not registry.alive("t1")


def test_a_rebuild_binds_what_answered_for_a_live_unbound_object() -> None:
    registry = SourceRegistry()
    assert registry.bind("stand", SOURCE, NOW) is False  # no token
    registry.token("object", "stand", True, NOW)
    assert registry.bind("stand", SOURCE, NOW) is True
    assert registry.bind("stand", OTHER, NOW) is False  # already bound
    spoofed(registry, "stand", OTHER, 5, NOW)


def test_the_refused_sources_kept_per_object_are_bounded() -> None:
    registry = SourceRegistry()
    registry.token("object", "stand", True, NOW)
    registry.check("stand", SOURCE, 1, NOW)
    for n in range(50):
        spoofed(registry, "stand", f"{n:032x}", 2, NOW)
    assert len(registry.conflicts()["stand"]["others"]) == 8
