"""Latitude range: a latitude the unit must refuse (NAK PARAM_RANGE), then the station's again."""

from __future__ import annotations

from typing import TYPE_CHECKING

from bench.run import checks as c
from bench.run.steps.base import CheckSpec, Judging, Step

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer, UnitSession


def run(seq: Sequencer) -> None:
    latitude = seq.plan.latitude_range.latitude_deg

    def probe(session: UnitSession) -> None:
        def probed() -> str:
            answer = session.driver.probe_latitude(latitude)
            session.driver.set_latitude(seq.latitude_deg)
            return answer

        answer, _ = seq.through_lost_operations(session, "latitude range", probed)
        seq.record("unit", slot=session.slot, fields={"latitude_range": answer})

    pending = [s for s in seq.sessions if seq.unit(s.slot).latitude_range is None]
    if pending:  # a resumed run keeps the answer it had
        seq.each_unit(probe, pending)


# A unit whose self-test failed still answers SET_LATITUDE: judged for it too.
CHECKS = (
    CheckSpec(
        "latitude_range",
        "",
        "==",
        None,
        "the answer to SET_LATITUDE outside -80..80",
        needs_measuring=False,
    ),
)


def judge(j: Judging) -> list[c.Check]:
    if j.unit.latitude_range is None:
        return [j.missing("latitude_range", "not measured")]
    return [
        c.check_expected(
            "latitude_range",
            j.unit.latitude_range,
            "PARAM_RANGE",
            "SET_LATITUDE out of range must be refused",
        )
    ]


STEP = Step("latitude_range", run, checks=CHECKS, judge=judge, section="latitude_range")
