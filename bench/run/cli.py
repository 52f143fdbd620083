"""`northbench run [PLAN] [options]`: the acceptance run and its verdict."""

from __future__ import annotations

import sys
from pathlib import Path

from bench.run.cli_options import (
    DEFAULT_PLAN,
    CommandParser,
    add_station_options,
    finish,
    options_from,
)
from bench.run.session import Bench, run_session
from bench.run.signals import stop_signals_raise


def main(argv: list[str] | None = None) -> int:
    parser = CommandParser(prog="northbench run", description=__doc__)
    parser.add_argument("plan", nargs="?", type=Path, default=DEFAULT_PLAN)
    parser.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="complete an interrupted run"
    )
    add_station_options(parser)
    # Ctrl-C before the run begins interrupts like any other; once it has ended (report
    # written or not) a late one only notes itself instead of cutting the exit short.
    with stop_signals_raise() as signals:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
        options = options_from(args, args.plan)

        def work(bench: Bench) -> None:
            bench.sequencer.run()

        try:
            report, run_dir = run_session("run", options, work)
        finally:
            signals.defer()
        return finish(report, run_dir)
