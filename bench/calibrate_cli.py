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
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from bench import calibration as cal
from bench import calibration_noise
from bench.calibration_checks import CalibrationOutcome, StoredCalibration, calibration_checks
from bench.errors import BadInput, RunAborted
from bench.instruments import CalibrationNotStored, NorthFinderInstrument, UnitRefused
from bench.model import UnitParams, UnitSpec
from bench.run import checks as c
from bench.run import evaluate
from bench.run.cli import DEFAULT_PLAN, FIXTURES, _Parser, add_station_options, options_from
from bench.run.emulated import started_emulator
from bench.run.outputs import check_lines, checks_table
from bench.run.session import (
    Bench,
    RunOptions,
    resolved_station,
    run_session,
)
from bench.run.signals import stop_signals_raise
from bench.run.verdict import accuracy_errors
from protocol.messages import calibration_crc

CALIBRATION_PLAN = FIXTURES / "plans" / "calibration.toml"
# Used only when a unit keeps no 1 Hz samples to measure its own accelerometer noise.
FALLBACK_ACCEL_NOISE_G = 5e-5


def per_sample_sigmas(records: Sequence[Mapping[str, Any]], plan: Any) -> cal.ChannelSigmas:
    """1-sigma of one 1 Hz sample per channel: pooled over the unit's own samples if it
    reported them (bench.calibration_noise), else the plan's spec."""
    pooled = calibration_noise.pooled_sample_sigmas(records)
    if pooled is not None:
        return pooled
    spec = UnitParams(
        arw_dpsh=plan.unit_spec.arw_dpsh, accel_noise_g=FALLBACK_ACCEL_NOISE_G, sample_s=1.0
    )
    return cal.ChannelSigmas.from_unit_params(spec)


def observations(
    records: Sequence[Mapping[str, Any]],
    per_sample: cal.ChannelSigmas,
    spec: UnitSpec,
    latitude: float,
) -> list[cal.CalibrationObservation]:
    """One observation per record, its sigmas for its own positions' sample count."""
    return [
        cal.CalibrationObservation(
            raw=evaluate.raw_means(record["raw"]),
            azimuth_deg=record["truth"]["azimuth_deg"],
            pitch_deg=record["truth"]["pitch_deg"],
            roll_deg=record["truth"]["roll_deg"],
            latitude_deg=latitude,
            sigma=calibration_noise.position_mean_sigmas(
                per_sample, record["raw"][0]["samples"], spec
            ),
        )
        for record in records
    ]


def store(driver: NorthFinderInstrument, eta_deg: float, mu_deg: float) -> StoredCalibration:
    """SET_CAL and GET_CAL; a refusal or a read-back that differs is for the write check to
    judge (exit 1), not the end of the run: the estimate is kept either way."""
    expected = calibration_crc(eta_deg, mu_deg)
    try:
        read_back = driver.write_calibration(eta_deg, mu_deg)
    except UnitRefused as exc:
        return StoredCalibration(expected, None, str(exc))
    except CalibrationNotStored as exc:
        return StoredCalibration(expected, exc.reply, str(exc))
    return StoredCalibration(
        expected, read_back, f"GET_CAL holds what SET_CAL wrote (crc32 {expected:#010x})"
    )


def calibrate(bench: Bench, write: bool) -> dict[str, Any]:
    """Run the plan, estimate, optionally write, judge; returns calibration.json's content."""
    sequencer = bench.sequencer
    sequencer.run()
    session = sequencer.sessions[0]
    unit = sequencer.unit(session.slot)
    records = [m for m in unit.measurements if m["step"] == "orientation" and m["raw"]]
    if not records:
        raise RunAborted("calibrate: no RAW data was collected")
    per_sample = per_sample_sigmas(records, bench.plan)
    observed = observations(records, per_sample, bench.plan.unit_spec, bench.station.latitude_deg)
    try:
        result = cal.estimate_calibration(observed)
    except cal.GeometryError as exc:
        raise BadInput(f"plan {bench.plan.name!r}: orientations: {exc}") from None
    type_b = calibration_noise.MuTypeB.of(
        bench.station.units[0].seating_sigma_deg,
        [record["table"]["azimuth_deg"] for record in records],
    )
    document: dict[str, Any] = {
        "serial": unit.serial,
        "run_id": sequencer.state.header["run_id"],
        **result.as_dict(),
        "mu_uncertainty": type_b.uncertainty(result.mu_deg.sigma if result.mu_deg else None),
        # The first orientation's (every orientation of a plan has the same sample count).
        "channel_sigmas": dataclasses.asdict(observed[0].sigma),
        "channel_sample_sigmas": dataclasses.asdict(per_sample),
        "slow_noise_stated": calibration_noise.stated_slow_noise(bench.plan.unit_spec),
        "calibration_before": records[-1]["calibration"],
        "written": None,
    }
    stored = None
    if not result.eta_separable:
        document["refused"] = result.message
    elif write:
        stored = store(session.driver, result.eta_deg.value, result.mu_deg.value)
        if stored.verified:
            document["written"] = {**stored.read_back, "verified": True}
        what = "written and verified" if stored.verified else "not stored"
        sequencer.unit_event(session.slot, "calibration", f"{what}: {stored.detail}")
    checks = calibration_checks(CalibrationOutcome(result, stored, type_b))
    document["checks"] = [check.as_dict() for check in checks]
    document["verdict"] = c.verdict(checks)
    return document


def azimuth_summary(report: Mapping[str, Any]) -> dict[str, Any]:
    """A run's azimuth errors and the statistics its report already holds for them."""
    unit = report["units"][0]
    return {
        "run_id": report["run_id"],
        "verdict": report["verdict"],
        "errors_deg": accuracy_errors(unit["measurements"], "azimuth_deg"),
        **unit["statistics"]["azimuth_deg"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(prog="northbench calibrate", description=__doc__)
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
    print("calibration checks")
    print("\n".join(check_lines(document["checks"], detail=True)))


def calibrate_and_verify(args: argparse.Namespace, options: RunOptions) -> int:
    document: dict[str, Any] = {}

    def work(bench: Bench) -> None:
        document.update(calibrate(bench, args.write))
        write_calibration_json(bench.run_dir, document)

    report, run_dir = run_session("calibrate", options, work)
    from bench.db.store import open_results_db

    with open_results_db(options.results_db) as db:
        db.record_calibration(
            report["run_id"],
            document["serial"],
            {
                **document,
                "sigma": {"eta_deg": document["eta_sigma_deg"], "mu_deg": document["mu_sigma_deg"]},
                "crlb": {"eta_deg": document["eta_crlb_deg"], "mu_deg": document["mu_crlb_deg"]},
                "crc32": (document["written"] or {}).get("crc32"),
            },
            written=bool(document["written"]),
            checks=document["checks"],
        )
    # The data run measured the unit before calibration: its acceptance checks are kept for
    # the record (the "before" of --verify), they are not the calibration's verdict.
    print_run(
        "data run: acceptance checks of the unit before calibration (not the calibration's "
        "verdict)",
        report,
        run_dir,
    )
    print_calibration(document)
    if "refused" in document:
        print(f"eta not estimated: {document['refused']}", file=sys.stderr)
    verdicts = {"calibration": document["verdict"]}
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
