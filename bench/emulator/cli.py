"""`northbench emulate`: serve emulated north finders and their rate table to other processes.

Prints one JSON line with the endpoints (each unit's pty and serial, the table's Modbus URL,
the time scale and the seed), then runs until SIGINT or SIGTERM and exits 0. A bad option
or profile is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from urllib.parse import urlsplit

from bench.emulator.runner import DEFAULT_LATITUDE_DEG, DEFAULT_TABLE_MAP, start_emulator
from bench.errors import BadInput

_LOCAL_HOSTS = ("127.0.0.1", "localhost")


def _tcp_port(url: str) -> int:
    """The port of `tcp://127.0.0.1:PORT`; the emulator serves loopback only."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or parts.hostname not in _LOCAL_HOSTS or port is None:
        raise BadInput(f"--table: expected tcp://127.0.0.1:PORT, not {url!r}")
    return port


def _slot_offsets(text: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise BadInput(
            f"--slot-offsets: expected numbers separated by commas, not {text!r}"
        ) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="northbench emulate",
        description="Emulated north finders on ptys and their rate table on Modbus.",
    )
    parser.add_argument(
        "--profile",
        type=Path,
        action="append",
        help="unit profile TOML (repeat for several; they repeat to fill --units)",
    )
    parser.add_argument("--units", type=int, help="number of units on the table")
    parser.add_argument("--time-scale", type=float, default=1.0, help="instrument s per wall s")
    table = parser.add_mutually_exclusive_group()
    table.add_argument("--table", default="tcp://127.0.0.1:0", help="Modbus TCP URL to serve")
    table.add_argument("--table-rtu", action="store_true", help="serve Modbus RTU on a pty")
    parser.add_argument("--table-map", type=Path, default=DEFAULT_TABLE_MAP)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--north-offset", type=float, default=0.0, help="true azimuth of zero")
    parser.add_argument("--latitude", type=float, default=DEFAULT_LATITUDE_DEG)
    parser.add_argument("--slot-offsets", help="per-unit slot offsets in degrees, a,b,c")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        handle = start_emulator(
            args.profile,
            args.units,
            time_scale=args.time_scale,
            table="rtu" if args.table_rtu else "tcp",
            tcp_port=0 if args.table_rtu else _tcp_port(args.table),
            seed=args.seed,
            north_offset_deg=args.north_offset,
            latitude_deg=args.latitude,
            slot_offsets=None if args.slot_offsets is None else _slot_offsets(args.slot_offsets),
            table_map=args.table_map,
        )
    except BadInput as exc:
        print(f"northbench emulate: {exc}", file=sys.stderr)
        return BadInput.exit_code
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        print(json.dumps(handle.describe()), flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        handle.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


if __name__ == "__main__":
    sys.exit(main())
