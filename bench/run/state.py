"""The state of a run, built only by applying journal entries.

Live runs and resumed runs go through the same `apply`, so a resumed report cannot differ
from what the live run would have written: the journal is the single source, the report
is a view of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from bench.report.schema import SCHEMA_ID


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
    measurements: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    checks: list[dict[str, Any]] = field(default_factory=list)
    statistics: dict[str, Any] = field(default_factory=dict)
    verdict: str = "incomplete"
    link: dict[str, Any] = field(default_factory=dict)

    def measured_keys(self) -> set[tuple[str, int, int]]:
        """(step, orientation index, repeat) of every measurement already done."""
        return {(m["step"], m["orientation_index"], m["repeat"]) for m in self.measurements}

    def as_report(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "port": self.port,
            "serial": self.serial,
            "firmware": self.firmware,
            "capabilities": self.capabilities,
            "boot_ids": self.boot_ids,
            "verdict": self.verdict,
            "time_to_first_north_s": self.time_to_first_north_s,
            "first_north": self.first_north,
            "latitude_range": self.latitude_range,
            "measuring": self.measuring,
            "self_test": self.self_test,
            "calibration": self.calibration,
            "measurements": self.measurements,
            "statistics": self.statistics,
            "checks": self.checks,
            "events": self.events,
            "link": self.link,
        }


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
            self.header = dict(entry["header"])
            for unit in entry["units"]:
                self.units.setdefault(unit["slot"], UnitState(unit["slot"], unit["port"]))
        elif kind == "unit":
            unit = self.units[entry["slot"]]
            for key, value in entry["fields"].items():
                setattr(unit, key, value)
        elif kind == "boot":
            self.units[entry["slot"]].boot_ids.append(entry["boot_id"])
        elif kind == "measurement":
            self.units[entry["slot"]].measurements.append(dict(entry["record"]))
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

    def report(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA_ID,
            **self.header,
            "verdict": self.verdict,
            "complete": self.complete,
            "finished": self.finished,
            "wall_s": self.wall_s,
            "error": self.error,
            "skipped": self.skipped,
            "prompts": self.prompts,
            "units": [self.units[slot].as_report() for slot in sorted(self.units)],
            "timeline": self.timeline,
        }
