"""A north finder and its link in one object, in memory and in virtual instrument time.

For the driver's state rules, where the real emulator cannot stage a race on purpose (its
READY and its automatic measurement begin at one instant). It follows ICD A.3, A.5 and A.6
for the commands the driver sends: what each state takes, what it answers BUSY or NOT_READY,
a boot's power-on sequence with its automatic measurement, and reboots at chosen instants.
Time moves only when the driver waits (for an event, or a reply's round trip), so a test is
exact and takes no wall time. It has the `protocol.link.Link` methods the driver calls.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from protocol import messages as m
from protocol.frame import Frame
from protocol.link import EventRecord, Exchange, LinkTimeout, NakError

ROUND_TRIP_S = 0.05
NO_ANSWER_S = 1.5  # what a command sent to a unit that does not listen costs the link
DIAL_LATITUDE_DEG = 40.0
HELLO_S, SPIN_UP_S, REPORT_S, READY_S = 0.2, 10.0, 58.0, 60.0
SAMPLE_S, INDEXING_S = 50.0, 6.5  # default sample time per position; indexing + computing
CAPABILITIES = m.Capabilities.AUTO_MEASURE  # no GET_SAMPLES: fewer commands to script


@dataclass
class Sent:
    """A command as it arrived: its name, the unit's state then, and how it was answered."""

    name: str
    at: float  # instrument time it arrived
    state: m.State
    answer: str  # the reply's class name, "NAK <code>", or "no answer"


