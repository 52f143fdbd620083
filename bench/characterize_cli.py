"""`northbench characterize [PLAN] [options]`: the gyros' and accelerometers' noise from the
Allan deviation of the unit's own 1 Hz samples.

The characterisation plan is run like any plan (same connection, journal and report): the
table level and still at one heading, several long measurements. Every 1 Hz sample the unit
keeps (GET_SAMPLES) is appended to `samples.jsonl` as it arrives; then `bench.characterization`
pools the records, fits the noise terms and reads them off; the plan's `[characterization]`
limits become checks in the unit's verdict. `characterization.json` and
`characterization.html` (the log-log plots) go to the run folder, one row per channel to the
results database, and the azimuth noise floor the noise predicts for the acceptance plan is
put beside the scatter of the unit's latest acceptance run in that database.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import characterization as ch
from bench.config.plan import CharacterizationLimits, load_plan
from bench.defaults import FIXTURES
from bench.errors import BadInput, RunAborted
from bench.run import checks as c
from bench.run.cli_options import (
    DEFAULT_PLAN,
    CommandParser,
    add_station_options,
    finish,
    options_from,
)
from bench.run.observer import ObserverGroup, Record, RunObserver
from bench.run.records import MeasurementRecord
from bench.run.session import Bench, RunOptions, resolved_station, run_session

CHARACTERIZATION_PLAN = FIXTURES / "plans" / "characterization.toml"
SAMPLES_FILE = "samples.jsonl"
DOCUMENT = "characterization.json"
PAGE = "characterization.html"


class SampleJournal(RunObserver):
    """Each position's 1 Hz samples, durable in the run folder as they arrive, and kept."""

    def __init__(self, path: Path):
        self._file = path.open("a", encoding="utf-8")
        self.records: list[list[Record]] = []

    def samples(self, slot: int, result_id: int, position: int, samples: Sequence[Record]) -> None:
        line = {"slot": slot, "result_id": result_id, "position": position, "samples": samples}
        self._file.write(json.dumps(line, allow_nan=False, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.records.append(list(samples))

    def close(self) -> None:
        self._file.close()


def noise_checks(
    channels: Mapping[str, Mapping[str, Any]], limits: CharacterizationLimits
) -> list[c.Check]:
    """A check per channel and term with a limit in the plan; `marginal` when the term's
    upper 68 % bound passes the limit but the estimate does not."""
    declared = (
        (ch.GYROS, "arw_dpsh", "arw_ci_dpsh", limits.arw_dpsh, "deg/sqrt(h)"),
        (ch.GYROS, "bias_instability_dph", "bias_instability_ci_dph",
         limits.bias_instability_dph, "deg/h"),
        (("accel_x", "accel_y"), "white_noise_g", "white_noise_ci_g",
         limits.accel_white_noise_g, "g"),
        (("accel_x", "accel_y"), "bias_instability_g", "bias_instability_ci_g",
         limits.accel_bias_instability_g, "g"),
    )  # fmt: skip
    found: list[c.Check] = []
    for names, key, ci_key, limit, unit in declared:
        for name in names:
            check_name = f"{name}_{key}"
            if limit is None:
                found.append(c.skipped(check_name, "no limit in the plan"))
                continue
            low, high = channels[name][ci_key]
            found.append(
                c.check_limit(
                    check_name,
                    channels[name][key],
                    limit,
                    unit,
                    upper_bound=high,
                    detail=f"68 % interval {low:.4g} .. {high:.4g} {unit}",
                )
            )
    return found


def temperature(records: Sequence[MeasurementRecord]) -> dict[str, float | None]:
    """The unit's temperature over the record (RAW's per-position temperature)."""
    values = [p["temperature_c"] for r in records for p in r.raw or []]
    if not values:
        return {"min_c": None, "max_c": None, "mean_c": None}
    return {"min_c": min(values), "max_c": max(values), "mean_c": float(np.mean(values))}


def characterize(bench: Bench, acceptance_plan: Path) -> dict[str, Any]:
    """Run the plan, keeping every sample; returns characterization.json's content."""
    plan = bench.plan
    assert plan.characterization is not None  # checked before the run began
    sequencer = bench.sequencer
    journal = SampleJournal(bench.run_dir / SAMPLES_FILE)
    sequencer.observer = ObserverGroup([sequencer.observer, journal])
    try:
        sequencer.run()
    finally:
        journal.close()
    session = sequencer.sessions[0]
    unit = sequencer.unit(session.slot)
    if not journal.records:
        raise RunAborted("characterize: the unit gave no 1 Hz samples (GET_SAMPLES)")
    channels = ch.characterize_channels(journal.records)
    checks = noise_checks(channels, plan.characterization.limits)
    sequencer.added_checks[session.slot] = checks
    measured = [m for m in unit.measurements if m.step == "orientation" and m.raw]
    floor = ch.azimuth_floor(
        channels, plan.characterization.acceptance_sample_s, bench.station.latitude_deg
    )
    document = {
        "serial": unit.serial,
        "run_id": sequencer.state.header["run_id"],
        "plan": {"name": plan.name, "sha256": plan.sha256, "sample_s": plan.sample_s},
        "records": len(journal.records),
        "record_s": sum(len(r) for r in journal.records),
        "temperature": temperature(measured),
        **channels,
        "azimuth_floor": {**floor, "acceptance_plan": load_plan(acceptance_plan).name},
        "checks": [check.as_dict() for check in checks],
    }
    (bench.run_dir / DOCUMENT).write_text(json.dumps(document, indent=2) + "\n")
    return document


def acceptance_scatter(db: Any, serial: str, plan_name: str) -> dict[str, Any] | None:
    """The unit's latest acceptance run in the database: its azimuth errors' scatter."""
    found = db.latest_azimuth_errors(serial, plan_name)
    if found is None:
        return None
    run_id, errors = found
    values = np.asarray(errors)
    return {
        "run_id": run_id,
        "n": int(values.size),
        "std_deg": float(values.std(ddof=1)) if values.size > 1 else None,
        "rms_deg": float(np.sqrt(np.mean(values**2))),
    }


def main(argv: list[str] | None = None) -> int:
    parser = CommandParser(prog="northbench characterize", description=__doc__)
    parser.add_argument("plan", nargs="?", type=Path, default=CHARACTERIZATION_PLAN)
    parser.add_argument(
        "--acceptance-plan",
        type=Path,
        default=DEFAULT_PLAN,
        help="the plan whose azimuth noise floor is predicted and whose runs are compared",
    )
    add_station_options(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    options: RunOptions = options_from(args, args.plan)
    station = resolved_station(options)
    if options.units > 1 or len(station.units) > 1:
        raise BadInput("--units: one unit at a time (the station must have one unit)")
    # Bad input before the table moves.
    section = load_plan(args.plan).characterization
    if section is None:
        raise BadInput(f"{args.plan}: characterization: section missing (limits, sample time)")
    load_plan(args.acceptance_plan)
    document: dict[str, Any] = {}

    def work(bench: Bench) -> None:
        document.update(characterize(bench, args.acceptance_plan))

    report, run_dir = run_session("characterize", options, work)
    from bench.db.store import open_results_db

    serial = document["serial"]
    with open_results_db(options.results_db) as db:
        document["azimuth_floor"]["acceptance_run"] = acceptance_scatter(
            db, serial, document["azimuth_floor"]["acceptance_plan"]
        )
        for name in ch.CHANNELS:
            row = {**document[name], "temperature_c": document["temperature"]["mean_c"]}
            db.record_characterization(report["run_id"], serial, name, row)
    unit = report["units"][0]
    document["verdict"] = unit["verdict"]
    (run_dir / DOCUMENT).write_text(json.dumps(document, indent=2) + "\n")
    from bench.report.characterization_html import write_characterization_html

    write_characterization_html(document, section.limits.model_dump(), run_dir / PAGE)
    for name in ch.GYROS:
        gyro = document[name]
        print(
            f"{name}: ARW {gyro['arw_dpsh']:.4g} deg/sqrt(h) "
            f"[{gyro['arw_ci_dpsh'][0]:.4g}, {gyro['arw_ci_dpsh'][1]:.4g}], "
            f"bias instability {gyro['bias_instability_dph']:.4g} deg/h"
        )
    floor = document["azimuth_floor"]
    print(
        f"azimuth noise floor at {floor['sample_s']:g} s per position: "
        f"{floor['total_deg']:.4f} deg (ARW {floor['arw_deg']:.4f}, "
        f"bias instability {floor['bias_instability_deg']:.4f})"
    )
    return finish(report, run_dir)
