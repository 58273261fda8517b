"""Which sequence numbers of each object are missing: ranges opened by a jump, closed as numbers arrive.

Numbers come back as missing when the store had to drop their rows (a full spool):
:meth:`ObjectGaps.unsee` reopens them, so the backfill asks the object's ring for
them once the database takes writes again. A restart of the object's agent is
not a gap: :meth:`ObjectGaps.restart_at` closes the numbers up to where the new
run's numbering began.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from .records import INT64_MAX, INT64_MIN


@dataclass
class ObjectGaps:
    last: int | None = None
    missing: list[list[int]] = field(default_factory=list)
    """Closed ranges ``[lo, hi]`` of numbers not seen yet, ascending."""
    fresh: bool = False
    """The first number seen was not the object's first: what came before it is still to be asked for."""

    def see(self, seq: int) -> bool:
        """Record ``seq``; True when it opened a new gap (or is the first number ever seen of the object).

        A number no database can store (beyond 64 bits) is not tracked: its row is quarantined, and as the
        object's last number it would hide every real one.
        """
        if not INT64_MIN <= seq <= INT64_MAX:
            return False
        opened = False
        if self.last is None:
            self.last = seq
            self.fresh = True
            return True
        if seq > self.last + 1:
            self.missing.append([self.last + 1, seq - 1])
            opened = True
        if seq > self.last:
            self.last = seq
        elif self.missing:
            self._fill(seq)
        return opened

    def _fill(self, seq: int) -> None:
        for index, (lo, hi) in enumerate(self.missing):
            if lo <= seq <= hi:
                if lo == hi:
                    del self.missing[index]
                elif seq == lo:
                    self.missing[index][0] = seq + 1
                elif seq == hi:
                    self.missing[index][1] = seq - 1
                else:
                    self.missing[index : index + 1] = [[lo, seq - 1], [seq + 1, hi]]
                return

    def backfill_since(self) -> int:
        """The ``since`` to ask the object's ring with: everything after it is wanted (-1: all it holds)."""
        if self.fresh or self.last is None:
            return -1
        first = self.first_missing()
        return first - 1 if first is not None else self.last

    def first_missing(self) -> int | None:
        return self.missing[0][0] if self.missing else None

    def missing_count(self) -> int:
        return sum(hi - lo + 1 for lo, hi in self.missing)

    def unsee(self, seqs: list[int]) -> None:
        """Missing again: numbers that were seen but whose rows could not be stored (they are ``<= last``)."""
        spans = [[seq, seq] for seq in sorted(set(seqs)) if self.last is not None and seq <= self.last]
        merged: list[list[int]] = []
        for lo, hi in sorted([*self.missing, *spans]):
            if merged and lo <= merged[-1][1] + 1:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        self.missing = merged

    def restart_at(self, base: int) -> int:
        """The agent's run numbers from ``base + 1``: the missing numbers just below it, down to the last seen
        one, were never published (a restart's jump). Closes them; returns how many."""
        for index, (lo, hi) in enumerate(self.missing):
            if lo <= base <= hi:
                if base == hi:
                    del self.missing[index]
                else:
                    self.missing[index][0] = base + 1
                return base - lo + 1
        return 0

    def give_up(self, upto: int) -> int:
        """Forget the missing numbers ``<= upto`` (a ring that no longer holds them); returns how many."""
        lost = 0
        kept: list[list[int]] = []
        for lo, hi in self.missing:
            if hi <= upto:
                lost += hi - lo + 1
            elif lo <= upto:
                lost += upto - lo + 1
                kept.append([upto + 1, hi])
            else:
                kept.append([lo, hi])
        self.missing = kept
        return lost


class GapTracker:
    """Per-object gap bookkeeping for the history store; the ingest and the backfill hold :attr:`lock` to use it."""

    def __init__(self, last_seqs: dict[str, int] | None = None) -> None:
        self.objects: dict[str, ObjectGaps] = {o: ObjectGaps(last=s) for o, s in (last_seqs or {}).items()}
        self.lock = threading.Lock()

    def see(self, object_id: str, seq: int) -> bool:
        """Record ``seq`` of ``object_id``; True when it opened a gap (see :meth:`ObjectGaps.see`)."""
        return self.get(object_id).see(seq)

    def reset(self, last_seqs: dict[str, int]) -> None:
        """Start again from what a (new) database holds; the caller holds :attr:`lock`."""
        self.objects = {o: ObjectGaps(last=s) for o, s in last_seqs.items()}

    def with_missing(self) -> list[str]:
        """The objects with missing numbers; the caller holds :attr:`lock`."""
        return [object_id for object_id, gaps in self.objects.items() if gaps.missing]

    def get(self, object_id: str) -> ObjectGaps:
        gaps = self.objects.get(object_id)
        if gaps is None:
            gaps = self.objects[object_id] = ObjectGaps()
        return gaps
