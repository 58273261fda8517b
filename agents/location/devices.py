"""A terminal's reader: what it reads of its tag grid, one scan window at a time.

A terminal opens its reader with ``open_device("terminal", spec, …)``. Every reader driver
serves (``rdm6300:///dev/ttyUSB0``, ``feig:…``: the distinct UIDs read during the window, see
:meth:`~roomsense.agents.runtime.devices.ReaderDriver.scan_tags`); ``sim://`` is
:class:`SimulatedTerminal`, a terminal walking its grid and reading it with the interference
paper's single-user physics (:class:`~roomsense.protocol.location.readermodel.ReaderModel`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar, Protocol

import numpy as np

from roomsense.agents.runtime.devices import DeviceContext, DeviceSpec, ReaderSpecError
from roomsense.protocol.location.config import TagGridConfig, TerminalConfig
from roomsense.protocol.location.estimator import path_loss_model
from roomsense.protocol.location.readermodel import ReaderModel
from roomsense.protocol.location.repository import TagRepository

from .errors import LocationAgentError
from .repository import grid_of_terminal, load_repository

CM_PER_M = 100.0


class TerminalReader(Protocol):
    """What a terminal needs of its reader."""

    def scan_tags(self, window_s: float, elapsed_s: float = 0.0) -> dict[str, float | None]:
        """UID → strongest RSS (``None``: not reported) of the tags read in one window, ``elapsed_s`` after the last."""
        ...

    def close(self) -> None: ...


class SimulatedTerminal:
    """``sim://``: walks random waypoints over its grid's extent at ``speed_cm_s`` and reads the grid's tags.

    Seeded by the terminal's ``sim.seed``; the tags a read returns come strongest first.
    """

    driver_name: ClassVar[str] = "sim"
    needs_port: ClassVar[bool] = False
    option_types: ClassVar[Mapping[str, type]] = {}

    def __init__(self, terminal: TerminalConfig, grid: TagGridConfig, repository: TagRepository) -> None:
        self.terminal = terminal
        self.ids, xy = repository.arrays(grid.id)
        if not self.ids:
            raise LocationAgentError(f"terminal {terminal.id!r}: tag grid {grid.id!r} has no tags")
        sim = terminal.sim
        self.rng = np.random.default_rng(sim.seed)
        self.reader = ReaderModel(
            xy / CM_PER_M,
            read_range=sim.read_range_cm / CM_PER_M,
            fading_var_db=sim.fading_var_db,
            doi=sim.doi,
            miss=sim.miss,
            path_loss=path_loss_model(grid.path_loss),
            seed=self.rng,
        )
        self.low = xy.min(axis=0)
        self.high = xy.max(axis=0)
        self.position = self._random_point()
        self.waypoint = self._random_point()

    @classmethod
    def from_spec(
        cls, spec: DeviceSpec, context: DeviceContext, *, baud: int | None = None, lazy: bool = False
    ) -> SimulatedTerminal:
        """The simulated reader of the terminal ``context.owner`` over its grid of ``context.deployment``.

        ``baud`` and ``lazy`` (options every device takes) mean nothing to a simulated reader.
        """
        terminal, deployment = context.owner, context.deployment
        if not isinstance(terminal, TerminalConfig) or deployment is None:
            raise ReaderSpecError(
                f"{spec.text!r}: a simulated terminal is opened for a terminal of a deployment "
                "(DeviceContext owner=TerminalConfig, deployment=…)",
                reader=context.name,
            )
        return cls(terminal, grid_of_terminal(deployment, terminal), load_repository(deployment))

    def _random_point(self) -> np.ndarray:
        return self.rng.uniform(self.low, self.high)

    def step(self, dt: float) -> tuple[float, float]:
        """Move ``dt`` seconds towards the waypoint (a new one when reached); the new position in cm."""
        remaining = self.terminal.sim.speed_cm_s * dt
        while remaining > 0:
            delta = self.waypoint - self.position
            distance = float(math.hypot(*delta))
            if distance <= remaining:
                self.position = self.waypoint
                self.waypoint = self._random_point()
                remaining -= distance
                if distance == 0.0:
                    break
            else:
                self.position = self.position + delta * (remaining / distance)
                remaining = 0.0
        return float(self.position[0]), float(self.position[1])

    def scan_tags(self, window_s: float, elapsed_s: float = 0.0) -> dict[str, float | None]:
        """Move ``elapsed_s`` seconds, then read the grid once from there (a simulated read takes no time)."""
        self.step(elapsed_s)
        index, rss = self.reader.read(tuple(self.position / CM_PER_M))
        return {self.ids[i]: round(float(r), 2) for i, r in zip(index, rss, strict=True)}

    def close(self) -> None:
        """Nothing to release: the simulated reader holds no port."""
