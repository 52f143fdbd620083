"""The procedure on in-memory instruments: the one place `tests/procedure` builds a run.

A run here is what `northbench run` does between connecting and writing its outputs (the
session's header entry, the sequencer's steps, the verdict, the end entry), on a journal in a
temporary folder, with `bench.fakes` for the unit(s) and the table: no port, socket, emulator
or subprocess. Results are read from `RunState.report()`, the report's JSON dict. Only this
module knows how the procedure is constructed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench import model
from bench.config.loader import validate
from bench.config.plan import Plan
from bench.errors import RunAborted
from bench.fakes import FakeNorthFinder, FakeRateTable, TableConfig, UnitConfig
from bench.run import evaluate
from bench.run.checks import run_verdict
from bench.run.journal import Journal, JournaledState, read_journal
from bench.run.observer import RunObserver
from bench.run.records import HEADER_KEYS
from bench.run.sequencer import Sequencer, UnitSession, utc_now
from bench.run.session import describe_failure
from bench.run.state import RunState

SITE_LATITUDE_DEG = 45.0
# No fake waits; the sequencer's own pauses (settling, a power cycle) shrink to nothing.
TIME_SCALE = 1e6
RUN_ID = "procedure-test"

# A short acceptance plan: eight level headings (two balanced blocks of four), two tilted
# ones, every step, the shipped plan's limits and decision.
LEVEL_HEADINGS = (0, 90, 180, 270, 45, 135, 225, 315)
BASE_PLAN: dict[str, Any] = {
    "schema": "northbench.plan/1",
    "name": "procedure-test",
    "sample_s": 50,
    "settle_s": 0,
    "steps": ["power_on", "self_test", "latitude_range", "orientations", "motion", "tilt_alarm"],
    "orientations": [{"azimuth_deg": float(h)} for h in LEVEL_HEADINGS],
    "latitude_range": {"latitude_deg": 95.0},
    "motion": {"rate_dps": 5.0, "sample_s": 1},
    "tilt_alarm": {"azimuth_deg": 0.0, "pitch_deg": 20.0, "roll_deg": 0.0},
    "limits": {
        "azimuth_rms_deg": 0.1,
        "azimuth_max_abs_deg": 0.3,
        "azimuth_mean_deg": 0.05,
        "pitch_max_abs_deg": 0.05,
        "roll_max_abs_deg": 0.05,
        "time_to_first_north_s": 180.0,
        "firmware_arithmetic_deg": 0.001,
        "rms_confidence": 0.90,
    },
    "decision": {
        "rule": "guarded",
        "sequential": True,
        "block_size": 4,
        "min_orientations": 4,
        "invalid_retries": 1,
    },
}


def plan(**changes: Any) -> Plan:
    """BASE_PLAN with top-level keys replaced and sections (dicts) updated key by key."""
    data = dict(BASE_PLAN)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return validate("test plan", data, Plan)


def arw_for_azimuth_sigma(sigma_deg: float, sample_s: float = 50.0) -> float:
    """The ARW (deg/sqrt(h)) that gives a level unit an azimuth 1-sigma of `sigma_deg` at the
    site: a half-difference rate has sigma ARW * 60 / sqrt(2 sample_s) deg/h (two means of
    sample_s 1 Hz samples, halved) and a level unit turns a rate error e into e / (We cos
    phi) radians of azimuth."""
    rate_sigma_dph = math.radians(sigma_deg) * model.EARTH_RATE_DPH
    rate_sigma_dph *= math.cos(math.radians(SITE_LATITUDE_DEG))
    return rate_sigma_dph * math.sqrt(2 * sample_s) / 60.0


@dataclass
class Rig:
    """One run's parts: the plan, the fake table and units, the sequencer and its journal."""

    run_dir: Path
    plan: Plan
    table: FakeRateTable
    units: list[FakeNorthFinder]
    state: RunState
    facts: JournaledState
    sequencer: Sequencer
    resumed: bool

    def report(self) -> dict[str, Any]:
        return self.state.report()


