"""What a step is: its name, what it does, what it measures, what it contributes to the verdict.

A step module declares one `Step`; the registry (`bench.run.steps`) lists them. The sequencer
runs a step by handing it itself (`Sequencer`: the journal, the table, the units, the
measurement and recovery bookkeeping), so a step says only what is particular to it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from bench.run import checks as c

if TYPE_CHECKING:
    from bench.run.sequencer import Sequencer
    from bench.run.state import UnitState

Missing = Callable[[str, str], c.Check]


@dataclass(frozen=True)
class CheckSpec:
    """One check, declared once: what it judges and against which limit.

    `limit_key` names the field of the plan's `Limits` that holds its limit (None: the check
    expects a behaviour, not a number under a limit); `statistic` says what value is judged;
    `marginal` how a pass that is not proven is told (most never are); `needs_measuring`:
    skipped for a unit whose self-test failed (it refuses MEASURE)."""

    name: str
    unit: str
    comparison: Literal["<=", "abs<=", "=="]
    limit_key: str | None
    statistic: str
    marginal: str = "never"
    needs_measuring: bool = True
    # A plain limit check is judged from these alone (`limit_check`): the value judged, and
    # the detail shown beside it.
    value: Callable[[Judging], float | None] | None = None
    detail: Callable[[Judging], str] = lambda j: ""


@dataclass(frozen=True)
class Judging:
    """What a step's checks are judged from, for one unit."""

    unit: UnitState
    statistics: Mapping[str, Mapping[str, Any]]
    plan: Any
    latitude_deg: float
    # Steps the station could not run, with the reason (the sequencer's `skip`).
    skipped: Mapping[str, str]
    missing: Missing


def limit_check(spec: CheckSpec, j: Judging) -> c.Check:
    """A plain limit check: its `value` against the plan's limit named by `limit_key`."""
    assert spec.value is not None and spec.limit_key is not None
    return c.check_limit(
        spec.name,
        spec.value(j),  # type: ignore[arg-type]  # None: the unit gave nothing (a fail)
        getattr(j.plan.limits, spec.limit_key),
        spec.unit,
        absolute=spec.comparison == "abs<=",
        detail=spec.detail(j),
    )


@dataclass(frozen=True)
class Step:
    """One step of a procedure.

    `run` does it (a resumed run's step does only what its journal does not hold yet);
    `measures` are the `step` values of the measurement records it stores; `expected` how
    many measurements it makes per unit under a plan (the progress total); `checks` what it
    contributes to a unit's verdict and `judge` how they are judged (in `checks`' order);
    `targets` the attitudes it sends the table to, named for an error (preflight checks them
    against the table's travel); `section`: the plan section of the step's own name it needs;
    `in_plan`: a plan may name it
    (the calibration's steps are added by `northbench calibrate`); `judged_always`: its checks
    are judged even when the plan does not name it (the self-test's reports come from the
    power-on too)."""

    name: str
    run: Callable[[Sequencer], None]
    measures: tuple[str, ...] = ()
    expected: Callable[[Any], int] = lambda plan: 0
    checks: tuple[CheckSpec, ...] = ()
    judge: Callable[[Judging], list[c.Check]] | None = None
    targets: Callable[[Any], list[tuple[str, Any]]] = lambda plan: []
    section: str | None = None
    in_plan: bool = True
    judged_always: bool = False
