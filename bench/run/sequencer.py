"""The scripted run: the plan's steps (bench.run.steps) in order, and what they all use.

The sequencer owns the order of things and the promise that nothing is lost: every fact
goes to the journal (durable) before the next step starts, and whatever ends the run, the
table is stopped. Units on the table are driven concurrently, one thread each, and meet at
every orientation: the table moves only when every unit has stored its result.
"""

from __future__ import annotations

import concurrent.futures
import datetime as dt
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, TypeVar, cast

import numpy as np

from bench import model
from bench.angles import short_way
from bench.errors import RunAborted
from bench.instruments import (
    HELLO_AFTER_BOOT_S,
    MeasurementOutcome,
    NorthFinderInstrument,
    OperationLost,
    PortReopened,
    PowerCame,
    RateTableInstrument,
    UnitLost,
    UnitRebooted,
)
from bench.orientation import Orientation
from bench.run import acceptance, evaluate
from bench.run import steps as registry
from bench.run.checks import Check, verdict
from bench.run.journal import JournaledState
from bench.run.observer import RunObserver
from bench.run.records import MeasurementRecord
from bench.run.state import UnitState
from bench.run.verdict import unit_checks, unit_statistics
from protocol.messages import SENSOR_CHANNELS

T = TypeVar("T")

# Instrument seconds a unit stays unpowered when the bench cycles its power.
POWER_OFF_PAUSE_S = 2.0
# A unit that reboots, or whose port goes away, in the middle of a measurement or its power-on
# gets this many tries at it.
MEASUREMENT_ATTEMPTS = 3
# A table read back after a result this far (deg, any axis) from where it stood before moved
# during the measurement: the truth is unknown, the orientation is measured again.
TABLE_STILL_DEG = 0.001


def utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass
class UnitSession:
    """One unit on the table: its driver and where it sits."""

    slot: int
    driver: NorthFinderInstrument
    geometry: evaluate.Geometry
    # 1-sigma of how the unit's fixture seats it (deg): the calibration's type B on mu.
    seating_sigma_deg: float = 0.0


