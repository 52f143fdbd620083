"""`northbench station`: serve the operator station's page.

Prints one JSON line (its URL, and a generated token once) before it serves, as `northbench
emulate` prints its endpoints; runs until SIGINT or SIGTERM. It binds 127.0.0.1 unless told
otherwise, and any other address needs a token on every request that changes anything.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import secrets
import signal
import sys
import threading
from http.server import ThreadingHTTPServer
from pathlib import Path

from bench.config.plan import load_plan
from bench.config.station import load_station
from bench.defaults import FIXTURES
from bench.errors import BadInput
from bench.run.cli_options import DEFAULT_PLAN, EMULATOR_STATION, CommandParser
from bench.station.emulated import (
    EmulatorProcess,
    start_emulator_process,
    write_emulated_station,
)
from bench.station.launcher import RunCommand
from bench.station.runs import ensure_station_folder
from bench.station.server import Station, StationConfig, make_server

DEFAULT_PLANS = [DEFAULT_PLAN, FIXTURES / "plans" / "quick.toml"]
LOOPBACK = ("127.0.0.1", "::1", "localhost")


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(prog="northbench station", description=__doc__)
    parser.add_argument("--station", type=Path, help="station file (with --emulate: its template)")
    parser.add_argument("--emulate", action="store_true", help="one emulated table and its units")
    parser.add_argument("--profile", type=Path, action="append", default=[], help="unit profile")
    parser.add_argument("--units", type=int, default=1, help="emulated units on the table")
    parser.add_argument("--time-scale", type=float, help="with --emulate: instrument s per wall s")
    parser.add_argument(
        "--plan", type=Path, action="append", default=[], help="a plan to offer (repeatable)"
    )
    parser.add_argument("--out", type=Path, default=Path("reports"), help="reports folder")
    parser.add_argument("--db", metavar="URL", help="results database (default OUT/results.sqlite)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0, help="0: any free port")
    parser.add_argument("--token", help="required on every changing request (POST)")
    return parser


def token_for(args: argparse.Namespace) -> tuple[str | None, str | None]:
    """The token changing requests need, and the one generated here (to print once): any
    address but loopback needs one."""
    if args.token is not None:
        return args.token, None
    if args.host in LOOPBACK:
        return None, None
    generated = secrets.token_urlsafe(24)
    return generated, generated


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.station is None and not args.emulate:
        raise BadInput("--station: a station file is needed (or --emulate)")
    if args.units < 1:
        raise BadInput(f"--units: must be at least 1 (value: {args.units})")
    token, generated = token_for(args)
    plans = args.plan or DEFAULT_PLANS
    names = [load_plan(plan).name for plan in plans]  # a bad plan is bad input now, not later
    station_file = args.station or EMULATOR_STATION
    station = load_station(station_file)
    folder = ensure_station_folder(args.out)
    runs = RunCommand(station=station_file, out_dir=args.out, db_url=args.db)
    emulator: EmulatorProcess | None = None
    try:
        if args.emulate:
            if args.time_scale is not None:
                station = station.model_copy(update={"time_scale": args.time_scale})
            emulator = start_emulator_process(station, args.profile, args.units, folder)
            runs.station = write_emulated_station(station, emulator, folder / "emulated.toml")
            # A resumed run gets today's endpoints, not those its folder recorded.
            runs.instruments, runs.table = emulator.ports, emulator.table_url
            station = load_station(runs.station)
        config = StationConfig(
            name=station.name,
            slots=[unit.slot for unit in station.units],
            plans=[plan.resolve() for plan in plans],
            plan_names=names,
            out_dir=args.out,
            db_url=args.db or str(args.out / "results.sqlite"),
            runs=runs,
            token=token,
        )
        try:
            server = make_server(Station(config), args.host, args.port)
        except OSError as exc:
            raise BadInput(f"--host/--port: cannot listen there: {exc}") from None
        print(json.dumps(announcement(server, args.out, generated, emulator)), flush=True)
    except BaseException:
        if emulator is not None:
            emulator.stop()
        raise
    return _serve(server, config, emulator)


def announcement(
    server: ThreadingHTTPServer,
    out_dir: Path,
    generated: str | None,
    emulator: EmulatorProcess | None,
) -> dict[str, object]:
    """The one JSON line printed before serving: the URL, a generated token, the emulator."""
    host, port = server.server_address[:2]
    shown_host = f"[{host}]" if ":" in str(host) else host
    line: dict[str, object] = {"url": f"http://{shown_host}:{port}/", "out": str(out_dir)}
    if generated is not None:
        line["token"] = generated
    if emulator is not None:
        line["emulator"] = {"pid": emulator.pid, **emulator.endpoints}
    return line


def _serve(
    server: ThreadingHTTPServer, config: StationConfig, emulator: EmulatorProcess | None
) -> int:
    station: Station = server.RequestHandlerClass.station
    follower = threading.Thread(target=station.follow, name="station-follower", daemon=True)
    follower.start()
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    serving = threading.Thread(target=server.serve_forever, name="station-http", daemon=True)
    serving.start()
    try:
        stop.wait()
    finally:
        server.shutdown()
        station.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        # A run still going keeps its emulator: it finishes and writes its report.
        if emulator is not None and not config.runs.busy():
            emulator.stop()
        with contextlib.suppress(Exception):
            server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