class FakeUnitLink:
    """One unit behind its link. `ready_gap_s`: READY lasts this long before the automatic
    measurement begins (the emulator's gap is 0)."""

    url = "fake://unit"
    baudrate = 115200

    def __init__(self, *, ready_gap_s: float = 0.0):
        self.ready_gap_s = ready_gap_s
        self.t = 0.0
        self.sent: list[Sent] = []
        self.events: list[EventRecord] = []
        self.boot_id: int | None = None  # as the link last saw it (HELLO, INFO, STATUS)
        self.boot_ids: list[int] = []  # every boot the unit ran, in order
        self.boot_started: list[float] = []  # and when each began
        self.lose_hellos = False  # the line loses every HELLO from now on
        # (t, order, owner, step): a step runs only while its owner is current, so the steps
        # of an ended boot or measurement are dropped; FAULT steps always run.
        self._steps: list[tuple[float, int, tuple[str, int], Callable[[], None]]] = []
        self._order = itertools.count()
        self._seq = itertools.count(1)
        self._owners = {"boot": 0, "measurement": 0, "fault": 0}
        self._next_result_id = 1
        self._results: dict[int, m.Result] = {}
        self._boot(0.0)

    # --- the unit --------------------------------------------------------------------

    def reboot_at(self, t: float) -> None:
        """A brown-out at instrument time t."""
        self._at(t, lambda: self._boot(t), "fault")

    def _boot(self, t: float) -> None:
        self._owners["boot"] += 1
        self._owners["measurement"] += 1
        self._unit_boot_id = 0x1000_0000 + len(self.boot_ids) + 1
        self.boot_ids.append(self._unit_boot_id)
        self.boot_started.append(t)
        self._boot_t = t
        self.state = m.State.BOOT
        self.listening = False
        self.latitude: float | None = None
        self.self_test_passed = False
        self._results.clear()
        self._first_result_of_boot = self._next_result_id
        self._measurement: tuple[int, int, bool, float] | None = None  # id, ref, auto, start
        self._at(t + HELLO_S, self._hello)
        self._at(t + SPIN_UP_S, lambda: self._set_state(m.State.SPIN_UP))
        self._at(t + REPORT_S, self._report)
        self._at(t + READY_S, self._ready)

    def _hello(self) -> None:
        self.listening = True
        hello = m.Hello(self._unit_boot_id, "NF-FAKE", "1.0", 1)
        if not self.lose_hellos:
            self._event(hello)
            self.boot_id = self._unit_boot_id
        self._set_state(m.State.BOOT)

    def _report(self) -> None:
        self.self_test_passed = True
        self._event(m.SelfTestReport(1, m.SelfTestFaults(0)))

    def _ready(self) -> None:
        self._set_state(m.State.READY)
        self._at(self.t + self.ready_gap_s, self._automatic)

    def _automatic(self) -> None:
        if self._next_result_id == self._first_result_of_boot:  # nothing measured since boot
            self._measure(0, auto=True, sample_s=SAMPLE_S)

    def _measure(self, ref: int, *, auto: bool, sample_s: float) -> None:
        result_id = self._next_result_id
        self._next_result_id += 1
        self._measurement = (result_id, ref, auto, self.t)
        self._set_state(m.State.SAMPLING_A, ref)
        self._at(self.t + 2 * sample_s + INDEXING_S, self._finish, "measurement")

    def _finish(self, aborted: bool = False) -> None:
        assert self._measurement is not None
        result_id, ref, auto, started = self._measurement
        self._measurement = None
        self._owners["measurement"] += 1  # an ABORT drops the pending end
        flags = m.ResultFlags.ABORTED if aborted else m.ResultFlags.VALID
        if auto:
            flags |= m.ResultFlags.AUTO
        nan = math.nan
        latitude = DIAL_LATITUDE_DEG if self.latitude is None else self.latitude
        azimuth = nan if aborted else 123.0
        duration_ms = round((self.t - started) * 1000)
        result = m.Result(result_id, azimuth, 0.0, 0.0, latitude, duration_ms, flags, 0.01)
        self._results[result_id] = result
        self._set_state(m.State.READY, ref)
        self._event(m.ResultEvent(**dataclasses.asdict(result)), ref)

    def _set_state(self, state: m.State, ref: int = 0) -> None:
        self.state = state
        self._event(m.StateChange(state, 0, round((self.t - self._boot_t) * 1000)), ref)

    def _event(self, message: m.Packed, ref: int = 0) -> None:
        frame = Frame(0x02, message.MSG_ID, next(self._seq), ref, b"")
        self.events.append(EventRecord(len(self.events), message, frame, self.t))

    def _at(self, t: float, step: Callable[[], None], owner: str = "boot") -> None:
        heapq.heappush(self._steps, (t, next(self._order), (owner, self._owners[owner]), step))

    def _current(self, owner: tuple[str, int]) -> bool:
        kind, number = owner
        return kind == "fault" or self._owners[kind] == number

    def _advance(self, until: float) -> None:
        while self._steps and self._steps[0][0] <= until:
            t, _, owner, step = heapq.heappop(self._steps)
            if self._current(owner):
                self.t = t
                step()
        self.t = max(self.t, until)

    def _execute(self, command: m.Packed, seq: int) -> m.Packed:
        measuring = self._measurement is not None
        not_now = m.NakCode.BUSY if measuring else m.NakCode.NOT_READY
        booting = self.state in (m.State.BOOT, m.State.SPIN_UP)
        if isinstance(command, m.SetLatitude):
            if measuring:
                raise self._nak(command, m.NakCode.BUSY)
            self.latitude = command.latitude_deg
            return m.Latitude(command.latitude_deg)
        if isinstance(command, m.Measure):
            if measuring or booting:
                raise self._nak(command, not_now)
            self._measure(seq, auto=False, sample_s=command.sample_ms / 1000)
            return m.Accepted(1, round((2 * command.sample_ms / 1000 + INDEXING_S) * 1000))
        if isinstance(command, m.Abort):
            if measuring:
                self._finish(aborted=True)
            return m.Empty()
        if isinstance(command, m.GetStatus):
            flags = m.StatusFlags.SELF_TEST_PASSED if self.self_test_passed else m.StatusFlags(0)
            if self._results:
                flags |= m.StatusFlags.RESULT_AVAILABLE
            uptime_ms = round((self.t - self._boot_t) * 1000)
            latitude = DIAL_LATITUDE_DEG if self.latitude is None else self.latitude
            status = m.Status(
                self.state, 0, flags, self._unit_boot_id, uptime_ms, 0, latitude, 25, 0
            )
            self.boot_id = self._unit_boot_id
            return status
        if isinstance(command, m.GetInfo):
            self.boot_id = self._unit_boot_id
            return m.Info("NF-FAKE", "1.0", 1, 0, CAPABILITIES, self._unit_boot_id)
        if isinstance(command, m.GetResult):
            if not self._results:
                raise self._nak(command, m.NakCode.NO_RESULT)
            return self._results[max(self._results)]
        if isinstance(command, m.GetRaw):
            if command.result_id not in self._results:
                raise self._nak(command, m.NakCode.NO_RESULT)
            position = m.RawPosition(1.0, 2.0, 0.0, 0.0, 50, 25.0)
            return m.Raw(command.result_id, (position, position))
        if isinstance(command, m.GetCal):
            return m.Cal(0.0, 0.0, m.calibration_crc(0.0, 0.0))
        if isinstance(command, m.Reset):
            self.reboot_at(self.t)  # after the reply, as A.3 says
            return m.Empty()
        raise AssertionError(f"the fake does not script {type(command).__name__}")

    def _nak(self, command: m.Packed, code: m.NakCode) -> NakError:
        return NakError(m.Nak(command.MSG_ID, code, 0, code.name.lower()), command)

    # --- the link --------------------------------------------------------------------

    def exchange(
        self, command: m.Packed, timeout_s: float | None = None, retries: int | None = None
    ) -> Exchange:
        self._advance(self.t + ROUND_TRIP_S)
        name = type(command).__name__
        if not self.listening:
            self.sent.append(Sent(name, self.t, self.state, "no answer"))
            self._advance(self.t + NO_ANSWER_S)
            raise LinkTimeout(f"no reply to {name}")
        seq = next(self._seq)
        state = self.state  # as the command found it
        try:
            reply = self._execute(command, seq)
        except NakError as nak:
            self.sent.append(Sent(name, self.t, self.state, f"NAK {m.enum_name(nak.nak.code)}"))
            raise
        self.sent.append(Sent(name, self.t, state, type(reply).__name__))
        return Exchange(command, seq, reply, Frame(0x01, command.MSG_ID, seq, seq, b""))

    def wait_for_event(
        self, predicate: Callable[[m.Packed, Frame], bool], timeout_s: float, *, since: int
    ) -> EventRecord:
        deadline = self.t + timeout_s
        cursor = since
        while True:
            for record in self.events[cursor:]:
                cursor = record.index + 1
                if predicate(record.message, record.frame):
                    return record
            due = [t for t, _, owner, _ in self._steps if self._current(owner)]
            if not due or min(due) > deadline:
                self._advance(deadline)
                raise LinkTimeout(f"no matching event within {timeout_s} s")
            self._advance(min(due))

    def event_cursor(self) -> int:
        return len(self.events)

    def events_since(self, cursor: int) -> list[EventRecord]:
        return self.events[cursor:]

    def subscribe(self, callback: Callable[[m.Packed, Frame], None]) -> Callable[[], None]:
        return lambda: None

    def on_boot_id(self, callback: Callable[[int | None, int], None]) -> Callable[[], None]:
        return lambda: None

    def counters(self) -> Any:
        return SimpleNamespace(decoder=SimpleNamespace(frames=1), as_dict=dict)

    def close(self) -> None:
        pass

    # --- what a test asks ------------------------------------------------------------

    def refused_not_now(self) -> list[Sent]:
        return [s for s in self.sent if s.answer in ("NAK BUSY", "NAK NOT_READY")]

    def run_until(self, t: float) -> None:
        """Let instrument time pass with nothing sent (the bench busy elsewhere)."""
        self._advance(t)
