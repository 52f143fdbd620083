"""Orientations: the plan's list block by block, every unit measuring at each; the accuracy
checks (the plan's decision rule on the judged errors) and the results' own checks."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from bench.decision.rules import RuleResult
from bench.decision.sequential import SequentialDesign
from bench.errors import RunAborted
from bench.orientation import Orientation
from bench.run import acceptance
from bench.run import checks as c
from bench.run.orientation_order import travel_order
from bench.run.steps.base import CheckSpec, Judging, Step, limit_check

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer, UnitSession
    from bench.run.state import UnitState

# Passes at one orientation whose table moved before the run gives up on the table.
TABLE_MOVED_ATTEMPTS = 3


def run(seq: Sequencer) -> None:
    """The orientations block by block (balanced blocks under a sequential plan), a look
    at every undecided unit after each; the batch ends once every unit is decided."""
    plan = seq.plan
    orientations = plan.orientation_list()
    if not seq.table_can_tilt():
        for o in orientations:
            if o.tilted:
                seq.skip(f"orientation {o.index} {o.as_dict()}", "the table has no tilt axes")
        orientations = [o for o in orientations if not o.tilted]
    blocks = acceptance.blocks_of(plan, orientations)
    design = acceptance.design_for(plan, len(orientations))
    for number in range(len(blocks)):
        visited: list[Orientation] = []
        for orientation in travel_order(blocks[number], seq.table_attitude()):
            for repeat in range(plan.repeats):
                measure_orientation(seq, orientation, repeat)
            visited.append(orientation)
            if plan.decision.sequential and len(visited) < len(blocks[number]):
                # A max error beyond its limit fails at once, without the block's end.
                look(seq, design, [*blocks[:number], visited], last=False, beyond_max=True)
            if all_decided(seq):
                return
        look(seq, design, blocks[: number + 1], last=number == len(blocks) - 1)
        if all_decided(seq):
            return


def all_decided(seq: Sequencer) -> bool:
    return all(acceptance.decided(seq.unit(s.slot).decision) for s in seq.active())


def measure_orientation(seq: Sequencer, orientation: Orientation, repeat: int) -> None:
    """Every unit that still needs a result here, until each has a valid one or its
    retries are spent; a pass whose table moved is repeated for every unit in it."""
    forced: list[UnitSession] = []
    moved_passes = 0
    while True:
        pending = [s for s in seq.active() if s in forced or _needs(seq, s, orientation, repeat)]
        if not pending:
            return
        records = seq.measure_all(pending, "orientation", orientation, repeat, seq.plan.sample_s)
        forced = []
        if any(acceptance.table_moved(record) for record in records):
            moved_passes += 1
            if moved_passes == TABLE_MOVED_ATTEMPTS:
                raise RunAborted(
                    f"{seq.table.url}: the table moved during {moved_passes} measurements "
                    f"in a row at orientation {orientation.index} {orientation.as_dict()}"
                )
            seq.timeline(f"table moved during orientation {orientation.index}: repeated")
            forced = pending


def _needs(seq: Sequencer, session: UnitSession, orientation: Orientation, repeat: int) -> bool:
    """What a resumed run (or a retry) still has to measure here for this unit."""
    unit = seq.unit(session.slot)
    done = acceptance.at_orientation(unit.measurements, orientation.index, repeat)
    if acceptance.decided(unit.decision):
        return not done  # a decided unit's results are extra: no retries for them
    still = [m for m in done if not acceptance.table_moved(m)]
    if any(acceptance.is_valid(m) for m in still):
        return False
    return len(still) <= seq.plan.decision.invalid_retries


def look(
    seq: Sequencer,
    design: SequentialDesign,
    blocks: Sequence[Sequence[Orientation]],
    last: bool,
    *,
    beyond_max: bool = False,
) -> None:
    """Each undecided unit's decision after the blocks measured so far, recomputed from
    its measurements look by look (a resumed run walks the same path). `beyond_max`:
    inside a block, only for units with an error beyond the max limit (they fail)."""
    plan = seq.plan
    limit = plan.limits.azimuth_max_abs_deg
    for session in seq.active():
        unit = seq.unit(session.slot)
        if acceptance.decided(unit.decision):
            continue
        errors = acceptance.errors_of(unit.measurements)
        if beyond_max and not any(abs(error) > limit for error in errors):
            continue
        path, stopped = acceptance.unit_path(
            plan, design, unit.measurements, [{o.index for o in b} for b in blocks], last
        )
        record = acceptance.decision_record(plan, design, path, stopped)
        seq.record("unit", slot=session.slot, fields={"decision": record})
        if stopped is not None:
            seq.timeline(
                f"decided {stopped['decision']} after {stopped['after']} orientations: "
                f"{stopped['reason']}",
                session.slot,
            )


# ------------------------------------------------------------------ checks

_BOUND = "the plan's rule: guarded, an upper confidence bound beyond the limit"


def _max_abs(key: str) -> Callable[[Judging], float | None]:
    return lambda j: j.statistics[key]["max_abs"]


def _firmware_gap(j: Judging) -> float | None:
    gaps = [
        m.error["firmware_arithmetic_deg"]
        for m in j.unit.measurements
        if m.error["firmware_arithmetic_deg"] is not None
    ]
    return max(gaps) if gaps else None


def _latitude_gap(j: Judging) -> float:
    used = [m.measured["latitude_deg"] for m in acceptance.judged(j.unit.measurements)]
    return max(abs(value - j.latitude_deg) for value in used)


CHECKS = (
    CheckSpec(
        "azimuth_rms_deg", "deg", "<=", "azimuth_rms_deg", "RMS of the azimuth errors", _BOUND
    ),
    CheckSpec(
        "azimuth_max_abs_deg", "deg", "<=", "azimuth_max_abs_deg", "largest |azimuth error|", _BOUND
    ),
    CheckSpec("azimuth_mean_deg", "deg", "abs<=", "azimuth_mean_deg", "mean azimuth error", _BOUND),
    CheckSpec(
        "pitch_max_abs_deg",
        "deg",
        "<=",
        "pitch_max_abs_deg",
        "largest |pitch error|",
        value=_max_abs("pitch_deg"),
    ),
    CheckSpec(
        "roll_max_abs_deg",
        "deg",
        "<=",
        "roll_max_abs_deg",
        "largest |roll error|",
        value=_max_abs("roll_deg"),
    ),
    CheckSpec(
        "firmware_arithmetic_deg",
        "deg",
        "<=",
        "firmware_arithmetic_deg",
        "largest gap between the unit's answer and ICD part C recomputed from its RAW",
        value=_firmware_gap,
        detail=lambda j: "unit's answer against ICD part C recomputed from its RAW",
    ),
    CheckSpec(
        "valid_results",
        "results",
        "<=",
        "invalid_results",
        "orientation results without VALID at a still table",
    ),
    CheckSpec(
        "latitude_used_deg",
        "deg",
        "<=",
        "latitude_used_deg",
        "largest gap between a judged RESULT's latitude and the station's",
        value=_latitude_gap,
        detail=lambda j: f"RESULT latitude against the station's {j.latitude_deg:g} deg",
    ),
)
ACCURACY_CHECKS = tuple(spec.name for spec in CHECKS)

# Why a sequential look failed a check whose estimate alone is within its limit.
_SEQUENTIAL_FAILS = {
    "rms_bad": ("azimuth_rms_deg", "sum of squares at or beyond the SPRT's fail boundary"),
    "mean_bad": ("azimuth_mean_deg", "|mean| proven beyond its limit"),
}


def _rule_detail(result: RuleResult, bound: float | None, confidence: float) -> str:
    if result.rule == "guarded":
        shown = f", {confidence:.0%} upper bound {bound:.4f} deg" if bound is not None else ""
        return f"n={result.n}, guarded{shown}"
    risk = result.consumer_risk or 0.0
    at = result.consumer_risk_at_rms_deg or 0.0
    return f"n={result.n}, simple: consumer's risk {risk:.1%} at true RMS {at:g} deg"


def azimuth_checks(plan: Any, unit: UnitState) -> list[c.Check]:
    """The three azimuth accuracy checks from the plan's rule (bench.decision.rules) on the
    judged errors; under a sequential plan at the confidence of its looks, and a look that
    failed the unit on its sum of squares or its mean fails that check."""
    limits = acceptance.accuracy_limits(plan)
    errors = acceptance.errors_of(unit.measurements)
    stopped = (unit.decision or {}).get("stopped") or {}
    if plan.decision.sequential:
        # The design's confidence does not depend on the list's length: the plan's will do
        # for a unit not yet looked at (a run that ended early).
        limits = acceptance.design_for(plan, len(plan.orientation_list())).rule_limits(limits)
    result = acceptance.rule_result(plan, errors, limits)
    failed = _SEQUENTIAL_FAILS.get(stopped.get("reason", ""))
    checks = []
    for decision in result.checks:
        outcome, detail = (
            decision.outcome,
            _rule_detail(result, decision.bound, limits.confidence),
        )
        if failed is not None and failed[0] == decision.name:
            outcome = "fail"
            detail = f"{detail}; sequential test after {stopped['after']}: {failed[1]}"
        mean = decision.name == "azimuth_mean_deg"
        checks.append(
            c.Check(
                decision.name,
                decision.estimate,
                decision.limit,
                "abs<=" if mean else "<=",
                "deg",
                outcome,  # type: ignore[arg-type]
                detail,
            )
        )
    return sorted(checks, key=lambda check: ACCURACY_CHECKS.index(check.name))


def _valid_results(unit: UnitState, limits: Any) -> c.Check:
    invalid = acceptance.invalid_results(unit.measurements)
    named = "; ".join(
        f"orientation {m.orientation_index}: {', '.join(m.measured['flags']) or 'no flag'}"
        for m in invalid
    )
    return c.check_limit(
        "valid_results",
        len(invalid),
        limits.invalid_results,
        "results",
        detail=f"without VALID at a still orientation: {named}" if invalid else "",
    )


def judge(j: Judging) -> list[c.Check]:
    """The rule's azimuth checks and the results' count need the rule and the records; the
    rest are plain limit checks, judged from their declarations."""
    unit, plan = j.unit, j.plan
    if j.statistics["azimuth_deg"]["n"] == 0:
        checks = [j.missing(name, "no valid orientation measurement") for name in ACCURACY_CHECKS]
        return [
            _valid_results(unit, plan.limits) if ch.name == "valid_results" else ch for ch in checks
        ]
    special = {check.name: check for check in azimuth_checks(plan, unit)}
    special["valid_results"] = _valid_results(unit, plan.limits)
    return [special.get(spec.name) or limit_check(spec, j) for spec in CHECKS]


STEP = Step(
    "orientations",
    run,
    measures=("orientation",),
    expected=lambda plan: len(plan.orientation_list()) * plan.repeats,
    checks=CHECKS,
    judge=judge,
    targets=lambda plan: [
        (f"orientation {index}", o) for index, o in enumerate(plan.orientation_list())
    ],
)
