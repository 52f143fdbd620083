"""The options every command that runs a plan shares (run, calibrate, characterize): one
parser for where things are and what overrides them, and the same RunOptions from them."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.defaults import FIXTURES
from bench.drivers.northfinder import RECONNECT_WINDOW_S
from bench.errors import BadInput
from bench.recording import MODES
from bench.run.checks import exit_code, shown_verdict
from bench.run.outputs import checks_table
from bench.run.session import RunOptions

DEFAULT_PLAN = FIXTURES / "plans" / "acceptance.toml"
EMULATOR_STATION = FIXTURES / "stations" / "emulator.toml"
MAX_RECONNECT_S = 3600.0


class CommandParser(argparse.ArgumentParser):
    """Usage errors are bad input: one line, exit code 2, as for a bad file."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise BadInput(message)


def add_station_options(parser: argparse.ArgumentParser) -> None:
    """The options `run`, `calibrate` and `characterize` share: where things are and what
    overrides them."""
    parser.add_argument(
        "--station", type=Path, help="station file (default with --emulate: the emulator station)"
    )
    parser.add_argument(
        "--instrument",
        action="append",
        default=[],
        metavar="URL",
        help="a unit's serial port, once per slot",
    )
    parser.add_argument(
        "--table", metavar="URL", help="tcp://host:port or rtu:///dev/ttyX?baudrate=N"
    )
    parser.add_argument("--latitude", metavar="DEG")
    parser.add_argument("--north-offset", metavar="DEG")
    parser.add_argument("--time-scale", metavar="K")
    parser.add_argument(
        "--out", type=Path, default=Path("reports"), help="reports folder (default: reports)"
    )
    parser.add_argument("--emulate", action="store_true", help="run against the built-in emulator")
    parser.add_argument(
        "--profile",
        type=Path,
        action="append",
        default=[],
        help="emulated unit profile (repeatable, one per slot)",
    )
    parser.add_argument("--units", type=int, default=1, help="emulated units on the table")
    parser.add_argument("--seed", type=int, default=0, help="emulator seed")
    parser.add_argument(
        "--rerun",
        nargs="+",
        default=["file"],
        metavar="MODE",
        help="file (default), spawn, connect URL, or off",
    )
    parser.add_argument(
        "--db", metavar="URL", help="results database: a SQLite path or postgresql://..."
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--reconnect-s",
        type=float,
        default=RECONNECT_WINDOW_S,
        metavar="S",
        help=f"wall seconds a lost serial port gets to come back (default {RECONNECT_WINDOW_S:g})",
    )
    parser.add_argument(
        "--serial",
        action="append",
        default=[],
        metavar="S",
        help="the serial scanned for a slot, once per slot ('' for none): checked at power-on",
    )
    parser.add_argument("--operator", metavar="NAME", help="who runs it, for the report")
    answers = parser.add_mutually_exclusive_group()
    answers.add_argument(
        "--yes", action="store_true", help="answer every operator prompt with its first button"
    )
    answers.add_argument(
        "--station-answers",
        action="store_true",
        help="prompts are answered through the run folder (by `northbench station`)",
    )


def options_from(args: argparse.Namespace, plan: Path) -> RunOptions:
    station = args.station or (
        EMULATOR_STATION if args.emulate or getattr(args, "resume", None) else None
    )
    if station is None:
        raise BadInput("--station: a station file is needed (or --emulate)")
    mode, *rest = args.rerun
    if mode not in MODES or (mode == "connect") != bool(rest) or len(rest) > 1:
        raise BadInput(
            f"--rerun: expected file, spawn, connect URL or off (value: {' '.join(args.rerun)!r})"
        )
    if args.units < 1:
        raise BadInput(f"--units: must be at least 1 (value: {args.units})")
    if not 0 <= args.reconnect_s <= MAX_RECONNECT_S:
        raise BadInput(
            f"--reconnect-s: must be within 0..{MAX_RECONNECT_S:g} (value: {args.reconnect_s})"
        )
    overrides = {
        key: value
        for key, value in {
            "instruments": args.instrument,
            "table": args.table,
            "latitude": args.latitude,
            "north_offset": args.north_offset,
            "time_scale": args.time_scale,
        }.items()
        if value
    }
    return RunOptions(
        plan_path=plan,
        station_path=station,
        out_dir=args.out,
        overrides=overrides,
        emulate=args.emulate,
        profiles=args.profile,
        units=max(args.units, len(args.profile)),
        seed=args.seed,
        rerun=mode,
        rerun_url=rest[0] if rest else None,
        db_url=args.db,
        resume=getattr(args, "resume", None),
        progress=not args.no_progress,
        reconnect_s=args.reconnect_s,
        serials=args.serial,
        operator=args.operator,
        answers="yes" if args.yes else "station" if args.station_answers else "terminal",
    )


def finish(report: dict, run_dir: Path) -> int:
    """The checks and the verdict on the console; the exit code."""
    print(checks_table(report))
    print(f"verdict {shown_verdict(report['verdict'])}  report {run_dir / 'report.json'}")
    rule = (report["plan"].get("decision") or {}).get("rule", "guarded")
    return exit_code(report["verdict"], marginal_accepted=rule == "simple")
