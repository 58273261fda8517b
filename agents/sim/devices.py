"""``sim://``: the reader driver of a simulated carpet reader, an ordinary driver of the device registry.

A ``sim`` reader reads what its reader would read now on the object's scripted motion
(:class:`~.motion.SimulatedObject`). The readers of one object share one simulated object: it
is made once per object in the :class:`~roomsense.agents.runtime.devices.DeviceScope` of the
agent that opens them, from ``context.deployment`` and ``context.owner`` (the ``ObjectConfig``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import serial

from roomsense.agents.runtime.devices import (
    DeviceContext,
    DeviceSpec,
    ReaderDisconnected,
    ReaderDriver,
    ReaderSpecError,
)
from roomsense.protocol.deployment import ObjectConfig
from roomsense.protocol.messages import CarpetCell, TagRead

from .motion import SimulatedObject


class SimCarpetReader(ReaderDriver):
    """One reader of a simulated object; each scan reads once. ``close()``/``reopen()`` behave like a port's."""

    driver_name: ClassVar[str] = "sim"
    needs_port: ClassVar[bool] = False

    def __init__(
        self,
        url: str = "",
        *,
        reader_id: str,
        world: SimulatedObject,
        tag_map: Mapping[str, CarpetCell] | None = None,
        carpet: str = "",
        baud: int | None = None,
        lazy: bool = False,
    ) -> None:
        if url:
            raise ReaderSpecError(f"a sim reader has no port, got {url!r} (write 'sim://')", reader=reader_id)
        self.world = world
        self._sim_open = False
        super().__init__(url, reader_id=reader_id, tag_map=tag_map, carpet=carpet, baud=baud, lazy=lazy)

    @classmethod
    def from_spec(cls, spec: DeviceSpec, context: DeviceContext, **options: Any) -> SimCarpetReader:
        """The reader ``context.name`` of the simulated object ``context.owner``, shared in ``context.scope``."""
        deployment, owner = context.deployment, context.owner
        if deployment is None or not isinstance(owner, ObjectConfig):
            raise ReaderSpecError(
                "a sim reader reads a simulated object: open it with the deployment and the object (owner)",
                reader=context.name,
            )
        world = context.scope.shared((SimulatedObject, owner.id), lambda: SimulatedObject(deployment, owner))
        return cls(
            spec.url, reader_id=context.name, world=world, tag_map=context.tag_map, carpet=context.carpet, **options
        )

    @property
    def is_open(self) -> bool:
        return self._sim_open

    def _open(self) -> None:
        self._sim_open = True

    def _drop_port(self) -> None:
        self._sim_open = False

    def scan(self, timeout: float) -> TagRead | None:
        with self._lock:
            if not self._sim_open:
                raise ReaderDisconnected("sim reader is closed (call reopen())", reader=self.reader_id)
            self.stats.scans += 1
            read = self._scan(None, timeout)
            if read is None:
                self.stats.no_tag += 1
            return read

    def _scan(self, port: serial.SerialBase | None, timeout: float) -> TagRead | None:
        read = self.world.read(self.reader_id)
        if read is not None:
            self.stats.frames_ok += 1
        return read
