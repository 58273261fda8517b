"""The object agent's memory: its latest pose and a bounded ring of what it published."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

from roomsense.protocol.messages import Pose


class StateRing:
    """The last ``size`` published messages (poses and events) in sequence order, and the latest pose.

    Thread-safe: the agent appends from its scan loop, the state queryable reads
    from Zenoh's callback thread.
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"ring size must be >= 1, got {size}")
        self._items: deque[Any] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.latest_pose: Pose | None = None
        self.last_seq: int | None = None

    def append(self, message: Any) -> None:
        with self._lock:
            self._items.append(message)
            self.last_seq = message.seq
            if isinstance(message, Pose):
                self.latest_pose = message

    def snapshot(self, since: int | None = None, *, events_only: bool = False) -> dict[str, Any]:
        """The state reply: latest pose, held range, and the messages after ``since``.

        ``complete`` tells whether every message after ``since`` is still held
        (False when the ring has already dropped some of them).
        """
        with self._lock:
            items = list(self._items)
            latest = self.latest_pose
            last_seq = self.last_seq
        oldest = items[0].seq if items else None
        after = -1 if since is None else since
        selected = [m for m in items if m.seq > after and not (events_only and isinstance(m, Pose))]
        complete = since is None or oldest is None or oldest <= since + 1
        return {
            "pose": latest,
            "seq": last_seq,
            "oldest": oldest,
            "complete": complete,
            "messages": selected,
        }
