"""A simulated E-Playground floor: children walking over tiles and master circuits on ptys.

:class:`FloorWorld` holds where every tag is (placed by hand or by seeded
walkers). :class:`SimMaster` plays one master circuit on a pseudo-terminal:
it reads address bytes and answers with the frame of
:mod:`roomsense.protocol.floor.frame`, timed as the paper's model says — the
address byte's 10 UART bits at the baud rate (eq. 2), two radio hops of SPI,
air, forward, acknowledgement and standby times (eq. 3-5), the PC-side
overhead of eq. (9), then W bytes of 10 bits each (eq. 6), each byte written
when its last bit would have arrived. Each slave's RDM6300 produces a new
reading only once per decode time (eq. 1). A seeded share of polls is answered
with a wireless error frame (the paper observed 11.08 %); garbled and missing
answers can be injected too.

:class:`SimMasterDriver` is the master driver ``sim://`` of the device registry: it starts
a :class:`SimMaster` for the master it is opened for and talks to it through the ordinary
:class:`~.master.MasterDriver`. The masters of one floor share one :class:`FloorWorld`
through their agent's :class:`~roomsense.agents.runtime.devices.DeviceScope`
(:func:`floor_world`): the floor's students walk in it, unless a world was placed there
first (a test that puts children on tiles by hand).
"""

from __future__ import annotations

import contextlib
import random
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from roomsense.agents.runtime.devices import DeviceContext, DeviceScope, DeviceSpec, ReaderSpecError
from roomsense.agents.runtime.devices.transport import PtyTransport
from roomsense.agents.runtime.errors import SimulationError
from roomsense.protocol.floor.config import FloorConfig, MasterConfig
from roomsense.protocol.floor.frame import ErrorCode, TileReading, check_w, encode_reply, normalize_tag
from roomsense.protocol.floor.latency import T_PC_SERIAL_COMM_MS, LatencyModel

from .master import MasterDriver

# ---------------------------------------------------------------- the world


@dataclass(slots=True)
class _Walker:
    tag: str
    tile: int | None
    last_tile: int
    next_move: float


class FloorWorld:
    """Where each tag is. Thread-safe; walkers advance lazily to the time they are asked about."""

    def __init__(self, tiles: int, columns: int, *, clock: Callable[[], float] = time.monotonic) -> None:
        if tiles < 1 or columns < 1:
            raise SimulationError(f"a floor needs tiles >= 1 and columns >= 1, got {tiles} and {columns}")
        self.tiles = tiles
        self.columns = columns
        self._clock = clock
        self._lock = threading.Lock()
        self._where: dict[str, int] = {}
        self._walkers: list[_Walker] = []
        self._rng = random.Random(0)
        self._step_s = 1.5
        self._jump = 0.0
        self._jump_s = 0.3

    def place(self, tag: str, tile: int | None) -> None:
        """Put ``tag`` on ``tile`` (``None``: off the floor)."""
        tag = normalize_tag(tag)
        with self._lock:
            self._place(tag, tile)

    def _place(self, tag: str, tile: int | None) -> None:
        if tile is None:
            self._where.pop(tag, None)
            return
        if not 1 <= tile <= self.tiles:
            raise SimulationError(f"tile {tile} is outside the floor's 1..{self.tiles}")
        self._where.pop(tag, None)
        self._where[tag] = tile

    def positions(self) -> dict[str, int]:
        with self._lock:
            self._advance(self._clock())
            return dict(self._where)

    def tag_on(self, tile: int, now: float | None = None) -> str | None:
        """The tag a reader under ``tile`` reads: the one that stepped on first."""
        with self._lock:
            self._advance(self._clock() if now is None else now)
            for tag, where in self._where.items():
                if where == tile:
                    return tag
            return None

    def add_walkers(
        self, tags: Iterable[str], *, seed: int = 0, step_s: float = 1.5, jump: float = 0.05, jump_s: float = 0.3
    ) -> None:
        """Let ``tags`` walk: start on distinct random tiles, step to a free neighbour every ``step_s`` ± 50 %."""
        with self._lock:
            self._rng = random.Random(seed)
            self._step_s, self._jump, self._jump_s = step_s, jump, jump_s
            now = self._clock()
            for tag in (normalize_tag(t) for t in tags):
                free = [t for t in range(1, self.tiles + 1) if t not in self._where.values()]
                if not free:
                    raise SimulationError(f"no free tile left for walker {tag}")
                tile = self._rng.choice(free)
                self._place(tag, tile)
                self._walkers.append(_Walker(tag, tile, tile, now + self._next_step()))

    def neighbours(self, tile: int) -> list[int]:
        column, row = (tile - 1) % self.columns, (tile - 1) // self.columns
        around = []
        for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            c, r = column + dc, row + dr
            candidate = r * self.columns + c + 1
            if 0 <= c < self.columns and r >= 0 and 1 <= candidate <= self.tiles:
                around.append(candidate)
        return around

    def _next_step(self) -> float:
        return self._step_s * self._rng.uniform(0.5, 1.5)

    def _advance(self, now: float) -> None:
        for walker in self._walkers:
            while walker.next_move <= now:
                occupied = set(self._where.values())
                if walker.tile is None:
                    choices = [t for t in [walker.last_tile, *self.neighbours(walker.last_tile)] if t not in occupied]
                    walker.tile = self._rng.choice(choices) if choices else None
                    walker.next_move += self._next_step() if walker.tile is not None else self._jump_s
                elif self._rng.random() < self._jump:
                    walker.last_tile, walker.tile = walker.tile, None
                    walker.next_move += self._jump_s
                else:
                    choices = [t for t in self.neighbours(walker.tile) if t not in occupied]
                    if choices:
                        walker.last_tile = walker.tile = self._rng.choice(choices)
                    walker.next_move += self._next_step()
                self._place(walker.tag, walker.tile)


