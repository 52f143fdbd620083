"""`northbench calibrate [PLAN] [options] [--write] [--verify]`: eta and mu for one unit.

The calibration plan is run like any plan (same connection, journal and report: the data
run's, with its acceptance checks of the unit as it came); its RAW data then go to the
estimator, the result to calibration.json and the database. `--write` stores it in the unit
(SET_CAL, read back with GET_CAL, crc32 checked); `--verify` then runs the acceptance plan and
puts its azimuth errors beside the calibration run's. The verdict and exit code are the
calibration's own checks' (bench.calibration_checks), and with `--verify` the acceptance run's
after it: 0 pass, 1 a check failed, 2 the plan cannot separate eta, 3 a run did not finish.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bench.calibration_checks import CalibrationOutcome, calibration_checks
from bench.defaults import FIXTURES
from bench.errors import BadInput
from bench.run import checks as c
from bench.run.cli_options import DEFAULT_PLAN, CommandParser, add_station_options, options_from
from bench.run.emulated import started_emulator
from bench.run.outputs import checks_table
from bench.run.records import run_from_json
from bench.run.session import (
    Bench,
    RunOptions,
    resolved_station,
    run_session,
)
from bench.run.signals import stop_signals_raise
from bench.run.steps import calibration_data, calibration_write, self_test
from bench.run.steps.calibration_data import CalibrationRun
from bench.run.verdict import accuracy_errors

CALIBRATION_PLAN = FIXTURES / "plans" / "calibration.toml"
# A calibration run's verdict is the calibration's checks' and the self-test's: its other
# steps measure the unit before it is calibrated, as the estimate's data (and the "before" of
# --verify, whose acceptance run judges the unit after it).
NOT_JUDGED = "a calibration run: the unit before its calibration is not judged (see --verify)"


def calibrate(bench: Bench, write: bool) -> dict[str, Any]:
    """The plan's steps, then the calibration's (estimate; with `write`, SET_CAL and its
    read-back), judged by the calibration's checks; returns calibration.json's content. The
    database gets it through the run's observers."""
    sequencer = bench.sequencer
    steps = [*bench.plan.steps, calibration_data.STEP.name]
    sequencer.run(steps)
    calibration: CalibrationRun = sequencer.products[calibration_data.PRODUCT]
    if write:
        sequencer.run([calibration_write.STEP.name])
    document = calibration.document
    outcome = CalibrationOutcome(calibration.result, calibration.stored, calibration.type_b)
    checks = calibration_checks(outcome)
    document["checks"] = [check.as_dict() for check in checks]
    document["verdict"] = c.verdict(checks)
    sequencer.added_checks[sequencer.sessions[0].slot] = checks
    sequencer.not_judged.update(
        {name: NOT_JUDGED for name in bench.plan.steps if name != self_test.STEP.name}
    )
    sequencer.observer.calibrated(sequencer.sessions[0].slot, document)
    return document


def azimuth_summary(report: Mapping[str, Any]) -> dict[str, Any]:
    """A run's azimuth errors and the statistics its report already holds for them."""
    run = run_from_json(report)
    unit = run.units[0]
    return {
        "run_id": run.run_id,
        "verdict": run.verdict,
        "errors_deg": accuracy_errors(unit.measurements, "azimuth_deg"),
        **unit.statistics["azimuth_deg"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = CommandParser(prog="northbench calibrate", description=__doc__)
    parser.add_argument("plan", nargs="?", type=Path, default=CALIBRATION_PLAN)
    parser.add_argument("--write", action="store_true", help="store eta and mu in the unit")
    parser.add_argument("--verify", action="store_true", help="then run the acceptance plan")
    parser.add_argument("--verify-plan", type=Path, default=DEFAULT_PLAN)
    add_station_options(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.verify and not args.write:
        raise BadInput("--verify: needs --write (nothing new to verify)")
    options: RunOptions = options_from(args, args.plan)
    station = resolved_station(options)
    if options.units > 1 or len(station.units) > 1:
        raise BadInput("--units: one unit at a time (the station must have one unit)")
    # As for `run`: a signal interrupts the run in progress, a late one only notes itself.
    with stop_signals_raise() as signals, contextlib.ExitStack() as stack:
        try:
            if options.emulate and args.verify:
                # One emulator for both runs: the unit keeps the calibration written to it.
                options.emulator = stack.enter_context(started_emulator(options, station))
            return calibrate_and_verify(args, options)
        finally:
            signals.defer()


def write_calibration_json(run_dir: Path, document: Mapping[str, Any]) -> None:
    (run_dir / "calibration.json").write_text(json.dumps(document, indent=2) + "\n")


def print_run(title: str, report: Mapping[str, Any], run_dir: Path) -> None:
    """A run's checks under a title that says whose they are."""
    print(title)
    print(textwrap.indent(checks_table(report), "  "))
    print(f"  report {run_dir / 'report.json'}")


def print_calibration(document: Mapping[str, Any]) -> None:
    mu = document["mu_uncertainty"]
    print(
        f"eta {document['eta_deg']} +- {document['eta_sigma_deg']} deg "
        f"(bound {document['eta_crlb_deg']}), mu {document['mu_deg']} +- "
        f"{document['mu_sigma_deg']} deg (bound {document['mu_crlb_deg']}; with type B "
        f"{mu['type_b_deg']:.5f}: +- {mu['combined_deg']} deg)"
    )


def calibrate_and_verify(args: argparse.Namespace, options: RunOptions) -> int:
    document: dict[str, Any] = {}

    def work(bench: Bench) -> None:
        document.update(calibrate(bench, args.write))
        write_calibration_json(bench.run_dir, document)

    report, run_dir = run_session("calibrate", options, work)
    print_calibration(document)
    print_run("calibration run", report, run_dir)
    if "refused" in document:
        print(f"eta not estimated: {document['refused']}", file=sys.stderr)
    verdicts = {"calibration": report["verdict"]}
    if args.verify and not document["written"]:
        print("acceptance run after calibration: not run, nothing was written")
    elif args.verify:
        verify_options = dataclasses.replace(options, plan_path=args.verify_plan)
        after, verify_dir = run_session("run", verify_options, lambda bench: bench.sequencer.run())
        document["verify"] = {"before": azimuth_summary(report), "after": azimuth_summary(after)}
        write_calibration_json(run_dir, document)
        print_run("acceptance run after calibration", after, verify_dir)
        print(
            f"azimuth RMS before {document['verify']['before']['rms']:.4f} deg, "
            f"after {document['verify']['after']['rms']:.4f} deg"
        )
        verdicts["acceptance after it"] = after["verdict"]
    overall = c.run_verdict(list(verdicts.values()))
    parts = ", ".join(f"{name} {outcome}" for name, outcome in verdicts.items())
    print(f"verdict {overall.upper()}  ({parts})  {run_dir / 'calibration.json'}")
    if "refused" in document:
        return 2
    return c.exit_code(overall)
