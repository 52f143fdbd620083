"""The `northbench` command: one entry point, one subcommand per job.

Subcommands import their modules lazily so that `northbench decode` does not pay for
rerun-sdk and numpy start-up, and so a broken optional part cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable

from bench.errors import BenchError, RunAborted

# subcommand -> (module, one-line help); each module exposes main(argv) -> int.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("bench.run.cli", "run a test plan against the units on the table"),
    "calibrate": ("bench.calibrate_cli", "estimate eta and mu, optionally write and verify"),
    "characterize": (
        "bench.characterize_cli",
        "gyro and accelerometer noise from the Allan deviation of the unit's samples",
    ),
    "emulate": ("bench.emulator.cli", "start the emulated north finder(s) and rate table"),
    "decode": ("protocol.decode", "decode a serial capture or raw dump to JSON lines"),
    "results": ("bench.db.cli", "list or export results from the results database"),
    "mitm": ("bench.emulator.mitm", "a faulty serial line between the bench and a unit"),
    "station": ("bench.station.cli", "the operator station: a web page that runs the line"),
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="northbench",
        description="Hardware-in-the-loop bench for the all-attitude gyro north finder.",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, summary) in SUBCOMMANDS.items():
        commands.add_parser(name, help=summary, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    parsed = _parser().parse_args(args[:1])
    module_name, _ = SUBCOMMANDS[parsed.command]
    sub_main: Callable[[list[str]], int] = importlib.import_module(module_name).main
    try:
        return sub_main(args[1:])
    except BenchError as exc:
        print(f"northbench {parsed.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:
        # The reader went away (`northbench decode FILE | head`): stop quietly, and keep
        # Python from complaining again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:  # Ctrl-C outside a run's own handling (start-up, shut-down)
        print(f"northbench {parsed.command}: interrupted", file=sys.stderr)
        return RunAborted.exit_code


if __name__ == "__main__":
    sys.exit(main())