# ---------------------------------------------------------------- a master circuit


@dataclass(slots=True)
class SimMasterStats:
    polls: int = 0
    tags: int = 0
    empty: int = 0
    wireless_errors: int = 0
    garbled: int = 0
    silent: int = 0
    unknown_tile: int = 0


class _SlaveReader:
    """A tile's RDM6300: a new reading at most once per decode time, at a random phase."""

    __slots__ = ("refreshed", "tag")

    def __init__(self) -> None:
        self.refreshed: float | None = None
        self.tag: str | None = None


class SimMaster:
    """One simulated master circuit answering on a pty (see the module docstring for the timing).

    The pty is the runtime's :class:`~roomsense.agents.runtime.devices.transport.PtyTransport`:
    drivers open :attr:`path`, a symlink (``link``, or one in a private temporary folder) to the
    current ``/dev/pts/N``. :meth:`stop` unplugs the device (drivers see an I/O error),
    :meth:`start` plugs it back in at the same path.
    """

    def __init__(
        self,
        world: FloorWorld,
        tiles: Iterable[int],
        *,
        model: LatencyModel | None = None,
        error_rate: float = 0.1108,
        garble_rate: float = 0.0,
        silence_rate: float = 0.0,
        pc_overhead_ms: float = T_PC_SERIAL_COMM_MS,
        seed: int = 0,
        link: str | Path | None = None,
        name: str = "sim-master",
    ) -> None:
        self.world = world
        self.tiles = frozenset(tiles)
        self.model = model or LatencyModel()
        check_w(self.model.w)
        for label, rate in (("error_rate", error_rate), ("garble_rate", garble_rate), ("silence_rate", silence_rate)):
            if not 0.0 <= rate <= 1.0:
                raise SimulationError(f"{label} must be a probability in [0, 1], got {rate}")
        self.error_rate = error_rate
        self.garble_rate = garble_rate
        self.silence_rate = silence_rate
        self.pc_overhead_s = pc_overhead_ms / 1000.0
        self.name = name
        self.stats = SimMasterStats()
        self._rng = random.Random(seed)
        self._readers = {tile: _SlaveReader() for tile in self.tiles}
        self._byte_s = 10.0 / self.model.baud
        self._before_reply_s = (self.model.t_add + 2 * self.model.t_hop) / 1000.0 + self.pc_overhead_s
        self._own_dir: Path | None = None
        if link is None:
            self._own_dir = Path(tempfile.mkdtemp(prefix="roomsense-sim-master-"))
            link = self._own_dir / name
        self._transport = PtyTransport(link)
        self._pending: deque[tuple[int, float]] = deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.start()

    @property
    def path(self) -> str:
        """The serial device path (a stable symlink) the PC side opens."""
        return self._transport.url

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        """Plug the device in (again): a fresh pty behind the same path."""
        if self._thread is not None:
            return
        try:
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            self._transport.open()
        except OSError as exc:
            raise SimulationError(f"{self.name}: cannot open a pty at {self.path}: {exc}") from exc
        self._stop.clear()
        self._pending.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Unplug the device: the pty closes and the path disappears until :meth:`start`."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stop.set()
        thread.join(5.0)
        self._transport.close()

    def close(self) -> None:
        self.stop()
        if self._own_dir is not None:
            with contextlib.suppress(OSError):
                self._own_dir.rmdir()
            self._own_dir = None

    def __enter__(self) -> SimMaster:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ the device loop

    def _run(self) -> None:
        busy_until = 0.0
        while not self._stop.is_set():
            if not self._pending:
                self._receive(self._transport.poll(0.05))
                continue
            address, received = self._pending.popleft()
            busy_until = self._answer(address, max(received, busy_until))

    def _receive(self, data: bytes) -> None:
        if data:
            received = time.perf_counter()
            self._pending.extend((address, received) for address in data)

    def _answer(self, tile: int, start: float) -> float:
        self.stats.polls += 1
        roll = self._rng.random()
        if tile not in self.tiles:
            self.stats.unknown_tile += 1
            frame = encode_reply(TileReading(tile, error=ErrorCode.UNKNOWN_TILE), self.model.w)
        elif roll < self.silence_rate:
            self.stats.silent += 1
            return start
        elif roll < self.silence_rate + self.error_rate:
            self.stats.wireless_errors += 1
            frame = encode_reply(TileReading(tile, error=ErrorCode.NO_ACK), self.model.w)
        else:
            tag = self._slave_reading(tile, start)
            frame = encode_reply(TileReading(tile, tag=tag), self.model.w)
            if tag is None:
                self.stats.empty += 1
            else:
                self.stats.tags += 1
            if self._rng.random() < self.garble_rate:
                self.stats.garbled += 1
                frame = self._garble(frame)
        return self._send(frame, start + self._before_reply_s)

    def _slave_reading(self, tile: int, now: float) -> str | None:
        reader = self._readers[tile]
        decode_s = self.model.t_reader_ms / 1000.0
        if reader.refreshed is None:
            reader.refreshed = now - self._rng.uniform(0.0, decode_s)
            reader.tag = self.world.tag_on(tile)
        elif now - reader.refreshed >= decode_s:
            reader.refreshed = now - (now - reader.refreshed) % decode_s
            reader.tag = self.world.tag_on(tile)
        return reader.tag

    def _garble(self, frame: bytes) -> bytes:
        corrupt = bytearray(frame)
        offset = self._rng.randrange(len(corrupt))
        corrupt[offset] ^= 1 << self._rng.randrange(8)
        return bytes(corrupt)

    def _send(self, frame: bytes, first_byte_start: float) -> float:
        """Write each byte once its 10 bits would have crossed the UART; returns when the last one did."""
        index = 0
        done = first_byte_start
        while index < len(frame) and not self._stop.is_set():
            due = first_byte_start + (index + 1) * self._byte_s
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            now = time.perf_counter()
            end = index + 1
            while end < len(frame) and first_byte_start + (end + 1) * self._byte_s <= now:
                end += 1
            self._transport.send(frame[index:end])
            self._receive(self._transport.poll(0))
            index = end
            done = due
        return done


