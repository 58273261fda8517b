"""The object agent's memory: its latest pose and a bounded ring of what it published.

The ring is what a consumer that missed messages (the history store after an
outage, a context agent rebuilding) gets them back from. How long an outage it
covers depends on how fast the object publishes: :meth:`StateRing.snapshot`
says it as ``horizon_s``, the ring's size divided by the rate of the last
:data:`RATE_WINDOW_S` seconds.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from roomsense.protocol.messages import Pose

RATE_WINDOW_S = 10.0
"""The horizon is figured at the rate of the messages published in this many seconds before the question."""


class StateRing:
    """The last ``size`` published messages (poses and events) in sequence order, and the latest pose.

    Thread-safe: the agent appends from its scan loop, the state queryable reads
    from Zenoh's callback thread.
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"ring size must be >= 1, got {size}")
        self.size = size
        self._items: deque[Any] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.latest_pose: Pose | None = None
        self.last_seq: int | None = None
        self.first_seq: int | None = None
        """The first number appended (this run of the agent), ``None`` before."""

    def append(self, message: Any) -> None:
        with self._lock:
            self._items.append(message)
            self.last_seq = message.seq
            if self.first_seq is None:
                self.first_seq = message.seq
            if isinstance(message, Pose):
                self.latest_pose = message

    def snapshot(
        self, since: int | None = None, *, events_only: bool = False, now: float | None = None
    ) -> dict[str, Any]:
        """The state reply: latest pose, held range, the messages after ``since``, and the ring's horizon.

        ``complete`` tells whether every message after ``since`` is still held
        (False when the ring has already dropped some of them). ``rate_hz`` is
        the rate of the last :data:`RATE_WINDOW_S` seconds (0 when nothing was
        published in them) and ``horizon_s`` how many seconds of messages at
        that rate the ring holds (``None`` at rate 0: nothing is pushed out).
        """
        with self._lock:
            items = list(self._items)
            latest = self.latest_pose
            last_seq = self.last_seq
        now = time.time() if now is None else now
        oldest = items[0] if items else None
        newest = items[-1] if items else None
        after = -1 if since is None else since
        selected = [m for m in items if m.seq > after and not (events_only and isinstance(m, Pose))]
        complete = since is None or oldest is None or oldest.seq <= since + 1
        rate = _rate(items, now)
        return {
            "pose": latest,
            "seq": last_seq,
            "oldest": None if oldest is None else oldest.seq,
            "complete": complete,
            "messages": selected,
            "ring_size": self.size,
            "held": len(items),
            "oldest_time": None if oldest is None else oldest.time,
            "newest": None if newest is None else newest.seq,
            "newest_time": None if newest is None else newest.time,
            "rate_hz": round(rate, 3),
            "horizon_s": round(self.size / rate, 1) if rate > 0 else None,
        }


def _rate(items: list[Any], now: float) -> float:
    """Messages per second over the last :data:`RATE_WINDOW_S` (or since the oldest held, when that is later)."""
    if not items:
        return 0.0
    start = now - RATE_WINDOW_S
    recent = 0
    for message in reversed(items):
        if message.time < start:
            break
        recent += 1
    if recent == 0:
        return 0.0
    span = min(RATE_WINDOW_S, now - items[0].time)
    return recent / max(span, 1.0)
