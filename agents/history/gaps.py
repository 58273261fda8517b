"""Which sequence numbers of each object are missing: ranges opened by a jump, closed as numbers arrive."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field


@dataclass
class ObjectGaps:
    last: int | None = None
    missing: list[list[int]] = field(default_factory=list)
    """Closed ranges ``[lo, hi]`` of numbers not seen yet, ascending."""
    fresh: bool = False
    """The first number seen was not the object's first: what came before it is still to be asked for."""

    def see(self, seq: int) -> bool:
        """Record ``seq``; True when it opened a new gap (or is the first number ever seen of the object)."""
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

    def get(self, object_id: str) -> ObjectGaps:
        gaps = self.objects.get(object_id)
        if gaps is None:
            gaps = self.objects[object_id] = ObjectGaps()
        return gaps