# ---------------------------------------------------------------- a floor's simulation, from its config


def walking_world(floor: FloorConfig) -> FloorWorld:
    """A world of the floor's size where each student (by the first tag it wears) walks as ``floor.sim`` says."""
    sim = floor.sim
    world = FloorWorld(floor.tiles, floor.columns)
    tags = [student.tags[0] for student in floor.students if student.tags]
    world.add_walkers(tags, seed=sim.seed, step_s=sim.step_s, jump=sim.jump, jump_s=sim.jump_s)
    return world


def floor_world(scope: DeviceScope, floor: FloorConfig, world: FloorWorld | None = None) -> FloorWorld:
    """The world the floor's simulated masters share in ``scope``; the first call decides which.

    ``world`` if given (children placed by hand), else :func:`walking_world`.
    """
    return scope.shared(("floor-world", floor.id), lambda: world if world is not None else walking_world(floor))


def simulated_master(
    floor: FloorConfig,
    master: MasterConfig,
    world: FloorWorld,
    *,
    baud: int | None = None,
    error_rate: float | None = None,
    link: str | Path | None = None,
) -> SimMaster:
    """The simulated circuit of one of the floor's masters, timed and faulty as the floor's ``sim`` says."""
    sim = floor.sim
    return SimMaster(
        world,
        master.tiles,
        model=floor.model(baud or master.baud),
        error_rate=sim.error_rate if error_rate is None else error_rate,
        garble_rate=sim.garble_rate,
        silence_rate=sim.silence_rate,
        pc_overhead_ms=sim.pc_overhead_ms,
        seed=sim.seed * 1000 + floor.masters.index(master),
        link=link,
        name=f"sim-{floor.id}-{master.id}",
    )


class SimMasterDriver(MasterDriver):
    """``sim://``: the master driver over a :class:`SimMaster` of its own, which :meth:`close` closes too."""

    driver_name = "sim"
    needs_port = False

    def __init__(
        self, device: SimMaster, *, master_id: str, w: int, baud: int, timeout_s: float, lazy: bool = False
    ) -> None:
        self.device = device
        super().__init__(device.path, master_id=master_id, w=w, baud=baud, timeout_s=timeout_s, lazy=lazy)

    @classmethod
    def from_spec(
        cls, spec: DeviceSpec, context: DeviceContext, *, baud: int | None = None, lazy: bool = False
    ) -> SimMasterDriver:
        floor, master = context.owner, context.config
        if not isinstance(floor, FloorConfig) or not isinstance(master, MasterConfig):
            raise ReaderSpecError(
                f"{spec.text!r}: a simulated master is opened for a floor's master "
                "(DeviceContext owner=FloorConfig, config=MasterConfig)",
                reader=context.name,
            )
        baud = baud or master.baud
        device = simulated_master(floor, master, floor_world(context.scope, floor), baud=baud)
        try:
            return cls(
                device,
                master_id=context.name,
                w=floor.w,
                baud=baud,
                timeout_s=floor.poll_timeout_s(baud),
                lazy=lazy,
            )
        except BaseException:
            device.close()
            raise

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.device.close()
