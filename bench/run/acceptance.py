"""The plan's acceptance decision applied to a unit's measurements.

`bench.decision` holds the rules, the blocks and the sequential test as pure functions of
errors; this module says which of a unit's measurements they judge (valid results at still
orientations, the latest per orientation, none taken after the unit was decided), in which
blocks the table visits the orientations, and turns a look into the unit's decision record.
The sequencer looks after each block; the verdict reads the record the looks left. A resumed
run looks again at the same blocks from the journaled measurements, so it walks the same path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any, TypeVar

from bench.decision.blocks import balanced_blocks
from bench.decision.rules import AccuracyLimits, RuleResult, guarded, simple
from bench.decision.sequential import PathEntry, SequentialDesign, decide
from bench.run.orientation_order import Attitude
from bench.run.records import MeasurementRecord

A = TypeVar("A", bound=Attitude)


def accuracy_limits(plan: Any) -> AccuracyLimits:
    return AccuracyLimits.from_plan(plan.limits)


def design_for(plan: Any, orientations: int) -> SequentialDesign:
    """The plan's `[decision]` as the sequential design over `orientations` still positions
    (the reachable list; with repeats, each repeat is another error of the series)."""
    section = plan.decision
    full = orientations * plan.repeats
    design = SequentialDesign(
        full_orientations=full,
        good_rms_ratio=section.good_rms_ratio,
        bad_rms_ratio=section.bad_rms_ratio,
        alpha=section.alpha,
        beta=section.beta,
        block_size=min(section.block_size * plan.repeats, full),
        min_orientations=min(section.min_orientations, full),
        rule=section.rule,
        confidence=section.confidence,
        mean_confidence=section.mean_confidence,
    )
    ratios = section.pass_rms_ratios
    if ratios is None or len(ratios) != len(design.looks()) - 1:
        # Boundaries designed for the plan's looks do not carry over to a shorter list (a
        # station without tilt axes): there the test is Wald's, whose risks hold for any.
        return design
    return replace(design, pass_rms_ratios=tuple(ratios))


def blocks_of(plan: Any, orientations: Sequence[A]) -> list[list[A]]:
    """The orientations as the table visits them: balanced blocks under a sequential plan
    (ValueError naming the tilt and heading if the list cannot be split), else one block."""
    if not plan.decision.sequential or not orientations:
        return [list(orientations)]
    return balanced_blocks(orientations, plan.decision.block_size)


def is_valid(measurement: MeasurementRecord) -> bool:
    return "VALID" in measurement.measured["flags"]


def table_moved(measurement: MeasurementRecord) -> bool:
    return bool(measurement.table_moved)


def at_orientation(measurements: Sequence[MeasurementRecord], index: int, repeat: int) -> list:
    return [
        m
        for m in measurements
        if m.step == "orientation" and m.orientation_index == index and m.repeat == repeat
    ]


def invalid_results(measurements: Sequence[MeasurementRecord]) -> list[MeasurementRecord]:
    """Results without VALID at a still orientation (a table that moved is not the unit's
    fault); a decided unit's extra results do not count."""
    return [
        m
        for m in measurements
        if m.step == "orientation" and not bool(m.extra) and not table_moved(m) and not is_valid(m)
    ]


def judged(measurements: Sequence[MeasurementRecord]) -> list[MeasurementRecord]:
    """The measurements the accuracy statistics use: per orientation and repeat the latest
    valid result taken while the table stood still, none of them extra."""
    latest: dict[tuple[int, int], MeasurementRecord] = {}
    for m in measurements:
        if m.step == "orientation" and not bool(m.extra) and not table_moved(m) and is_valid(m):
            latest[(m.orientation_index, m.repeat)] = m
    return list(latest.values())


def errors_of(
    measurements: Sequence[MeasurementRecord], orientations: set[int] | None = None
) -> list:
    """Azimuth errors of the judged measurements (of those orientation indices, if given)."""
    return [
        m.error["azimuth_deg"]
        for m in judged(measurements)
        if orientations is None or m.orientation_index in orientations
    ]


