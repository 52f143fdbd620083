"""Power-on: every unit powered (or RESET), identified, its self-test report and its first
north kept; the automatic result stands for the first orientation when it can."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from bench.instruments import OperationLost, PowerCame, UnitLost
from bench.orientation import Orientation
from bench.run import checks as c
from bench.run.steps.base import CheckSpec, Judging, Step
from protocol.messages import message_fields

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer, UnitSession


def run(seq: Sequencer) -> None:
    if all(seq.powered_on(s) for s in seq.sessions):
        return  # a resumed run keeps the power-on it measured
    first = first_orientation(seq.plan)
    # Where the table stood (orientation, read-back) when the units were powered.
    stood = (first, seq.move(first)) if first is not None else None
    booting = seq.switch_unit_power_on() if seq.power_control else {}
    try:
        seq.each_unit(lambda session: _power_on_unit(seq, session, booting, stood))
    except UnitLost as silent:
        if not seq.power_control:
            raise
        # A unit that powered itself off (30 idle minutes, A.5) answers nothing until
        # its power is cycled; every unit is being reset here, so the shared coil may go.
        booting = seq.cycle_unit_power(str(silent))
        seq.each_unit(
            lambda session: _power_on_unit(seq, session, booting, stood),
            [s for s in seq.sessions if not seq.powered_on(s)],
        )


def first_orientation(plan: Any) -> Orientation | None:
    """Where the table stands for the power-on: the first level orientation of the plan."""
    if "orientations" not in plan.steps:
        return None
    orientations = plan.orientation_list()
    level = [o for o in orientations if not o.tilted] or orientations
    return level[0] if level else None


def _power_on_unit(
    seq: Sequencer,
    session: UnitSession,
    booting: Mapping[int, PowerCame],
    stood: tuple[Orientation, dict[str, float]] | None,
) -> None:
    slot = session.slot
    powered = booting.get(slot)
    outcome, _ = seq.through_lost_operations(
        session,
        "power-on",
        lambda: session.driver.power_on(seq.latitude_deg, powered=powered),
        recover=False,
    )
    seq.note_boot(slot, outcome.hello.boot_id)
    seq.record(
        "unit",
        slot=slot,
        fields={
            "serial": outcome.info.serial,
            "firmware": outcome.info.firmware,
            "time_to_first_north_s": outcome.time_to_first_north_s,
            "first_north": outcome.auto_result,
            "capabilities": message_fields(outcome.info)["capabilities"],
            "self_test": {**seq.unit(slot).self_test, "power_on": outcome.self_test},
            "measuring": outcome.self_test is None or outcome.self_test["passed"],
        },
    )
    seq.observer.unit_identified(seq.elapsed(), slot, outcome.info.serial, outcome.info.firmware)
    seq.timeline(f"first north after {outcome.time_to_first_north_s} s", slot)
    _keep_automatic(seq, session, outcome.auto_result, stood)


def _keep_automatic(
    seq: Sequencer,
    session: UnitSession,
    result: dict[str, Any] | None,
    stood: tuple[Orientation, dict[str, float]] | None,
) -> None:
    """The automatic power-on result as the first orientation's measurement: the table
    stood there from before the RESET that began it. Only at the unit's own sample time
    (the automatic measurement's, ICD A.5), and only a VALID result of a unit that
    measures; if the unit is lost meanwhile, the orientation is measured as any other."""
    # Here, not at the top: the plan's model validates its steps against this registry.
    from bench.config.plan import UNIT_DEFAULT_SAMPLE_S
    from bench.run.sequencer import utc_now

    if stood is None or seq.plan.sample_s != UNIT_DEFAULT_SAMPLE_S:
        return
    if result is None or "VALID" not in result["flags"]:
        return
    if not seq.unit(session.slot).measuring:
        return
    orientation, table = stood
    started = utc_now()
    try:
        kept = session.driver.outcome_of(result)
    except OperationLost as lost:
        seq.record_loss(session, "automatic result", lost)
        seq.reestablish(session)
        return
    record = seq.evaluate(session, "orientation", orientation, 0, started, table, kept, 1)
    seq.store(session, record, kept, automatic=True)


CHECKS = (
    CheckSpec(
        "time_to_first_north_s",
        "s",
        "<=",
        "time_to_first_north_s",
        "RESET to the automatic VALID result, as the unit reports it",
    ),
)


def judge(j: Judging) -> list[c.Check]:
    unit, name = j.unit, "time_to_first_north_s"
    if unit.time_to_first_north_s is not None:
        return [
            c.check_limit(
                name, unit.time_to_first_north_s, j.plan.limits.time_to_first_north_s, "s"
            )
        ]
    if "AUTO_MEASURE" not in unit.capabilities:
        return [c.skipped(name, "the unit does not measure at power-on (capability b0 clear)")]
    flags = (unit.first_north or {}).get("flags")
    reason = f"automatic result not valid: {', '.join(flags)}" if flags else "no automatic result"
    return [j.missing(name, reason)]


STEP = Step("power_on", run, checks=CHECKS, judge=judge)
