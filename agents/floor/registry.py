"""The student registry: which child wears which tag (the paper's storage and mapping modules).

SQLite, one file per floor (``students_db`` in the deployment, relative to the
deployment's folder): a ``students`` table (id, name, class) and a ``tags`` table
(tag → student). A child may wear several tags (one per foot band); a tag belongs
to one child. The player id in floor events is the student's ``id``.
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass
from pathlib import Path

from roomsense.agents.runtime.errors import DatabaseError
from roomsense.agents.runtime.sqlite import migrate, open_sqlite, sqlite_path
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.floor.config import FloorConfig
from roomsense.protocol.floor.frame import normalize_tag
from roomsense.protocol.keys import check_chunk

from .errors import RegistryError

MIGRATIONS = (
    """
    CREATE TABLE students (
        id TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        class TEXT NOT NULL DEFAULT ''
    );
    CREATE TABLE tags (
        tag TEXT PRIMARY KEY,
        student TEXT NOT NULL REFERENCES students(id) ON DELETE CASCADE
    );
    CREATE INDEX tags_by_student ON tags(student);
    """,
)


@dataclass(frozen=True, slots=True)
class Student:
    id: str
    name: str
    class_name: str = ""
    tags: tuple[str, ...] = ()


def student_id_for(name: str) -> str:
    """A key-safe id from a child's name (``"Amira S."`` → ``"amira-s"``)."""
    slug = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
    if not slug:
        raise RegistryError(f"cannot derive a student id from the name {name!r}: give one with --id")
    return slug


def registry_path(deployment: Deployment, floor: FloorConfig) -> Path:
    """The file of the floor's ``students_db`` (``sqlite:///relative``, ``sqlite:////absolute`` or a path).

    A relative path is relative to the deployment's folder, like every path a deployment names.
    """
    try:
        return Path(sqlite_path(deployment.resolve_url(floor.students_db)))
    except DatabaseError as exc:
        raise RegistryError(f"floor {floor.id!r}: students_db: {exc}") from None


class StudentRegistry:
    """The registry in one SQLite file; safe to share between threads (one connection, one lock)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._db = open_sqlite(self.path)
            migrate(self._db, MIGRATIONS)
        except DatabaseError as exc:
            raise RegistryError(f"student registry {self.path}: {exc}") from exc
        self._lock = threading.Lock()

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> StudentRegistry:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ writes

    def add(self, student_id: str, name: str, tags: tuple[str, ...] | list[str], class_name: str = "") -> Student:
        """Add a child or update one (name, class); its tags are added to the ones it has."""
        try:
            check_chunk(student_id, "student id")
        except ValueError as exc:
            raise RegistryError(str(exc)) from None
        if not name.strip():
            raise RegistryError(f"student {student_id!r}: the name is empty")
        try:
            normal = [normalize_tag(tag) for tag in tags]
        except ValueError as exc:
            raise RegistryError(f"student {student_id!r}: {exc}") from None
        with self._lock:
            try:
                self._db.execute("BEGIN IMMEDIATE")
                for tag in normal:
                    row = self._db.execute("SELECT student FROM tags WHERE tag = ?", (tag,)).fetchone()
                    if row is not None and row[0] != student_id:
                        raise RegistryError(f"tag {tag} is already worn by student {row[0]!r}")
                self._db.execute(
                    "INSERT INTO students(id, name, class) VALUES (?, ?, ?) "
                    "ON CONFLICT(id) DO UPDATE SET name = excluded.name, class = excluded.class",
                    (student_id, name.strip(), class_name.strip()),
                )
                self._db.executemany(
                    "INSERT OR IGNORE INTO tags(tag, student) VALUES (?, ?)", [(tag, student_id) for tag in normal]
                )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        student = self.get(student_id)
        assert student is not None
        return student

    def remove(self, key: str) -> Student | None:
        """Remove a child by id, or just one tag by its ID; returns what was removed (``None``: nothing)."""
        with self._lock:
            student = self._get(key)
            if student is not None:
                self._db.execute("DELETE FROM students WHERE id = ?", (key,))
                return student
            try:
                tag = normalize_tag(key)
            except ValueError:
                return None
            owner = self._owner(tag)
            if owner is None:
                return None
            self._db.execute("DELETE FROM tags WHERE tag = ?", (tag,))
            return Student(owner.id, owner.name, owner.class_name, (tag,))

    # ------------------------------------------------------------ reads

    def get(self, student_id: str) -> Student | None:
        with self._lock:
            return self._get(student_id)

    def lookup(self, tag: str) -> Student | None:
        """The child wearing ``tag`` (``None``: nobody, or not a valid tag ID)."""
        try:
            normal = normalize_tag(tag)
        except ValueError:
            return None
        with self._lock:
            return self._owner(normal)

    def list(self) -> list[Student]:
        with self._lock:
            rows = self._db.execute("SELECT id FROM students ORDER BY class, name, id").fetchall()
            return [student for (sid,) in rows if (student := self._get(sid)) is not None]

    def tag_map(self) -> dict[str, str]:
        """Every tag → its student's id."""
        with self._lock:
            return dict(self._db.execute("SELECT tag, student FROM tags").fetchall())

    def _get(self, student_id: str) -> Student | None:
        row = self._db.execute("SELECT id, name, class FROM students WHERE id = ?", (student_id,)).fetchone()
        if row is None:
            return None
        tags = tuple(t for (t,) in self._db.execute("SELECT tag FROM tags WHERE student = ? ORDER BY tag", (row[0],)))
        return Student(row[0], row[1], row[2], tags)

    def _owner(self, tag: str) -> Student | None:
        row = self._db.execute("SELECT student FROM tags WHERE tag = ?", (tag,)).fetchone()
        return self._get(row[0]) if row else None
