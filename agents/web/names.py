"""The floors' students for the board: the deployment's ``[[floors.students]]``, then the registry's.

The student registry is the floor agent's SQLite file (``students_db``, relative to the deployment's
folder: a ``students`` table of id, name and class). The web agent reads it read-only and never creates
it: a floor whose registry does not exist yet shows the deployment's students only.
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
from pathlib import Path
from typing import Any

from roomsense.agents.runtime.errors import DatabaseError
from roomsense.agents.runtime.sqlite import sqlite_path
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.floor.config import FloorConfig

log = logging.getLogger(__name__)


def students(deployment: Deployment, floor: FloorConfig) -> dict[str, dict[str, Any]]:
    """``{player id: {"name", "class", "tags"}}`` for one floor."""
    found: dict[str, dict[str, Any]] = {
        s.id: {"name": s.name, "class": s.class_name, "tags": list(s.tags)} for s in floor.students
    }
    path = registry_file(deployment, floor)
    if path is None or not path.is_file():
        return found
    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=2.0)) as db:
            rows = db.execute("SELECT id, name, class FROM students").fetchall()
            tags = db.execute("SELECT student, tag FROM tags ORDER BY tag").fetchall()
    except sqlite3.Error as exc:
        log.warning(
            "floor %s: cannot read the student registry %s (%s); showing the deployment's students", floor.id, path, exc
        )
        return found
    for student_id, name, class_name in rows:
        found[str(student_id)] = {"name": str(name), "class": str(class_name or ""), "tags": []}
    for student_id, tag in tags:
        if str(student_id) in found:
            found[str(student_id)]["tags"].append(str(tag))
    return found


def registry_file(deployment: Deployment, floor: FloorConfig) -> Path | None:
    """The registry's file, or ``None`` when ``students_db`` names no SQLite file."""
    try:
        return Path(sqlite_path(deployment.resolve_url(floor.students_db)))
    except DatabaseError:
        return None
