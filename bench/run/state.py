"""The state of a run, built only by applying journal entries.

Live runs and resumed runs go through the same `apply`, so a resumed report cannot differ
from what the live run would have written: the journal is the single source, the report
is a view of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from bench.report.schema import SCHEMA_ID
from bench.run.checks import Check
from bench.run.records import (
    MeasurementRecord,
    RecordError,
    RunRecord,
    UnitRecord,
    check_from_json,
    header_from_json,
    measurement_from_json,
    to_json,
)


@dataclass
class UnitState:
    slot: int
    port: str
    serial: str = ""
    firmware: str = ""
    capabilities: list[str] = field(default_factory=list)
    boot_ids: list[int] = field(default_factory=list)
    time_to_first_north_s: float | None = None
    first_north: dict[str, Any] | None = None
    latitude_range: str | None = None
    # False once a self-test failed: the unit then refuses MEASURE (SELF_TEST_FAILED).
    measuring: bool = True
    self_test: dict[str, Any] = field(default_factory=dict)
    calibration: dict[str, Any] | None = None
    measurements: list[MeasurementRecord] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    statistics: dict[str, Any] = field(default_factory=dict)
    # The acceptance decision: rule, design, the sequential path and why it stopped.
    decision: dict[str, Any] | None = None
    verdict: str = "incomplete"
    link: dict[str, Any] = field(default_factory=dict)

    def measured_keys(self) -> set[tuple[str, int, int]]:
        """(step, orientation index, repeat) of every measurement already done."""
        return {(m.step, m.orientation_index, m.repeat) for m in self.measurements}

    def set_fields(self, changed: Mapping[str, Any], where: str) -> None:
        """A journal `unit` entry's fields; a key that is not a field is an error at once."""
        for key, value in changed.items():
            if key not in _UNIT_FIELDS:
                raise RecordError(f"{where}: unknown unit field {key!r}")
            if key == "checks":
                value = [check_from_json(c, f"{where}.checks[{i}]") for i, c in enumerate(value)]
            setattr(self, key, value)

    def as_report(self) -> UnitRecord:
        """The unit's record as the report has it: its fields, lists frozen as tuples."""
        return UnitRecord(
            **{
                f.name: tuple(value) if isinstance(value, list) else value
                for f in fields(UnitRecord)
                for value in [getattr(self, f.name)]
            }
        )


# What a journal `unit` entry may set (slot and port come with the header).
_UNIT_FIELDS = frozenset(f.name for f in fields(UnitState)) - {"slot", "port"}


@dataclass
class RunState:
    header: dict[str, Any] = field(default_factory=dict)
    units: dict[int, UnitState] = field(default_factory=dict)
    timeline: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    verdict: str = "incomplete"
    finished: str | None = None
    wall_s: float = 0.0
    error: str | None = None
    complete: bool = False
    # Operator prompts: each one asked, with its answer (button, operator, by, answered).
    prompts: list[dict[str, Any]] = field(default_factory=list)

    def apply(self, entry: Mapping[str, Any]) -> None:
        """One journal entry into the state (see `Journal.append` calls in the sequencer)."""
        kind = entry["kind"]
        if kind == "header":
            self.header = header_from_json(entry["header"], "journal header")
            for unit in entry["units"]:
                self.units.setdefault(unit["slot"], UnitState(unit["slot"], unit["port"]))
        elif kind == "unit":
            self.units[entry["slot"]].set_fields(entry["fields"], f"slot {entry['slot']}")
        elif kind == "boot":
            self.units[entry["slot"]].boot_ids.append(entry["boot_id"])
        elif kind == "measurement":
            # Live entries carry the record, journalled ones its JSON: both are read strictly,
            # so a live run's state is the one its journal rebuilds.
            where = f"slot {entry['slot']} measurement"
            record = measurement_from_json(to_json(entry["record"]), where)
            self.units[entry["slot"]].measurements.append(record)
        elif kind == "event":
            self.units[entry["slot"]].events.append(dict(entry["event"]))
        elif kind == "timeline":
            self.timeline.append(dict(entry["entry"]))
        elif kind == "skipped":
            if entry["item"] not in self.skipped:
                self.skipped.append(dict(entry["item"]))
        elif kind == "prompt":
            # A prompt asked again (the run was interrupted while it was open) is one prompt.
            self.prompts = [p for p in self.prompts if p["id"] != entry["prompt"]["id"]]
            self.prompts.append(
                {**entry["prompt"], "asked": entry["asked"], "button": None, "operator": None}
            )
        elif kind == "answer":
            for prompt in self.prompts:
                if prompt["id"] == entry["prompt"]:
                    prompt.update(
                        button=entry["button"],
                        operator=entry["operator"],
                        by=entry["by"],
                        answered=entry["answered"],
                    )
        elif kind == "process":
            pass  # which process runs the run now: for the operator station, not the report
        elif kind == "end":
            self.verdict = entry["verdict"]
            self.finished = entry["finished"]
            self.wall_s = entry["wall_s"]
            self.error = entry["error"]
            self.complete = entry["complete"]
        else:
            raise ValueError(f"unknown journal entry kind {kind!r}")

    def record(self) -> RunRecord:
        """The run record (report.json as a type); the header must have been applied."""
        return RunRecord(
            schema=SCHEMA_ID,
            **self.header,
            verdict=self.verdict,
            complete=self.complete,
            finished=self.finished,
            wall_s=self.wall_s,
            error=self.error,
            skipped=tuple(self.skipped),
            prompts=tuple(self.prompts),
            units=tuple(self.units[slot].as_report() for slot in sorted(self.units)),
            timeline=tuple(self.timeline),
        )

    def report(self) -> dict[str, Any]:
        """report.json's JSON."""
        return to_json(self.record())