def rule_result(plan: Any, errors: Sequence[float], limits: AccuracyLimits) -> RuleResult:
    """The fixed-sample rule the plan declares, with its consumer's risk at the bad RMS."""
    bad = plan.decision.bad_rms_ratio * limits.rms_deg
    judge = guarded if plan.decision.rule == "guarded" else simple
    return judge(errors, limits, bad)


def look(
    plan: Any, design: SequentialDesign, errors: Sequence[float], last_block: bool
) -> PathEntry:
    """The look after a block. After the last block a unit still undecided (results lost to
    invalid ones leave its series short of the truncation) gets the fixed-sample rule."""
    limits = accuracy_limits(plan)
    entry = decide(errors, design, limits)
    if last_block and entry.decision == "continue":
        outcome = rule_result(plan, errors, design.rule_limits(limits)).outcome
        entry = replace(entry, decision=outcome, reason="truncation")
    return entry


def unit_path(
    plan: Any,
    design: SequentialDesign,
    measurements: Sequence[MeasurementRecord],
    blocks: Sequence[set[int]],
    last: bool,
) -> tuple[list[PathEntry], dict[str, Any] | None]:
    """A unit's looks after the blocks measured so far (their orientation indices), from its
    measurements alone, up to the first that decides; and what it stopped at, if it did.
    `last`: the final block is the plan's last. A fixed plan decides once, at its end."""
    path: list[PathEntry] = []
    indices: set[int] = set()
    for number, block in enumerate(blocks):
        indices |= block
        final = last and number == len(blocks) - 1
        if not (plan.decision.sequential or final):
            continue
        errors = errors_of(measurements, indices)
        invalid = [m for m in invalid_results(measurements) if m.orientation_index in indices]
        refused = len(invalid) > plan.limits.invalid_results
        if not errors:
            if refused or final:
                reason = "invalid_results" if refused else "no_valid_result"
                return path, {"after": 0, "reason": reason, "decision": "fail"}
            continue
        if not plan.decision.sequential:
            outcome = rule_result(plan, errors, accuracy_limits(plan)).outcome
            if refused:
                outcome, reason = "fail", "invalid_results"
            else:
                reason = "fixed_sample"
            return path, {"after": len(errors), "reason": reason, "decision": outcome}
        entry = look(plan, design, errors, final)
        if refused and entry.decision != "fail":
            entry = replace(entry, decision="fail", reason="invalid_results")
        path.append(entry)
        if entry.decision != "continue":
            return path, {
                "after": entry.orientations,
                "reason": entry.reason,
                "decision": entry.decision,
            }
    return path, None


def decided(decision: Mapping[str, Any] | None) -> bool:
    return bool(decision) and decision.get("stopped") is not None  # type: ignore[union-attr]


def _finite(entry: Mapping[str, Any]) -> dict[str, Any]:
    """JSON has no infinity: a bound one result cannot give (no spread) is null."""
    return {
        key: None if isinstance(value, float) and not math.isfinite(value) else value
        for key, value in entry.items()
    }


def decision_record(
    plan: Any,
    design: SequentialDesign,
    path: Sequence[PathEntry],
    stopped: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """The unit's `decision` in the report: the rule, the design, the path and why it stopped."""
    looks = design.rule_limits(accuracy_limits(plan))
    return {
        "rule": plan.decision.rule,
        "sequential": plan.decision.sequential,
        "design": {
            "full_orientations": design.full_orientations,
            "good_rms_deg": design.good_rms_ratio * plan.limits.azimuth_rms_deg,
            "bad_rms_deg": design.bad_rms_ratio * plan.limits.azimuth_rms_deg,
            "alpha": design.alpha,
            "beta": design.beta,
            "block_size": design.block_size,
            "min_orientations": design.min_orientations,
            "confidence": looks.confidence,
            "mean_confidence": looks.mean_bound_confidence,
            "pass_rms_ratios": list(design.pass_rms_ratios or []) or None,
        },
        "path": [_finite(entry.as_dict()) for entry in path],
        "stopped": dict(stopped) if stopped is not None else None,
    }