class Sequencer:
    """Runs a plan on a table with one or more units; every fact goes through `facts`."""

    def __init__(
        self,
        *,
        plan: Any,
        table: RateTableInstrument,
        sessions: Sequence[UnitSession],
        facts: JournaledState,
        observer: RunObserver,
        spec: model.UnitSpec,
        latitude_deg: float,
        time_scale: float,
        power_control: bool,
        started: float,
    ):
        self.plan = plan
        self.table = table
        self.sessions = list(sessions)
        # Durable first, then in memory: the journal is the truth a resume rebuilds from.
        self.record = facts.record
        self.state = facts.state
        self.observer = observer
        self.spec = spec
        self.latitude_deg = latitude_deg
        self.time_scale = time_scale
        self.power_control = power_control
        # The run's start (time.monotonic()): every time the run reports counts from it.
        self._t0 = started
        self._pool = ThreadPoolExecutor(max_workers=max(1, len(self.sessions)))
        # Checks a command judges beside the plan's own, per slot (characterize's noise
        # limits): they count in the unit's verdict like any other.
        self.added_checks: dict[int, list[Check]] = {}
        # Steps that ran but whose checks are not this run's verdict, with the reason (a
        # calibration's orientations are its data: the unit before it is calibrated).
        self.not_judged: dict[str, str] = {}
        # What a command's own steps produced for it (the calibration's estimate), by name.
        self.products: dict[str, Any] = {}
        # The table is read back from the units' threads after each result.
        self._table_lock = threading.Lock()

    # ------------------------------------------------------------------ bookkeeping

    def elapsed(self) -> float:
        return time.monotonic() - self._t0

    def timeline(self, what: str, slot: int | None = None) -> None:
        self.record(
            "timeline", entry={"t_wall_s": round(self.elapsed(), 4), "slot": slot, "what": what}
        )

    def unit_event(
        self, slot: int, kind: str, detail: str, level: str = "info", **numbers: float
    ) -> None:
        """A fact about one unit for the report's events; `numbers` go in beside the text."""
        now = self.elapsed()
        self.record(
            "event",
            slot=slot,
            event={
                "t_wall_s": round(now, 4),
                "kind": kind,
                "detail": detail,
                **numbers,
            },
        )
        self.observer.protocol_event(now, slot, level, f"{kind}: {detail}")

    def unit(self, slot: int) -> UnitState:
        return self.state.units[slot]

    def each_unit(
        self, work: Callable[[UnitSession], T], sessions: Sequence[UnitSession] | None = None
    ) -> list[T]:
        """Run `work` for every unit at once; the first failure is raised after all ended,
        so one unit's failure never cuts short another's measurement (nothing lost)."""
        chosen = self.sessions if sessions is None else sessions
        futures = [self._pool.submit(work, session) for session in chosen]
        concurrent.futures.wait(futures)
        return [future.result() for future in futures]

    def active(self) -> list[UnitSession]:
        """Units that can still measure: a failed self-test refuses MEASURE (SELF_TEST_FAILED)."""
        return [s for s in self.sessions if self.unit(s.slot).measuring]

    # ------------------------------------------------------------------ steps

    def run(self, steps: Sequence[str] | None = None) -> None:
        """The plan's steps (or `steps`), each from the registry, in order."""
        for name in self.plan.steps if steps is None else steps:
            self.timeline(f"step {name}")
            registry.step(name).run(self)

    # ------------------------------------------------------------------ pieces

    def table_can_tilt(self) -> bool:
        return self.table.has_axis("pitch") and self.table.has_axis("roll")

    def skip(self, what: str, reason: str) -> None:
        self.record("skipped", item={"what": what, "reason": reason})
        self.timeline(f"skipped {what}: {reason}")

    def table_attitude(self) -> dict[str, float]:
        return evaluate.angles(*self.table.read_attitude())

    def move(self, orientation: Orientation) -> dict[str, float]:
        table = evaluate.angles(
            *self.table.move_to(
                orientation.azimuth_deg, orientation.pitch_deg, orientation.roll_deg
            )
        )
        self.observer.table_moved(self.elapsed(), table)
        self.timeline("table at " + ", ".join(f"{table[key]:.3f}" for key in evaluate.ANGLE_KEYS))
        return table

    def settle(self) -> None:
        time.sleep(self.plan.settle_s / self.time_scale)

    def not_yet_measured(self, step: str) -> list[UnitSession]:
        return [
            s
            for s in self.active()
            if not any(m.step == step for m in self.unit(s.slot).measurements)
        ]

    def measure_all(
        self,
        sessions: Sequence[UnitSession],
        step: str,
        orientation: Orientation,
        repeat: int,
        sample_s: float,
    ) -> list[MeasurementRecord]:
        """Move, settle, and measure with every unit at once; all are stored before returning
        (their records are returned)."""
        table = self.move(orientation)
        self.settle()
        still_since = time.monotonic()  # the table stands here until every unit has measured
        return self.each_unit(
            lambda s: self.measure(
                s, step, orientation, repeat, sample_s, table, still_since=still_since
            ),
            sessions,
        )

    def measure(
        self,
        session: UnitSession,
        step: str,
        orientation: Orientation,
        repeat: int,
        sample_s: float,
        table: dict[str, float],
        *,
        still_since: float | None = None,
    ) -> MeasurementRecord:
        """One measurement of one unit, stored (and returned) before returning. With the
        table still (`still_since`) the table is read back after the result: a table that
        moved meanwhile is flagged `table_moved`. After a reboot it is
        repeated, or the unit's automatic measurement stands for it (see `reestablish`);
        `still_since`: host monotonic time since which the table stands still at `table`,
        None while it moves."""
        started = utc_now()
        outcome, attempts = self.through_lost_operations(
            session,
            step,
            lambda: session.driver.measure(round(sample_s * 1000)),
            still_since=still_since,
        )
        record = self.evaluate(
            session, step, orientation, repeat, started, table, outcome, attempts
        )
        return self.store(session, record, outcome, still=still_since is not None)

    def store(
        self,
        session: UnitSession,
        record: MeasurementRecord,
        outcome: MeasurementOutcome,
        *,
        still: bool = True,
        automatic: bool = False,
    ) -> MeasurementRecord:
        """A measurement's record (`evaluate`'s, of `outcome`), journalled and returned. With
        the table `still` it is read back after the result: a table that moved meanwhile is
        flagged `table_moved`. `automatic`: the unit's own power-on measurement stands for
        this one."""
        slot = session.slot
        if automatic:
            record = replace(record, automatic=True)
        if still:
            with self._table_lock:
                after = self.table_attitude()
            moved = table_moved(record.table, after)
            record = replace(record, table_after=after, table_moved=moved)
        self.record("measurement", slot=slot, record=record)
        if outcome.calibration != self.unit(slot).calibration:
            self.record("unit", slot=slot, fields={"calibration": outcome.calibration})
        self.observer.measurement(self.elapsed(), slot, record)
        for position, samples in enumerate(outcome.samples):
            if samples:
                self.observer.samples(slot, outcome.result["result_id"], position, samples)
        return record

    def through_lost_operations(
        self,
        session: UnitSession,
        what: str,
        operation: Callable[[], T],
        *,
        recover: bool = True,
        still_since: float | None = None,
    ) -> tuple[T, int]:
        """`operation` until it completes without the unit rebooting or its port going away
        in between; each loss and each recovery is an event. With `recover` the unit is
        re-established first (same serial, latitude, READY); power-on needs none, it RESETs.
        For a measurement (`still_since` given, see `reestablish`) the unit's automatic
        measurement after a reboot may stand for it: it is then not repeated."""
        attempt, lost_at, downtime_s = 1, 0.0, 0.0
        while True:
            try:
                if attempt > 1:
                    kept = self.reestablish(session, still_since) if recover else None
                    # Only a measurement's re-establishment keeps one (T is then its outcome).
                    stand_in = cast(T | None, kept)
                    recovery_s = downtime_s + time.monotonic() - lost_at
                    done = "repeated" if stand_in is None else "taken from the automatic result"
                    self.unit_event(
                        session.slot,
                        "recovered",
                        f"unit back {recovery_s:.2f} s after the loss; {what} {done}",
                        "warn",
                        recovery_wall_s=round(recovery_s, 3),
                    )
                    if stand_in is not None:
                        return stand_in, attempt
                return operation(), attempt
            except OperationLost as lost:
                lost_at = time.monotonic()
                downtime_s = lost.downtime_s if isinstance(lost, PortReopened) else 0.0
                self.record_loss(session, what, lost)
                if attempt == MEASUREMENT_ATTEMPTS:
                    raise RunAborted(
                        f"slot {session.slot}: {what} lost {attempt} times in a row: {lost}"
                    ) from None
                attempt += 1

    def record_loss(self, session: UnitSession, what: str, lost: OperationLost) -> None:
        slot = session.slot
        if isinstance(lost, UnitRebooted):
            if session.driver.boot_id is not None:  # the boot that ended (a power-on's, too)
                self.note_boot(slot, session.driver.boot_id)
            self.note_boot(slot, lost.boot_id)
            detail = f"new BOOT_ID {lost.boot_id:#010x} during {what}"
            self.unit_event(slot, "reboot", detail, "warn")
        elif isinstance(lost, PortReopened):
            detail = f"{lost} during {what}"
            self.unit_event(slot, "link", detail, "warn", downtime_wall_s=round(lost.downtime_s, 3))
        else:
            self.unit_event(slot, "lost", f"{lost} during {what}", "warn")

    def reestablish(
        self, session: UnitSession, still_since: float | None = None
    ) -> MeasurementOutcome | None:
        """The unit back to where the run left it: same serial, latitude, READY, boot noted.
        Its automatic measurement after a reboot is waited for or aborted as the plan says
        (`after_reboot`); returned when it can stand for the interrupted measurement (the
        table still since `still_since` all through it), else None."""
        unit = self.unit(session.slot)
        driver = session.driver
        kept = driver.reestablish(
            self.latitude_deg,
            unit.serial,
            automatic=self.plan.after_reboot,
            still_since=still_since,
        )
        assert driver.boot_id is not None  # recover() returns in a boot it has seen
        self.note_boot(session.slot, driver.boot_id)
        self.timeline(
            f"unit re-established, BOOT_ID {driver.boot_id:#010x}, latitude sent", session.slot
        )
        return kept

    def switch_unit_power_on(self) -> dict[int, PowerCame]:
        """Power every unit; returns, for each slot whose power was off, its link's event
        cursor from before and the instant of the switching: that unit boots now, and hears
        nothing until its HELLO."""
        off = [s for s in self.sessions if not self.table.unit_power(s.slot)]
        at = time.monotonic()
        booting = {s.slot: PowerCame(s.driver.event_cursor(), at) for s in off}
        self.table.set_unit_power(True)
        return booting

    def cycle_unit_power(self, why: str) -> dict[int, PowerCame]:
        """Off, a pause the units' supplies need, on: a real power-up with a new BOOT_ID.
        Returns each slot's event cursor from before the power came back."""
        self.timeline(f"unit power cycled through the table's coil: {why}")
        self.table.set_unit_power(False)
        time.sleep(POWER_OFF_PAUSE_S / self.time_scale)
        return self.switch_unit_power_on()

    def reestablish_all(self) -> None:
        """A resumed run meets its units again, except those whose power-on is still to come.
        A unit left idle 30 minutes while the run was away has powered itself off (A.5) and
        answers nothing: its power is cycled through the table's coil, if the table has
        one, and it is re-established in its new boot."""
        power_on_step = "power_on" in self.plan.steps
        sessions = [s for s in self.sessions if self.powered_on(s) or not power_on_step]
        if not sessions:
            return
        try:
            self.each_unit(self.reestablish, sessions)
        except UnitLost as silent:
            if not self.power_control:
                raise
            self.cycle_unit_power(str(silent))
            time.sleep(HELLO_AFTER_BOOT_S / self.time_scale)
            self.each_unit(self.reestablish, sessions)

    def powered_on(self, session: UnitSession) -> bool:
        """True once the power-on step has recorded its self-test report for this unit."""
        return "power_on" in self.unit(session.slot).self_test

    def note_boot(self, slot: int, boot_id: int) -> None:
        """Record a BOOT_ID the report does not have as this unit's latest yet."""
        boot_ids = self.unit(slot).boot_ids
        if not boot_ids or boot_ids[-1] != boot_id:
            self.record("boot", slot=slot, boot_id=boot_id)

    def evaluate(
        self,
        session: UnitSession,
        step: str,
        orientation: Orientation,
        repeat: int,
        started: str,
        table: dict[str, float],
        outcome: MeasurementOutcome,
        attempts: int,
    ) -> MeasurementRecord:
        unit = self.unit(session.slot)
        truth = evaluate.truth_attitude(table, session.geometry)
        result = outcome.result
        measured = {
            "azimuth_deg": evaluate.finite_or_none(result["azimuth_deg"]),
            "pitch_deg": evaluate.finite_or_none(result["pitch_deg"]),
            "roll_deg": evaluate.finite_or_none(result["roll_deg"]),
            "latitude_deg": result["latitude_deg"],
            "duration_ms": result["duration_ms"],
            "flags": result["flags"],
            "sigma_deg": evaluate.finite_or_none(result["sigma_deg"]),
        }
        valid = "VALID" in result["flags"]
        reference = (
            evaluate.reference_attitude(outcome.raw, outcome.calibration, result["latitude_deg"])
            if valid and outcome.raw is not None
            else None
        )
        return MeasurementRecord(
            index=len(unit.measurements),
            step=step,
            orientation_index=orientation.index,
            orientation=orientation.as_dict(),
            repeat=repeat,
            slot=session.slot,
            serial=unit.serial,
            started=started,
            finished=utc_now(),
            result_id=result["result_id"],
            table=table,
            truth=truth,
            measured=measured,
            reference=reference,
            error=evaluate.errors(measured, truth, reference),
            predicted=evaluate.predicted_error(
                truth, self.latitude_deg, self.spec, total_sample_s=2 * self.plan.sample_s
            ),
            raw=with_sample_spread(outcome.raw, outcome.samples),
            calibration=outcome.calibration,
            attempts=attempts,
            **(self._orientation_marks(unit, orientation, repeat) if step == "orientation" else {}),
        )

    @staticmethod
    def _orientation_marks(
        unit: UnitState, orientation: Orientation, repeat: int
    ) -> dict[str, int | bool]:
        """`retry`: earlier results of this unit here; `extra`: taken after its decision."""
        earlier = acceptance.at_orientation(unit.measurements, orientation.index, repeat)
        return {"retry": len(earlier), "extra": acceptance.decided(unit.decision)}

    # ------------------------------------------------------------------ verdict

    def judge(self, ended_early: str | None = None) -> None:
        """Checks, statistics and verdict of every unit, recorded like any other fact."""
        plan = self.plan
        skipped = {item["what"]: item["reason"] for item in self.state.skipped}
        for session in self.sessions:
            unit = self.unit(session.slot)
            statistics = unit_statistics(unit, plan.limits.rms_confidence)
            checks = unit_checks(
                unit,
                statistics,
                plan,
                self.latitude_deg,
                plan.steps,
                skipped,
                ended_early,
                not_judged=self.not_judged,
            )
            checks += self.added_checks.get(session.slot, [])
            fields = {
                "checks": [check.as_dict() for check in checks],
                "statistics": statistics,
                "verdict": verdict(checks),
                "link": session.driver.link_counters(),
            }
            self.record("unit", slot=session.slot, fields=fields)
            self.observer.unit_finished(session.slot, unit.as_report())

    def close(self) -> None:
        """Wait for the units' threads; close their drivers first if one may still be busy."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def table_moved(before: Mapping[str, float], after: Mapping[str, float]) -> bool:
    """True if any axis read back more than TABLE_STILL_DEG from where it stood."""
    gaps = [
        abs(short_way(before["azimuth_deg"], after["azimuth_deg"])),
        abs(after["pitch_deg"] - before["pitch_deg"]),
        abs(after["roll_deg"] - before["roll_deg"]),
    ]
    return max(gaps) > TABLE_STILL_DEG


def with_sample_spread(
    raw: list[dict[str, Any]] | None, samples: Sequence[Sequence[Mapping[str, float]]]
) -> list[dict[str, Any]] | None:
    """RAW means with the standard deviation of the 1 Hz samples behind each, when the unit
    keeps them: the calibration weights each channel by the noise the unit really showed."""
    if raw is None or len(samples) != len(raw):
        return raw
    spread = []
    for means, position in zip(raw, samples, strict=True):
        if len(position) < 2:
            return raw
        spread.append(
            {
                **means,
                "sample_std": {
                    key: float(np.std([sample[key] for sample in position], ddof=1))
                    for key in SENSOR_CHANNELS
                },
            }
        )
    return spread
