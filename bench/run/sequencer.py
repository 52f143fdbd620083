"""The scripted run: power-on, self-test, latitude range, orientations, motion, tilt alarm.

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
from bench.config.plan import UNIT_DEFAULT_SAMPLE_S
from bench.config.table_map import short_way
from bench.decision.sequential import SequentialDesign
from bench.errors import RunAborted
from bench.instruments import (
    MeasurementOutcome,
    NorthFinderInstrument,
    OperationLost,
    PortReopened,
    PowerCame,
    RateTableInstrument,
    TableError,
    UnitLost,
    UnitRebooted,
)
from bench.run import acceptance, evaluate
from bench.run.checks import Check, verdict
from bench.run.journal import JournaledState
from bench.run.observer import RunObserver
from bench.run.orientation_order import travel_order
from bench.run.records import MeasurementRecord
from bench.run.state import UnitState
from bench.run.verdict import unit_checks, unit_statistics
from protocol.messages import SENSOR_CHANNELS, message_fields

T = TypeVar("T")

# A unit that reboots, or whose port goes away, in the middle of a measurement or its power-on
# gets this many tries at it.
MEASUREMENT_ATTEMPTS = 3
# Instrument seconds a unit stays unpowered when the bench cycles its power.
POWER_OFF_PAUSE_S = 2.0
# The tilt alarm needs a flag, not an azimuth: the shortest sample MEASURE takes is enough.
TILT_ALARM_SAMPLE_S = 1.0
# A table read back after a result this far (deg, any axis) from where it stood before moved
# during the measurement: the truth is unknown, the orientation is measured again.
TABLE_STILL_DEG = 0.001
# Passes at one orientation whose table moved before the run gives up on the table.
TABLE_MOVED_ATTEMPTS = 3


def utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass
class UnitSession:
    """One unit on the table: its driver and where it sits."""

    slot: int
    driver: NorthFinderInstrument
    geometry: evaluate.Geometry


@dataclass(frozen=True)
class Orientation:
    index: int
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float

    @property
    def tilted(self) -> bool:
        return self.pitch_deg != 0.0 or self.roll_deg != 0.0

    def as_dict(self) -> dict[str, float]:
        return evaluate.angles(self.azimuth_deg, self.pitch_deg, self.roll_deg)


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
        # The table is read back from the units' threads after each result.
        self._table_lock = threading.Lock()
        # Where the table stood (orientation, read-back) when the units were powered.
        self._power_on_at: tuple[Orientation, dict[str, float]] | None = None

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

    def run(self) -> None:
        steps = list(self.plan.steps)
        for step in steps:
            self.timeline(f"step {step}")
            getattr(self, f"step_{step}")()

    def step_power_on(self) -> None:
        if all(self.powered_on(s) for s in self.sessions):
            return  # a resumed run keeps the power-on it measured
        first = self.first_orientation()
        if first is not None:
            self._power_on_at = (first, self.move(first))
        booting = self.switch_unit_power_on() if self.power_control else {}
        try:
            self.each_unit(lambda session: self._power_on_unit(session, booting))
        except UnitLost as silent:
            if not self.power_control:
                raise
            # A unit that powered itself off (30 idle minutes, A.5) answers nothing until
            # its power is cycled; every unit is being reset here, so the shared coil may go.
            booting = self.cycle_unit_power(str(silent))
            self.each_unit(
                lambda session: self._power_on_unit(session, booting),
                [s for s in self.sessions if not self.powered_on(s)],
            )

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

    def _power_on_unit(self, session: UnitSession, booting: Mapping[int, PowerCame]) -> None:
        slot = session.slot
        powered = booting.get(slot)
        outcome, _ = self.through_lost_operations(
            session,
            "power-on",
            lambda: session.driver.power_on(self.latitude_deg, powered=powered),
            recover=False,
        )
        self.note_boot(slot, outcome.hello.boot_id)
        self.record(
            "unit",
            slot=slot,
            fields={
                "serial": outcome.info.serial,
                "firmware": outcome.info.firmware,
                "time_to_first_north_s": outcome.time_to_first_north_s,
                "first_north": outcome.auto_result,
                "capabilities": message_fields(outcome.info)["capabilities"],
                "self_test": {**self.unit(slot).self_test, "power_on": outcome.self_test},
                "measuring": outcome.self_test is None or outcome.self_test["passed"],
            },
        )
        self.observer.unit_identified(
            self.elapsed(), slot, outcome.info.serial, outcome.info.firmware
        )
        self.timeline(f"first north after {outcome.time_to_first_north_s} s", slot)
        self._keep_automatic(session, outcome.auto_result)

    def _keep_automatic(self, session: UnitSession, result: dict[str, Any] | None) -> None:
        """The automatic power-on result as the first orientation's measurement: the table
        stood there from before the RESET that began it. Only at the unit's own sample time
        (the automatic measurement's, ICD A.5), and only a VALID result of a unit that
        measures; if the unit is lost meanwhile, the orientation is measured as any other."""
        if self._power_on_at is None or self.plan.sample_s != UNIT_DEFAULT_SAMPLE_S:
            return
        if result is None or "VALID" not in result["flags"]:
            return
        if not self.unit(session.slot).measuring:
            return
        orientation, table = self._power_on_at
        started = utc_now()
        try:
            kept = session.driver.outcome_of(result)
        except OperationLost as lost:
            self._record_loss(session, "automatic result", lost)
            self.reestablish(session)
            return
        self.store(session, "orientation", orientation, 0, started, table, kept, 1, automatic=True)

    def step_self_test(self) -> None:
        pending = [s for s in self.sessions if "commanded" not in self.unit(s.slot).self_test]

        def commanded(session: UnitSession) -> None:
            report, _ = self.through_lost_operations(session, "self-test", session.driver.self_test)
            unit = self.unit(session.slot)
            self.record(
                "unit",
                slot=session.slot,
                fields={
                    "self_test": {**unit.self_test, "commanded": report},
                    "measuring": unit.measuring and report["passed"],
                },
            )
            if not report["passed"]:
                self.unit_event(
                    session.slot, "self_test", f"failed: {', '.join(report['faults'])}", "error"
                )

        if pending:  # a resumed run keeps the self-test it made
            self.each_unit(commanded, pending)

    def step_latitude_range(self) -> None:
        latitude = self.plan.latitude_range.latitude_deg

        def probe(session: UnitSession) -> None:
            def probed() -> str:
                answer = session.driver.probe_latitude(latitude)
                session.driver.set_latitude(self.latitude_deg)
                return answer

            answer, _ = self.through_lost_operations(session, "latitude range", probed)
            self.record("unit", slot=session.slot, fields={"latitude_range": answer})

        pending = [s for s in self.sessions if self.unit(s.slot).latitude_range is None]
        if pending:  # a resumed run keeps the answer it had
            self.each_unit(probe, pending)

    def step_orientations(self) -> None:
        """The orientations block by block (balanced blocks under a sequential plan), a look
        at every undecided unit after each; the batch ends once every unit is decided."""
        orientations = self.orientations()
        if not self._table_can_tilt():
            for o in orientations:
                if o.tilted:
                    self.skip(f"orientation {o.index} {o.as_dict()}", "the table has no tilt axes")
            orientations = [o for o in orientations if not o.tilted]
        blocks = acceptance.blocks_of(self.plan, orientations)
        design = acceptance.design_for(self.plan, len(orientations))
        for number in range(len(blocks)):
            visited: list[Orientation] = []
            for orientation in travel_order(blocks[number], self.table_attitude()):
                for repeat in range(self.plan.repeats):
                    self.measure_orientation(orientation, repeat)
                visited.append(orientation)
                if self.plan.decision.sequential and len(visited) < len(blocks[number]):
                    # A max error beyond its limit fails at once, without the block's end.
                    self.look(design, [*blocks[:number], visited], last=False, beyond_max=True)
                if self.all_decided():
                    return
            self.look(design, blocks[: number + 1], last=number == len(blocks) - 1)
            if self.all_decided():
                return

    def all_decided(self) -> bool:
        return all(acceptance.decided(self.unit(s.slot).decision) for s in self.active())

    def measure_orientation(self, orientation: Orientation, repeat: int) -> None:
        """Every unit that still needs a result here, until each has a valid one or its
        retries are spent; a pass whose table moved is repeated for every unit in it."""
        forced: list[UnitSession] = []
        moved_passes = 0
        while True:
            pending = [
                s for s in self.active() if s in forced or self._needs(s, orientation, repeat)
            ]
            if not pending:
                return
            records = self.measure_all(
                pending, "orientation", orientation, repeat, self.plan.sample_s
            )
            forced = []
            if any(acceptance.table_moved(record) for record in records):
                moved_passes += 1
                if moved_passes == TABLE_MOVED_ATTEMPTS:
                    raise RunAborted(
                        f"{self.table.url}: the table moved during {moved_passes} measurements "
                        f"in a row at orientation {orientation.index} {orientation.as_dict()}"
                    )
                self.timeline(f"table moved during orientation {orientation.index}: repeated")
                forced = pending

    def _needs(self, session: UnitSession, orientation: Orientation, repeat: int) -> bool:
        unit = self.unit(session.slot)
        done = acceptance.at_orientation(unit.measurements, orientation.index, repeat)
        if acceptance.decided(unit.decision):
            return not done  # a decided unit's results are extra: no retries for them
        still = [m for m in done if not acceptance.table_moved(m)]
        if any(acceptance.is_valid(m) for m in still):
            return False
        return len(still) <= self.plan.decision.invalid_retries

    def look(
        self,
        design: SequentialDesign,
        blocks: Sequence[Sequence[Orientation]],
        last: bool,
        *,
        beyond_max: bool = False,
    ) -> None:
        """Each undecided unit's decision after the blocks measured so far, recomputed from
        its measurements look by look (a resumed run walks the same path). `beyond_max`:
        inside a block, only for units with an error beyond the max limit (they fail)."""
        limit = self.plan.limits.azimuth_max_abs_deg
        for session in self.active():
            unit = self.unit(session.slot)
            if acceptance.decided(unit.decision):
                continue
            errors = acceptance.errors_of(unit.measurements)
            if beyond_max and not any(abs(error) > limit for error in errors):
                continue
            path, stopped = acceptance.unit_path(
                self.plan, design, unit.measurements, [{o.index for o in b} for b in blocks], last
            )
            record = acceptance.decision_record(self.plan, design, path, stopped)
            self.record("unit", slot=session.slot, fields={"decision": record})
            if stopped is not None:
                self.timeline(
                    f"decided {stopped['decision']} after {stopped['after']} orientations: "
                    f"{stopped['reason']}",
                    session.slot,
                )

    def step_motion(self) -> None:
        motion = self.plan.motion
        pending = self.not_yet_measured("motion")
        if not pending:
            return
        here = self.table_attitude()
        orientation = Orientation(-1, here["azimuth_deg"], here["pitch_deg"], here["roll_deg"])
        self.timeline(f"table turning at {motion.rate_dps} deg/s")
        self.table.start_rate(motion.rate_dps)
        try:
            self.each_unit(
                lambda s: self.measure(s, "motion", orientation, 0, motion.sample_s, here), pending
            )
        finally:
            if not self.table.stop():
                raise TableError(f"{self.table.url}: STOP after the motion check not taken")

    def step_tilt_alarm(self) -> None:
        alarm = self.plan.tilt_alarm
        if not self._table_can_tilt():
            self.skip("tilt_alarm", "the table has no tilt axes")
            return
        pending = self.not_yet_measured("tilt_alarm")
        if pending:
            orientation = Orientation(-2, alarm.azimuth_deg, alarm.pitch_deg, alarm.roll_deg)
            self.measure_all(pending, "tilt_alarm", orientation, 0, TILT_ALARM_SAMPLE_S)

    # ------------------------------------------------------------------ pieces

    def orientations(self) -> list[Orientation]:
        return [
            Orientation(i, o.azimuth_deg, o.pitch_deg, o.roll_deg)
            for i, o in enumerate(self.plan.orientation_list())
        ]

    def first_orientation(self) -> Orientation | None:
        if "orientations" not in self.plan.steps:
            return None
        orientations = self.orientations()
        level = [o for o in orientations if not o.tilted] or orientations
        return level[0] if level else None

    def _table_can_tilt(self) -> bool:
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
            if not any(m["step"] == step for m in self.unit(s.slot).measurements)
        ]

    def measure_all(
        self,
        sessions: Sequence[UnitSession],
        step: str,
        orientation: Orientation,
        repeat: int,
        sample_s: float,
    ) -> list[dict[str, Any]]:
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
    ) -> dict[str, Any]:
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
        return self.store(
            session,
            step,
            orientation,
            repeat,
            started,
            table,
            outcome,
            attempts,
            still=still_since is not None,
        )

    def store(
        self,
        session: UnitSession,
        step: str,
        orientation: Orientation,
        repeat: int,
        started: str,
        table: dict[str, float],
        outcome: MeasurementOutcome,
        attempts: int,
        *,
        still: bool = True,
        automatic: bool = False,
    ) -> MeasurementRecord:
        """A measurement's record, journalled and returned. With the table `still` it is read
        back after the result: a table that moved meanwhile is flagged `table_moved`.
        `automatic`: the unit's own power-on measurement stands for this one."""
        slot = session.slot
        record = self.evaluate(
            session, step, orientation, repeat, started, table, outcome, attempts
        )
        if automatic:
            record = replace(record, automatic=True)
        if still:
            with self._table_lock:
                after = self.table_attitude()
            record = replace(record, table_after=after, table_moved=table_moved(table, after))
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
                self._record_loss(session, what, lost)
                if attempt == MEASUREMENT_ATTEMPTS:
                    raise RunAborted(
                        f"slot {session.slot}: {what} lost {attempt} times in a row: {lost}"
                    ) from None
                attempt += 1

    def _record_loss(self, session: UnitSession, what: str, lost: OperationLost) -> None:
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

    def reestablish_all(self) -> None:
        """A resumed run meets its units again, except those whose power-on is still to come."""
        power_on_step = "power_on" in self.plan.steps
        sessions = [s for s in self.sessions if self.powered_on(s) or not power_on_step]
        if sessions:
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
            predicted=evaluate.predicted_error(truth, self.latitude_deg, self.spec),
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
                unit, statistics, plan, self.latitude_deg, plan.steps, skipped, ended_early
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