def build(
    run_dir: Path,
    the_plan: Plan,
    units: Sequence[UnitConfig] = (UnitConfig(),),
    table: TableConfig | None = None,
    *,
    slot_offsets_deg: Sequence[float] | None = None,
    north_offset_deg: float = 0.0,
) -> Rig:
    """A run on fresh fakes; a run folder that holds a journal is resumed from it."""
    run_dir.mkdir(parents=True, exist_ok=True)
    resumed = (run_dir / "journal.jsonl").exists()
    state = RunState()
    if resumed:
        for entry in read_journal(run_dir):
            state.apply(entry)
    facts = JournaledState(Journal(run_dir), state)
    table = table or TableConfig()
    fake_table = FakeRateTable(table)
    offsets = list(slot_offsets_deg or [0.0] * len(units))
    fakes = [
        FakeNorthFinder(
            fake_table,
            SITE_LATITUDE_DEG,
            config,
            north_offset_deg=north_offset_deg,
            slot_offset_deg=offset,
            url=f"fake-unit-{slot}",
        )
        for slot, (config, offset) in enumerate(zip(units, offsets, strict=True))
    ]
    if not resumed:
        facts.record(
            "header",
            # Every key a header has (records.HEADER_KEYS); what no fake knows stays null.
            header={
                **dict.fromkeys(HEADER_KEYS),
                "run_id": RUN_ID,
                "command": "run",
                "started": utc_now(),
                "plan": {"name": the_plan.name},
            },
            units=[{"slot": slot, "port": fake.url} for slot, fake in enumerate(fakes)],
        )
    sessions = [
        UnitSession(slot, fake, evaluate.Geometry(north_offset_deg, offset))
        for slot, (fake, offset) in enumerate(zip(fakes, offsets, strict=True))
    ]
    sequencer = Sequencer(
        plan=the_plan,
        table=fake_table,
        sessions=sessions,
        facts=facts,
        observer=RunObserver(),
        spec=the_plan.unit_spec,
        latitude_deg=SITE_LATITUDE_DEG,
        time_scale=TIME_SCALE,
        power_control=table.power_control,
        started=time.monotonic(),
    )
    fake_table.connect()
    return Rig(run_dir, the_plan, fake_table, fakes, state, facts, sequencer, resumed)


def run(rig: Rig) -> dict[str, Any]:
    """The run's work as `northbench run` does it: (a resumed run meets its units again)
    the steps, the verdict; on an abort the table stopped and the checks judged as ended
    early; then the end entry. Returns the report."""
    sequencer = rig.sequencer
    failure: RunAborted | None = None
    try:
        if rig.resumed:
            sequencer.reestablish_all()
        sequencer.run()
        sequencer.judge()
    except RunAborted as exc:
        failure = exc
    finally:
        rig.table.stop()
        sequencer.close()
    error = None if failure is None else describe_failure(failure)
    if failure is not None:
        sequencer.judge(ended_early=error)
    verdicts = [unit.verdict for unit in rig.state.units.values()]
    rig.facts.record(
        "end",
        verdict=run_verdict(verdicts) if failure is None else "error",
        finished=utc_now(),
        wall_s=0.0,
        error=error,
        complete=failure is None,
    )
    rig.facts.journal.close()
    return rig.report()


def run_plan(run_dir: Path, the_plan: Plan, *units: UnitConfig, **build_options: Any) -> Rig:
    """Build and run; the rig (its fakes, and the report through `report()`) for the test."""
    rig = build(run_dir, the_plan, units or (UnitConfig(),), **build_options)
    run(rig)
    return rig


# ---------------------------------------------------------------------- reading a report


def unit_report(report: dict[str, Any], slot: int = 0) -> dict[str, Any]:
    return next(unit for unit in report["units"] if unit["slot"] == slot)


def check(report: dict[str, Any], name: str, slot: int = 0) -> dict[str, Any]:
    return next(c for c in unit_report(report, slot)["checks"] if c["name"] == name)


def orientation_records(report: dict[str, Any], slot: int = 0) -> list[dict[str, Any]]:
    return [m for m in unit_report(report, slot)["measurements"] if m["step"] == "orientation"]


def place(record: dict[str, Any]) -> tuple[str, tuple[float, ...], int]:
    """Where a measurement was made: its step, the commanded angles and the repeat (the
    report's documented fields; the plans here have no orientation twice)."""
    angles = record["orientation"]
    return record["step"], tuple(angles[key] for key in sorted(angles)), record["repeat"]


def event_kinds(report: dict[str, Any], slot: int = 0) -> list[str]:
    return [event["kind"] for event in unit_report(report, slot)["events"]]
