"""The checks of the steps whose result must carry a flag instead of an azimuth."""

from __future__ import annotations

from bench.run import checks as c
from bench.run.steps.base import Judging


def flag_check(name: str, step: str, flag: str, j: Judging) -> c.Check:
    """`flag` shown, VALID not, no azimuth: in the last result the step stored."""
    if step in j.skipped:
        return c.skipped(name, j.skipped[step])
    found = [m for m in j.unit.measurements if m.step == step]
    if not found:
        return j.missing(name, "no result")
    measured = found[-1].measured
    flags = measured["flags"]
    shown = flag in flags and "VALID" not in flags and measured["azimuth_deg"] is None
    return c.check_expected(name, shown, True, f"flags: {', '.join(flags) or 'none'}")
