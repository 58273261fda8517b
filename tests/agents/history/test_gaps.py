"""Gap accounting tells the truth: a restart's jump is not a loss; lost counts numbers published and gone.

Failure 7 of the hostile-samples issue: after quick restarts of an object agent the store logged "backfill of
obj-05: 2383 / 3449 / 5429 / 9191 sequence numbers are no longer in its ring": numbers that never existed (each
restart's jump, narrower than the 10,000 the store took for a restart, read as a gap). The state reply now says
where the agent's numbering began (``seq_base``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.history.gaps import ObjectGaps
from roomsense.agents.runtime import stamp
from roomsense.protocol.deployment import Deployment


def test_quick_restarts_are_restarts_not_losses(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    backend = sqlite_backend
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()) as store:
        base = 1_000
        published: list[int] = []
        for run, jump in enumerate((0, 2383, 3449, 5429, 9191)):  # the jumps the issue saw, each < 10,000
            base += jump
            obj = scripted("obj-05", seq_base=base)
            for i in range(3):
                obj.place(float(10 * run + i), 1.0)
            published += ring_seqs(obj)
            wait(lambda p=list(published): backend.seqs("obj-05") == p, what=f"run {run} stored")
            wait(lambda r=run: store.restarts == r, what=f"{run} restarts counted")
            obj.close()
        assert store.lost == 0 and store.restarts == 4
        assert backend.seqs("obj-05") == published


def test_a_loss_within_a_run_is_lost_and_the_next_run_is_a_restart(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    backend = sqlite_backend
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()) as store:
        first = scripted("x", seq_base=5_000, ring_size=4)
        first.place(1.0, 1.0)
        head = wait(lambda: backend.seqs("x"), what="the first messages")
        for _ in range(10):  # published, never seen on the wire; the ring keeps the last four
            now, hlc, _ = stamp(first.session)
            missed = msgspec.structs.replace(
                first.agent.ring.latest_pose, seq=first.agent._next_seq(), time=now, hlc=hlc
            )
            first.agent.ring.append(missed)
        first.place(2.0, 1.0)  # the gap opens; the ring holds three of the ten and the new pose
        wait(lambda: store.lost == 7, what="the seven numbers no ring holds counted as lost")
        tail = ring_seqs(first)
        first.close()
        second = scripted("x", seq_base=tail[-1] + 1_500, ring_size=4)  # restarted 1.5 s later
        second.place(3.0, 1.0)
        wait(lambda: store.restarts == 1, what="the restart")
        wait(lambda: backend.seqs("x") == [*head, *tail, *ring_seqs(second)], what="both runs stored")
        assert store.lost == 7


def ring_seqs(obj: Any) -> list[int]:
    return [m.seq for m in obj.agent.ring.snapshot(-1)["messages"]]


def test_object_gaps_unsee_and_restart() -> None:
    gaps = ObjectGaps(last=10)
    gaps.unsee([4, 5, 6, 9, 12])  # 12 was never seen: not missing
    assert gaps.missing == [[4, 6], [9, 9]]
    gaps.unsee([7, 8])
    assert gaps.missing == [[4, 9]]
    assert gaps.backfill_since() == 3
    gaps.see(100)  # a new run's first number: the jump 11 … 99
    assert gaps.missing == [[4, 9], [11, 99]]
    assert gaps.restart_at(95) == 85  # the new run numbers from 96: 11 … 95 were never published
    assert gaps.missing == [[4, 9], [96, 99]]
    assert gaps.restart_at(200) == 0 and gaps.restart_at(2) == 0
    assert gaps.give_up(99) == 10
