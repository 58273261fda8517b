"""The cycle measured against the simulated master matches the model's T_scan-mod (eq. 10).

Wall time is the quantity under test here: the simulator answers with the
model's UART, SPI, air and standby times plus the PC overhead of eq. (9); the
real driver, pty and kernel add our own PC's overhead on top. The paper
validated eq. (10) to within about 5 ms at N = 12 (≈ 5 %); we allow 10 %.
Each N takes the median of several cycles; an N whose median misses (a loaded
machine only ever adds time) is measured once more before the test fails.
"""

from __future__ import annotations

import statistics
import time

from roomsense.agents.floor.master import MasterDriver
from roomsense.agents.floor.sim import FloorWorld, SimMaster
from roomsense.protocol.floor.latency import LatencyModel

PAPER = LatencyModel(baud=38400, spi_bps=2e6, air_bps=2e6, w=13)
TOLERANCE = 0.10
PAPER_CI_MS = (2.606, 3.288)
"""The paper's 95 % confidence interval of T_PC-serial-comm (its mean, 2.947 ms, is in eq. 9)."""
CYCLES = 7


def measure(driver: MasterDriver, tiles: int, cycles: int = CYCLES) -> float:
    durations = []
    for _ in range(cycles):
        started = time.perf_counter()
        driver.scan(list(range(1, tiles + 1)))
        durations.append((time.perf_counter() - started) * 1e3)
    return statistics.median(durations)


def compare(driver: MasterDriver, tiles: int, cycles: int = CYCLES) -> tuple[int, float, float, float]:
    measured = measure(driver, tiles, cycles)
    predicted = PAPER.t_scan_mod(tiles)
    return tiles, measured, predicted, measured / predicted - 1.0


def test_measured_cycle_matches_t_scan_mod_for_1_to_12_tiles() -> None:
    world = FloorWorld(12, 4)
    world.place("0A00B1C2D3", 6)
    with (
        SimMaster(world, range(1, 13), model=PAPER, error_rate=0.1108, seed=3) as master,
        MasterDriver(master.path, baud=38400, timeout_s=0.05) as driver,
    ):
        rows = [compare(driver, tiles) for tiles in range(1, 13)]
        rows = [row if abs(row[3]) <= TOLERANCE else compare(driver, row[0], 2 * CYCLES) for row in rows]
    print("\n  N  measured ms  T_scan-mod ms  error   in the paper's CI band")
    for tiles, measured, predicted, error in rows:
        low, high = (PAPER.t_scan(tiles) + tiles * pc for pc in PAPER_CI_MS)
        band = "yes" if low <= measured <= high else "no"
        print(f"{tiles:3d} {measured:12.2f} {predicted:14.2f} {error:+7.1%}   {band}")
    bad = [(tiles, round(error, 3)) for tiles, _, _, error in rows if abs(error) > TOLERANCE]
    assert not bad, f"cycles off the model by more than {TOLERANCE:.0%}: {bad}"
