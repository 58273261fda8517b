"""What is wrong with the store right now, since when, and what went wrong before (``history/stats``'s ``health``).

Two sources report: the periodic check of the database (its file deleted,
replaced, no longer writable; a lost server connection) and the writes
themselves (a full disk, an I/O error). ``health`` is ``"ok"`` when neither
reports anything, else what is wrong and since when; past incidents stay
listed with what the store did about them.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

INCIDENTS_KEPT = 20


def rfc3339(t: float) -> str:
    """``t`` (Unix seconds) as UTC RFC 3339 with seconds, as ``history/stats`` shows times to people."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


@dataclass
class Incident:
    source: str
    """``database`` (the periodic check) or ``writes``."""
    problem: str
    since: float
    until: float | None = None
    action: str = ""
    """What the store did about it (reopened, recreated and backfilled …)."""

    def report(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "problem": self.problem,
            "since": self.since,
            "until": self.until,
            "action": self.action,
        }


class Health:
    """The store's current problems by source, and the last :data:`INCIDENTS_KEPT` incidents."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: dict[str, Incident] = {}
        self._past: deque[Incident] = deque(maxlen=INCIDENTS_KEPT)
        self.incidents = 0
        """Incidents since the store started."""

    def report_problem(self, source: str, problem: str) -> bool:
        """``source`` says ``problem``; True when it is new (not what that source said already)."""
        with self._lock:
            current = self._open.get(source)
            if current is not None and current.problem == problem:
                return False
            if current is not None:
                current.problem = problem  # the same incident, told better (since stays)
                return True
            self._open[source] = Incident(source, problem, time.time())
            self.incidents += 1
            return True

    def resolve(self, source: str, action: str = "") -> Incident | None:
        """``source``'s problem is over (``action``: what was done); the incident, or None when there was none."""
        with self._lock:
            incident = self._open.pop(source, None)
            if incident is not None:
                incident.until = time.time()
                incident.action = action or incident.action
                self._past.append(incident)
            return incident

    def note(self, source: str, problem: str, action: str) -> None:
        """An incident that began and ended at once (found and dealt with in one check)."""
        self.report_problem(source, problem)
        self.resolve(source, action)

    @property
    def ok(self) -> bool:
        return not self._open

    def text(self) -> str:
        """``"ok"``, or each open problem with since when."""
        with self._lock:
            open_now = sorted(self._open.values(), key=lambda i: i.since)
        if not open_now:
            return "ok"
        return "; ".join(f"{i.problem} (since {rfc3339(i.since)})" for i in open_now)

    def since(self) -> float | None:
        with self._lock:
            return min((i.since for i in self._open.values()), default=None)

    def report(self) -> dict[str, Any]:
        """The ``health`` fields of ``history/stats``."""
        text, since = self.text(), self.since()
        with self._lock:
            past = [i.report() for i in self._past]
            current = [i.report() for i in sorted(self._open.values(), key=lambda i: i.since)]
        return {"health": text, "health_since": since, "incidents": current + past[::-1]}
