"""Rate-table performance: Modbus round trips and the driver's overhead on a move.

Serves the emulated table (ICD part B map) on 127.0.0.1 and on a pty, and measures with the
bench's RateTable driver:
- the round trip of one status read (TCP and RTU), in wall milliseconds;
- a move's efficiency at time scale 100: the instrument minimum (travel / slew + 0.5 s
  settle) over the instrument time move_to actually took (1.0 is perfect).
Writes medians to reports/perf/table_perf.json.

    .venv/bin/python benchmarks/table_perf.py
"""

from __future__ import annotations

import asyncio
import json
import statistics
import threading
import time
from pathlib import Path

from bench.config.table_map import load_table_map
from bench.drivers.ratetable import RateTable
from bench.emulator.clock import InstrumentClock
from bench.emulator.modbus_server import start_table_server
from bench.emulator.runner import DEFAULT_TABLE_MAP
from bench.emulator.table import SETTLE_S, TableSimulator
from bench.run.orientation_order import move_travel

ROOT = Path(__file__).resolve().parents[1]
TIME_SCALE = 100.0
ROUND_TRIPS = 300
MOVES = [(90.0, 10.0, -5.0), (0.0, 0.0, 0.0), (45.0, 0.0, 0.0), (315.0, -20.0, 20.0)] * 3


def round_trip_ms(table: RateTable) -> float:
    samples = []
    for _ in range(ROUND_TRIPS):
        start = time.perf_counter()
        table.status()
        samples.append((time.perf_counter() - start) * 1e3)
    return statistics.median(samples)


def move_efficiency(table: RateTable, slew_dps: float) -> tuple[float, float]:
    """Median efficiency and median overhead per move (instrument seconds)."""
    efficiencies, overheads = [], []
    for azimuth, pitch, roll in MOVES:
        target = {"azimuth_deg": azimuth, "pitch_deg": pitch, "roll_deg": roll}
        least = move_travel(target, table.read_attitude()) / slew_dps + SETTLE_S
        start = time.monotonic()
        table.move_to(azimuth, pitch, roll)
        took = (time.monotonic() - start) * TIME_SCALE
        efficiencies.append(least / took)
        overheads.append(took - least)
    return statistics.median(efficiencies), statistics.median(overheads)


def main() -> int:
    table_map = load_table_map(DEFAULT_TABLE_MAP)
    sim = TableSimulator.from_map(InstrumentClock(TIME_SCALE), table_map)
    loop = asyncio.new_event_loop()
    threading.Thread(target=loop.run_forever, daemon=True).start()

    def serve(**options):
        return asyncio.run_coroutine_threadsafe(
            start_table_server(sim, table_map, **options), loop
        ).result(timeout=5)

    results: dict[str, float] = {"time_scale": TIME_SCALE}
    tcp, rtu = serve(), serve(rtu=True)
    with RateTable(tcp.url, table_map, time_scale=TIME_SCALE) as table:
        results["tcp_status_round_trip_wall_ms"] = round_trip_ms(table)
        efficiency, overhead = move_efficiency(table, table_map.slew_default_dps)
        results["tcp_move_efficiency"] = efficiency
        results["tcp_move_overhead_s"] = overhead
    with RateTable(rtu.url, table_map, time_scale=TIME_SCALE) as table:
        results["rtu_status_round_trip_wall_ms"] = round_trip_ms(table)
        efficiency, overhead = move_efficiency(table, table_map.slew_default_dps)
        results["rtu_move_efficiency"] = efficiency
        results["rtu_move_overhead_s"] = overhead
    for server in (tcp, rtu):
        asyncio.run_coroutine_threadsafe(server.stop(), loop).result(timeout=5)
    loop.call_soon_threadsafe(loop.stop)

    out = ROOT / "reports" / "perf" / "table_perf.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
