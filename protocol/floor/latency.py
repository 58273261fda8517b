"""The E-Playground scan-latency model (the paper's eq. 1-10).

One master circuit polls N tiles in turn (the *reference communication
model*): the PC writes one address byte over UART (eq. 2), the master's
micro-controller hands W payload bytes plus 9 configuration bits to its
nRF24L01 over SPI (eq. 3), the radio sends them over the air (eq. 4) and the
slave acknowledges (``T_ack = T_air``); the slave's radio forwards the payload
to its micro-controller over SPI (eq. 5); the same sequence runs back with
the tile's data, and the master uploads W bytes to the PC over UART (eq. 6).
Each RX/TX turnaround costs ``T_stby`` (130 µs).

All public functions return milliseconds. Eq. (3) in the paper's text reads
``B_cont / B_cont``; the SPI rate R2 is meant (``B_cont / R2``), as eq. (5) shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from roomsense.protocol.errors import ProtocolError

T_READER_MS = 100.0
"""RDM6300 decoding time, eq. (1): the soonest a reader can produce a new reading."""
T_STBY_MS = 0.130
"""nRF24L01 RX/TX turnaround standby delay."""
T_PC_SERIAL_COMM_MS = 2.947
"""The paper's measured mean PC-side overhead per tile (opening the port, handling the data), eq. (9)."""
UART_BITS_PER_BYTE = 10
"""8 data bits plus a start and a stop bit."""


class LatencyError(ProtocolError, ValueError):
    """A latency-model parameter is out of range, or no number of masters can meet the deadline."""


@dataclass(frozen=True, slots=True)
class LatencyModel:
    """The parameters of eq. (2)-(10). Rates in bit/s, times in ms."""

    baud: float = 38_400.0
    spi_bps: float = 2_000_000.0
    air_bps: float = 2_000_000.0
    w: int = 13
    t_stby_ms: float = T_STBY_MS
    t_pc_ms: float = T_PC_SERIAL_COMM_MS
    t_reader_ms: float = T_READER_MS

    def __post_init__(self) -> None:
        for name in ("baud", "spi_bps", "air_bps", "t_reader_ms"):
            if not getattr(self, name) > 0:
                raise LatencyError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.w < 1:
            raise LatencyError(f"w (payload bytes) must be >= 1, got {self.w}")
        for name in ("t_stby_ms", "t_pc_ms"):
            if getattr(self, name) < 0:
                raise LatencyError(f"{name} must be >= 0, got {getattr(self, name)}")

    # ------------------------------------------------------------ eq. (2)-(6)

    @property
    def t_add(self) -> float:
        """Eq. (2): the address byte over UART."""
        return UART_BITS_PER_BYTE / self.baud * 1e3

    @property
    def b_cont(self) -> int:
        """Eq. (3): bits the micro-controller writes to its radio over SPI."""
        return 8 * self.w + 9

    @property
    def t_cont(self) -> float:
        """Eq. (3): the control buffer over SPI."""
        return self.b_cont / self.spi_bps * 1e3

    @property
    def b_air(self) -> int:
        """Eq. (4): preamble, 5 address bytes, W payload bytes, 9 configuration bits, 1 CRC byte."""
        return 8 * (1 + 5 + self.w + 1) + 9

    @property
    def t_air(self) -> float:
        """Eq. (4): the packet over the air."""
        return self.b_air / self.air_bps * 1e3

    @property
    def t_ack(self) -> float:
        """The acknowledgement: as long as the packet (``T_ack = T_air``)."""
        return self.t_air

    @property
    def t_fwd(self) -> float:
        """Eq. (5): the receiving radio forwards W bytes to its micro-controller over SPI."""
        return 8 * self.w / self.spi_bps * 1e3

    @property
    def t_write(self) -> float:
        """Eq. (6): the master uploads W bytes to the PC over UART."""
        return UART_BITS_PER_BYTE * self.w / self.baud * 1e3

    @property
    def t_hop(self) -> float:
        """One radio hop (master→slave or slave→master): SPI in, air, SPI out, ack, two turnarounds."""
        return self.t_cont + self.t_air + self.t_fwd + self.t_ack + 2 * self.t_stby_ms

    # ------------------------------------------------------------ eq. (7)-(10)

    @property
    def t_scan_one_tile(self) -> float:
        """Eq. (7): from writing a tile's address to receiving its data."""
        return self.t_add + 2 * self.t_hop + self.t_write

    @property
    def t_scan_one_tile_mod(self) -> float:
        """Eq. (9): eq. (7) plus the PC's serial-port overhead."""
        return self.t_scan_one_tile + self.t_pc_ms

    def t_scan(self, tiles: int) -> float:
        """Eq. (8): one master scanning ``tiles`` tiles in turn."""
        return _tiles(tiles) * self.t_scan_one_tile

    def t_scan_mod(self, tiles: int) -> float:
        """Eq. (10): eq. (8) with the PC overhead of eq. (9)."""
        return _tiles(tiles) * self.t_scan_one_tile_mod

    def tiles_per_master(self) -> int:
        """The most tiles one master can scan within ``T_reader`` (eq. 10 <= eq. 1)."""
        return math.floor(self.t_reader_ms / self.t_scan_one_tile_mod + 1e-9)

    def masters_needed(self, tiles: int) -> int:
        """The fewest masters, scanned in parallel, that finish a cycle of ``tiles`` tiles within ``T_reader``."""
        per_master = self.tiles_per_master()
        if per_master < 1:
            raise LatencyError(
                f"one tile takes {self.t_scan_one_tile_mod:.3f} ms, more than the reader's "
                f"{self.t_reader_ms} ms decode time: no number of masters can keep up"
            )
        return math.ceil(_tiles(tiles) / per_master)

    def t_cycle_mod(self, tiles_per_master: list[int] | tuple[int, ...]) -> float:
        """A cycle of masters scanned in parallel: as long as the master with the most tiles."""
        return max((self.t_scan_mod(n) for n in tiles_per_master if n), default=0.0)


def split_tiles(tiles: int, masters: int) -> tuple[tuple[int, ...], ...]:
    """Tiles 1..N split into ``masters`` contiguous runs whose sizes differ by at most one."""
    _tiles(tiles)
    if not 1 <= masters <= tiles:
        raise LatencyError(f"masters must be between 1 and {tiles}, got {masters}")
    base, extra = divmod(tiles, masters)
    runs: list[tuple[int, ...]] = []
    start = 1
    for index in range(masters):
        size = base + (1 if index < extra else 0)
        runs.append(tuple(range(start, start + size)))
        start += size
    return tuple(runs)


def _tiles(tiles: int) -> int:
    if tiles < 1:
        raise LatencyError(f"tiles must be >= 1, got {tiles}")
    return tiles
