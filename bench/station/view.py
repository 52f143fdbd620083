"""What the page shows of a run, slot by slot: plain values computed from the run's state.

Every string here may come from a device or an operator; the templates escape it.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from typing import Any

from markupsafe import Markup

from bench.report.html import plot_row
from bench.report.svg import BandPoint, band_scatter
from bench.run.checks import shown_verdict
from bench.run.records import MeasurementRecord
from bench.station.runs import FollowedRun, open_prompt

# A verdict the unit got, and the word the page shows it in (the console's and the report's:
# `marginal` is NOT PROVEN, not accepted under the guarded rule).
VERDICT_WORDS = {v: shown_verdict(v) for v in ("pass", "marginal", "fail", "error")}
NOT_PASSED = ("fail", "error", "marginal")


def slot_views(run: FollowedRun | None, slots: list[int]) -> list[dict[str, Any]]:
    """One dict per slot of the station, in slot order; idle slots for no run."""
    return [slot_view(run, slot) for slot in slots]


def slot_view(run: FollowedRun | None, slot: int) -> dict[str, Any]:
    idle: dict[str, Any] = {
        "slot": slot,
        "state": "idle",
        "serial": "",
        "step": "",
        "position": "",
        "progress": 0.0,
        "time_left": "",
        "plot": None,
        "verdict": None,
        "verdict_word": "",
        "failed": [],
        "notes": [],
    }
    if run is None or slot not in run.state.units:
        return idle
    state = run.state
    unit = state.units[slot]
    status = run.status()
    done, total = len(unit.measurements), expected_measurements(run)
    orientation_done = sum(m.step == "orientation" for m in unit.measurements)
    orientation_total = orientations_in_plan(run)
    verdict = unit.verdict if (run.ended or unit.checks) and unit.verdict in VERDICT_WORDS else None
    cut_short = status in ("interrupted", "stopped")
    verdict_word = status.upper() if cut_short else VERDICT_WORDS.get(verdict or "", "")
    notes = [
        f"serial mismatch: {e['detail']}" for e in unit.events if e["kind"] == "serial_mismatch"
    ]
    if run.ended and state.error and not notes:
        notes.append(state.error)
    return {
        **idle,
        "state": "done" if status == "done" else status,
        "serial": unit.serial,
        "step": current_step(state.timeline) if not run.ended else "",
        "position": (
            f"orientation {min(orientation_done + 1, orientation_total)} of {orientation_total}"
            if orientation_total
            and not run.ended
            and current_step(state.timeline) == "orientations"
            else f"{orientation_done} of {orientation_total} orientations"
            if orientation_total
            else ""
        ),
        "progress": 1.0 if status == "done" else (done / total if total else 0.0),
        "time_left": "" if run.ended else time_left(run, unit.measurements, total - done),
        "plot": live_plot(slot, unit.measurements),
        "verdict": "interrupted" if cut_short else verdict,
        "verdict_word": verdict_word,
        # A run cut short has every check not measured: its reason is the note, not a list.
        "failed": []
        if cut_short
        else [f"{c.name} ({c.outcome})" for c in unit.checks if c.outcome in NOT_PASSED],
        "notes": notes,
    }


def run_view(run: FollowedRun | None) -> dict[str, Any]:
    if run is None:
        return {"run_id": "", "status": "idle", "plan": "", "prompt": None, "error": None}
    return {
        "run_id": run.run_id,
        "status": run.status(),
        "plan": run.state.header.get("plan", {}).get("name", ""),
        "operator": run.state.header.get("operator"),
        "prompt": open_prompt(run.state),
        "error": run.state.error,
    }


def current_step(timeline: list[Mapping[str, Any]]) -> str:
    """The plan step the run is in: the last `step NAME` of its timeline."""
    for entry in reversed(timeline):
        if entry.get("slot") is None and str(entry.get("what", "")).startswith("step "):
            return str(entry["what"])[5:].replace("_", " ")
    return "starting"


def orientations_in_plan(run: FollowedRun) -> int:
    plan = run.plan
    if plan is None or "orientations" not in plan.steps:
        return 0
    return len(plan.orientation_list()) * plan.repeats


def expected_measurements(run: FollowedRun) -> int:
    plan = run.plan
    if plan is None:
        return 0
    return orientations_in_plan(run) + sum(step in plan.steps for step in ("motion", "tilt_alarm"))


def time_left(run: FollowedRun, measurements: list[MeasurementRecord], remaining: int) -> str:
    """Remaining measurements at the pace measured so far (before the first: the plan's
    sample time at the station's time scale)."""
    if remaining <= 0:
        return ""
    if measurements:
        span = _seconds(measurements[-1].finished) - _seconds(measurements[0].started)
        per_measurement = span / len(measurements)
    else:
        plan = run.plan
        scale = run.state.header.get("station", {}).get("time_scale") or 1.0
        per_measurement = (2 * plan.sample_s + plan.settle_s) / scale if plan else 0.0
    left = round(per_measurement * remaining)
    return f"{left // 60} min {left % 60:02d} s left" if left >= 60 else f"{left} s left"


def _seconds(stamp: str) -> float:
    return dt.datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def live_plot(slot: int, measurements: list[MeasurementRecord]) -> Markup | None:
    """Azimuth error of each measurement so far, over its predicted band (the report's plot
    against the measurement's number instead of the heading)."""
    points = [
        BandPoint(float(number), row["error"], row["band"], row["label"])
        for number, row in enumerate(map(plot_row, measurements), start=1)
        if row is not None
    ]
    if not points:
        return None
    return band_scatter(
        points,
        title=f"Slot {slot}: azimuth error",
        x_label="measurement",
        y_label="error [deg]",
        x_range=(0.5, max(5.0, len(points) + 0.5)),
        x_ticks=list(range(1, max(5, len(points)) + 1)),
    )
