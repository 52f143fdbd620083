"""`northbench results`: the history of a serial number, as a table or as CSV."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from datetime import date
from typing import Any

from bench.db.store import open_results_db
from bench.errors import BadInput, BenchError

DEFAULT_DB = "reports/results.sqlite"
_TABLE_HEADER = ("run", "started (UTC)", "station", "plan", "slot", "serial", "verdict", "meas.")


def printable(value: Any) -> str:
    """Text safe for a terminal: a serial with an escape sequence must not drive the screen."""
    if value is None:
        return "-"
    return "".join(
        char if char.isprintable() else char.encode("unicode_escape").decode("ascii")
        for char in str(value)
    )


def _shown(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else printable(value)


def format_check(check: dict[str, Any]) -> str:
    """`name: value unit (comparison limit unit) outcome`, leaving out what the check lacks."""
    unit = f" {printable(check['unit'])}" if check.get("unit") else ""
    text = f"{printable(check.get('name'))}: {_shown(check.get('value'))}{unit}"
    if check.get("limit") is not None:
        comparison = printable(check.get("comparison") or "limit")
        text += f" ({comparison} {_shown(check['limit'])}{unit})"
    return f"{text} {printable(check.get('outcome'))}"


def format_history(rows: Sequence[dict[str, Any]]) -> str:
    """One line per run and unit, each followed by its checks, indented."""
    cells = [
        (
            printable(row["run_id"]),
            row["started"][:19].replace("T", " "),
            printable(row["station"]),
            printable(row["plan"]),
            str(row["slot"]),
            printable(row["serial"]),
            printable(row["verdict"]),
            str(row["measurements"]),
        )
        for row in rows
    ]
    widths = [max(len(line[i]) for line in [_TABLE_HEADER, *cells]) for i in range(len(cells[0]))]

    def line(values: Sequence[str]) -> str:
        return "  ".join(value.ljust(width) for value, width in zip(values, widths, strict=True))

    lines = [line(_TABLE_HEADER).rstrip()]
    for row, values in zip(rows, cells, strict=True):
        lines.append(line(values).rstrip())
        lines.extend(f"    {format_check(check)}" for check in row["checks"])
    return "\n".join(lines)


def parse_since(value: str | None) -> date | None:
    if value is None:
        return None
    try:
        return date.fromisoformat(value)
    except ValueError:
        raise BadInput(f"--since: not a date (YYYY-MM-DD): {value!r}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="northbench results", description="List the recorded history of units."
    )
    parser.add_argument(
        "--db",
        default=DEFAULT_DB,
        help=f"SQLite file or postgresql://user@host:port/dbname (default: {DEFAULT_DB})",
    )
    parser.add_argument("--serial", help="only this serial number")
    parser.add_argument("--since", help="only runs started on or after this UTC date")
    parser.add_argument("--export", choices=["csv"], help="every measurement as CSV on stdout")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        since = parse_since(args.since)
        try:
            db = open_results_db(args.db, create=False)
        except BadInput as exc:
            raise BadInput(f"--db: {exc}") from None
        with db:
            if args.export == "csv":
                db.export_csv(sys.stdout, serial=args.serial, since=since)
                return 0
            rows = db.history(serial=args.serial, since=since)
    except BenchError as exc:
        print(f"northbench results: {exc}", file=sys.stderr)
        return exc.exit_code
    if not rows:
        serial = f" for serial {printable(args.serial)}" if args.serial is not None else ""
        print(f"no runs recorded{serial}{f' since {since}' if since else ''}")
        return 0
    print(format_history(rows))
    return 0
