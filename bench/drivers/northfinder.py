"""The north finder driver: the unit's operations (ICD A.3, A.5) on top of a protocol Link.

The driver speaks in instrument time, like the unit: every wait is an instrument duration
turned into wall time with the station's time scale, plus a small wall margin for the host's
own scheduling. It never hides what the unit did: a reboot surfaces as `UnitRebooted`, a port
that went away and came back as `PortReopened` (both `OperationLost`: the caller may
re-establish the unit and repeat what was lost), a silent or vanished unit as `UnitLost` and
a refusal nobody expected as `UnitRefused` (the run cannot go on: exit 3).

The driver sends a command only in a state the ICD allows it in (A.3, A.6): SET_LATITUDE in
BOOT, SPIN_UP or READY, never during a measurement or self-test; MEASURE and SELF_TEST in
READY only. What it knows of the state is a STATUS old by a round trip, so a unit may still
answer BUSY (it began its automatic measurement just then) or NOT_READY: the driver then
waits for READY and sends the command again, or, when the unit booted meanwhile, raises
`UnitRebooted`. After a boot it re-establishes the unit as at power-on (A.5): the latitude
while the unit boots or spins up, then its automatic measurement (capability b0) waited for
or aborted, whichever the run asks.

Commands are retransmitted by the link, events are not (A.2): an event the line corrupted is
gone. Every wait for an event therefore has a fallback that asks the unit instead (STATUS,
GET_RESULT), so a noisy line costs time, never the run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from bench.drivers.port import PortOpener, fresh_capture_path
from bench.instruments import (
    HELLO_AFTER_BOOT_S,
    AutomaticPolicy,
    CalibrationNotStored,
    MeasurementOutcome,
    Notify,
    PortReopened,
    PowerCame,
    PowerOnOutcome,
    StateCallback,
    UnitLost,
    UnitRebooted,
    UnitRefused,
)
from protocol import messages as m
from protocol.capture import CaptureWriter
from protocol.link import EventRecord, Link, LinkClosed, LinkError, LinkTimeout, NakError

# ICD A.5, instrument seconds, with headroom for a unit that is slow but within spec.
SELF_TEST_REPORT_S = 75.0
FIRST_NORTH_S = 240.0
SELF_TEST_COMMANDED_S = 120.0
RESULT_MARGIN_S = 10.0
# While waiting for READY: a STATUS at every event, and this often (instrument s) without one.
STATUS_POLL_S = 10.0
# Host scheduling jitter does not scale with the time scale: always allow this much more.
WALL_MARGIN_S = 1.0
# A RESET (never retransmitted, A.6) lost on the line is sent again, this many times in all.
RESET_ATTEMPTS = 3
# Wall seconds a lost port or a silent unit gets to come back before the run is given up:
# a USB adapter re-enumerates in one to three seconds, a reseated connector in less.
RECONNECT_WINDOW_S = 10.0
_REOPEN_POLL_S = 0.05
# Commands that start something (or end the unit's life) are never sent twice by the driver;
# the others are sent up to this many times, each time with the link's own retransmissions.
NOT_REPEATABLE = frozenset({m.Measure, m.SelfTest, m.Reset, m.PowerOff})
REPEATABLE_SENDS = 3
MEASURING = frozenset({m.State.SAMPLING_A, m.State.INDEXING, m.State.SAMPLING_B, m.State.COMPUTING})
# ICD A.6: SET_LATITUDE is accepted while the unit boots and spins up, and in READY.
LATITUDE_STATES = frozenset({m.State.BOOT, m.State.SPIN_UP, m.State.READY})
# Refusals that mean "not now": a measurement or self-test runs, or the unit still boots.
NOT_NOW = frozenset({m.NakCode.BUSY, m.NakCode.NOT_READY})
# A command refused "not now" is sent again after READY, this many times in all.
NOT_NOW_SENDS = 3


def self_test_dict(report: m.SelfTestReport) -> dict[str, Any]:
    fields = m.message_fields(report)
    return {"passed": bool(report.passed), "faults": fields["faults"]}


class NorthFinder:
    """One unit on one serial link; `notify` and `on_state` report to the run as it goes.

    With an `opener` (which opened the link and can open the port again), a link that dies
    or falls silent is re-established for up to `reconnect_s` wall seconds before the unit
    counts as lost; the driver then owns the opener's lock and capture.
    """

    def __init__(
        self,
        link: Link,
        *,
        time_scale: float,
        opener: PortOpener | None = None,
        reconnect_s: float = RECONNECT_WINDOW_S,
    ):
        self.time_scale = time_scale
        self.capabilities = m.Capabilities(0)
        self.notify: Notify = lambda level, text: None
        self.on_state: StateCallback = lambda state, progress: None
        # The boot the driver deals with: the one the bench's settings (latitude) are made in,
        # or are being made in by `recover`; another one means a reboot.
        self.boot_id: int | None = None
        # The boots in which the latitude was set, the bench sent MEASURE, and the unit's
        # automatic measurement was seen: a measurement running in a boot the bench did not
        # measure in is the automatic one (A.5).
        self._latitude_in: int | None = None
        self._measured_in: int | None = None
        self._automatic_seen_in: int | None = None
        self._opener = opener
        self._reconnect_s = reconnect_s
        self._last_result_id = 0
        self._closed = False
        self._earlier_links: list[dict[str, Any]] = []  # counters of links a reopen replaced
        self._attach(link)

    # ------------------------------------------------------------------ plumbing

    def _attach(self, link: Link) -> None:
        self.link = link
        link.subscribe(self._on_event)
        link.on_boot_id(self._on_boot_id)

    def _on_event(self, event: m.Packed, frame: Any) -> None:
        if isinstance(event, m.StateChange):
            self.on_state(m.enum_name(event.state), event.progress_pct)
        else:
            fields = ", ".join(f"{k}={v}" for k, v in m.message_fields(event).items())
            self.notify("info", f"{m.msg_name(frame.msg_id)} REF {frame.ref}: {fields}")

    def _on_boot_id(self, old: int | None, new: int) -> None:
        if old is not None:
            self.notify("warn", f"new BOOT_ID {new:#010x} (was {old:#010x})")

    def _exchange(
        self, command: m.Packed, *, reply_optional: bool = False, wait_if_busy: bool = True
    ) -> Any:
        """One command. A NAK is UnitRefused; a dead or silent link is re-established
        (PortReopened) or ends the run (UnitLost). `reply_optional`: a timeout returns None.

        A command that may be executed twice (a query, a setting) is sent again under a new
        SEQ when the link's retransmissions all failed: on a noisy line a long reply can be
        hit every time, while the unit itself is fine. A command refused BUSY or NOT_READY
        was not executed: with `wait_if_busy` it is sent again once the unit is READY, unless
        the unit rebooted meanwhile (UnitRebooted).
        """
        sends = 1 if reply_optional or type(command) in NOT_REPEATABLE else REPEATABLE_SENDS
        send = 1
        refusals = 0
        while True:
            try:
                return self._exchange_once(command)
            except UnitRefused as refusal:
                refusals += 1
                if not wait_if_busy or refusal.nak.code not in NOT_NOW or refusals == NOT_NOW_SENDS:
                    raise
                self._check_boot(ask=True)
                self._wait_for_ready()
            except LinkTimeout as exc:
                if reply_optional:
                    return None
                if self.link.counters().decoder.frames == 0:
                    raise UnitLost(self._never_heard(exc)) from None
                if send == sends:
                    self._link_lost(f"no reply: {exc}")
                send += 1

    def _exchange_once(self, command: m.Packed) -> Any:
        """One command as the link sends it; LinkTimeout is left to `_exchange`."""
        try:
            return self.link.exchange(command)
        except NakError as nak:
            self.notify(
                "warn", f"NAK {nak.nak.code!r} for {type(command).__name__}: {nak.nak.text}"
            )
            raise UnitRefused(self.link.url, nak) from None
        except LinkClosed as exc:
            self._link_lost(str(exc))
        except LinkTimeout:
            raise
        except LinkError as exc:
            raise UnitLost(f"{self.link.url}: {exc}") from None

    def _never_heard(self, timeout: LinkTimeout) -> str:
        """Why a unit that never sent one good frame is silent, as far as the bytes tell."""
        decoder = self.link.counters().decoder
        if decoder.discarded_bytes:
            return (
                f"no valid frame from {self.link.url}: {decoder.discarded_bytes} bytes received, "
                f"none decoded: wrong baud rate (configured {self.link.baudrate})?"
            )
        return f"no answer from {self.link.url}: nothing received ({timeout}); unit off?"

    def _link_lost(self, reason: str) -> NoReturn:
        """Reopen the port (if it died) and wait for the unit to answer, within the reconnect
        window; then PortReopened, for the caller to re-establish and repeat. Else UnitLost."""
        url = self.link.url
        reason = reason.removeprefix(f"{url}: ")
        if self._closed or self._opener is None:
            raise UnitLost(f"{url}: {reason}")
        self.notify("warn", f"link lost: {reason}")
        started = time.monotonic()
        deadline = started + self._reconnect_s
        while time.monotonic() < deadline:
            if self._closed:
                break
            if self._answers():
                raise PortReopened(url, reason, time.monotonic() - started)
            time.sleep(_REOPEN_POLL_S)
        raise UnitLost(f"{url}: {reason}; not back within {self._reconnect_s:g} s")

    def _answers(self) -> bool:
        """One try at the link: GET_STATUS, after reopening the port if it is closed."""
        try:
            self.link.exchange(m.GetStatus(), retries=0)
            return True
        except NakError:
            return True  # a refusal is an answer
        except LinkClosed:
            self._reopen_port()
        except LinkError:
            pass  # still silent, or the reply was garbled
        return False

    def _reopen_port(self) -> None:
        assert self._opener is not None
        try:
            fresh = self._opener()
        except LinkError:
            return  # not back yet
        self.link.close()
        self._earlier_links.append(self.link.counters().as_dict())
        self._attach(fresh)
        if self._closed:  # closed by the run while the port was being reopened
            fresh.close()

    def _event(
        self,
        predicate: Callable[[m.Packed, Any], bool],
        instrument_s: float,
        since: int,
        *,
        wall_margin_s: float = WALL_MARGIN_S,
    ) -> EventRecord | None:
        """The first matching event at or after `since`, or None if none came in time."""
        wait_s = instrument_s / self.time_scale + wall_margin_s
        try:
            return self.link.wait_for_event(predicate, wait_s, since=since)
        except LinkTimeout:
            return None
        except LinkClosed as exc:
            self._link_lost(str(exc))
        except LinkError as exc:
            raise UnitLost(f"{self.link.url}: {exc}") from None

    def _event_or_reboot(
        self, predicate: Callable[[m.Packed, Any], bool], instrument_s: float, since: int
    ) -> EventRecord | None:
        """As `_event`, but a HELLO of another boot than the driver's is UnitRebooted."""

        def wanted(event: m.Packed, frame: Any) -> bool:
            return predicate(event, frame) or (
                isinstance(event, m.Hello) and event.boot_id != self.boot_id
            )

        record = self._event(wanted, instrument_s, since)
        if record is not None and not predicate(record.message, record.frame):
            raise UnitRebooted(record.message.boot_id)
        return record

    def _status(self) -> m.Status:
        return self._exchange(m.GetStatus()).reply

    def _check_boot(self, *, ask: bool = False) -> None:
        """UnitRebooted if the unit runs another boot than the bench's settings were made in;
        `ask` asks for STATUS first, for when a HELLO may have been lost on the line."""
        if ask:
            self._status()
        current = self.link.boot_id
        if self.boot_id is None:
            self.boot_id = current
        elif current is not None and current != self.boot_id:
            raise UnitRebooted(current)

    # ------------------------------------------------------------------ operations

    def event_cursor(self) -> int:
        return self.link.event_cursor()

    def identify(self) -> m.Info:
        info = self._exchange(m.GetInfo()).reply
        self.capabilities = info.capabilities
        return info

    def power_on(self, latitude_deg: float, *, powered: PowerCame | None = None) -> PowerOnOutcome:
        """From a fresh boot, A.5 to the first north.

        The boot is the power-up the bench just switched (`powered`: its HELLO is awaited,
        a command sent while the unit boots being lost), or else a RESET. The time to first
        north runs from the instant the bench switched the coil on or sent that RESET (the
        unit's A.5 sequence starts at either) to the automatic RESULT, in instrument time.
        The latitude goes in during spin-up, as an operator would dial it.
        """
        booted = self._powered_up(powered) if powered is not None else None
        hello, booted_at, cursor = booted or self._reset()
        self.boot_id = hello.boot_id
        self.set_latitude(latitude_deg)  # in BOOT, which takes it (A.6)
        info = self.identify()
        report = self._event_or_reboot(
            lambda e, f: isinstance(e, m.SelfTestReport) and f.ref == 0, SELF_TEST_REPORT_S, cursor
        )
        self_test = self_test_dict(report.message) if report else self._self_test_from_status()
        auto_result = None
        first_north = None
        if self_test["passed"] and m.Capabilities.AUTO_MEASURE in self.capabilities:
            auto_result, result_at = self._first_north(cursor)
            self._automatic_seen_in = self.boot_id
            valid = auto_result is not None and "VALID" in auto_result["flags"]
            if result_at is not None and valid:  # a MOTION or TILT result found no north
                first_north = round((result_at - booted_at) * self.time_scale, 3)
        else:
            self._wait_for_ready()  # the report comes before READY (A.5)
        self._check_boot(ask=True)  # a reboot whose HELLO the line lost
        return PowerOnOutcome(hello, info, self_test, auto_result, first_north)

    def _powered_up(self, powered: PowerCame) -> tuple[m.Hello, float, int] | None:
        """The power-up's HELLO, when the power came and the cursor after it; None (RESET
        then) when no HELLO came, or when the unit has booted again since (a power-on
        repeated after the unit was lost in it: that power-up no longer counts)."""
        record = self._event(
            lambda e, f: isinstance(e, m.Hello), HELLO_AFTER_BOOT_S, powered.cursor
        )
        if record is None:
            self.notify("warn", "no HELLO after the power came; RESET, first north timed from it")
            return None
        if record.message.boot_id != self.link.boot_id:
            return None
        return record.message, powered.at, record.index + 1

    def _reset(self) -> tuple[m.Hello, float, int]:
        """RESET until a new boot shows: its HELLO, or STATUS with a new BOOT_ID when the line
        lost the HELLO. Returns the HELLO, when the RESET that booted the unit was sent (host
        seconds) and the cursor after."""
        before = self.identify()  # first contact: a silent or garbled line ends the run here
        for _ in range(RESET_ATTEMPTS):
            cursor = self.link.event_cursor()
            sent_at = time.monotonic()
            # A.6: RESET is never retransmitted; the HELLO that follows is its answer.
            self._exchange(m.Reset(), reply_optional=True)
            record = self._event(lambda e, f: isinstance(e, m.Hello), HELLO_AFTER_BOOT_S, cursor)
            if record is not None:
                return record.message, sent_at, record.index + 1
            status = self._status()
            if status.boot_id != before.boot_id:
                self.notify("warn", "HELLO lost on the line; the new boot shows in STATUS")
                hello = m.Hello(
                    status.boot_id, before.serial, before.firmware, before.protocol_version
                )
                return hello, sent_at, cursor
        raise UnitLost(f"{self.link.url}: no new boot after {RESET_ATTEMPTS} RESET commands")

    def _first_north(self, cursor: int) -> tuple[dict[str, Any] | None, float | None]:
        """The automatic RESULT and when it came; if the line lost it, GET_RESULT and the
        time of the READY state the unit sends just before it (None if that went too)."""
        record = self._event_or_reboot(
            lambda e, f: isinstance(e, m.ResultEvent) and m.ResultFlags.AUTO in e.flags,
            FIRST_NORTH_S,
            cursor,
        )
        if record is not None:
            result = m.message_fields(record.message)
            self._last_result_id = max(self._last_result_id, result["result_id"])
            return result, record.received_at
        result = self._lost_result(auto=True)
        ready_at = None
        measuring = False
        for event in self.link.events_since(cursor):
            if isinstance(event.message, m.StateChange):
                if event.message.state in MEASURING:
                    measuring = True
                elif event.message.state == m.State.READY and measuring:
                    ready_at = event.received_at
        return result, ready_at

    def _self_test_from_status(self) -> dict[str, Any]:
        """A SELF_TEST_REPORT lost on the line: STATUS still says passed or not, not which."""
        status = self._status()
        self._check_boot()  # a unit booting again has no outcome yet
        # After READY the flags hold the outcome, also once the automatic measurement began.
        if status.state not in (m.State.READY, *MEASURING):
            raise UnitLost(
                f"{self.link.url}: no SELF_TEST_REPORT, unit in state {m.enum_name(status.state)}"
            )
        self.notify("warn", "SELF_TEST_REPORT lost on the line; outcome read from STATUS")
        passed = m.StatusFlags.SELF_TEST_PASSED in status.flags
        return {"passed": passed, "faults": [], "from_status": True}

    def set_latitude(self, latitude_deg: float, *, wait_if_busy: bool = True) -> float:
        """SET_LATITUDE (not during a measurement or self-test: see `_exchange`)."""
        taken = self._exchange(m.SetLatitude(latitude_deg), wait_if_busy=wait_if_busy).reply
        self._latitude_in = self.link.boot_id
        return taken.latitude_deg

    def probe_latitude(self, latitude_deg: float) -> str:
        """Send an out-of-range latitude; the name of the NAK code, or ACCEPTED if taken."""
        try:
            self._exchange(m.SetLatitude(latitude_deg))
        except NakError as nak:
            return m.enum_name(nak.nak.code)
        return "ACCEPTED"

    def self_test(self) -> dict[str, Any]:
        cursor = self.link.event_cursor()
        exchange = self._exchange(m.SelfTest())
        expected_s = exchange.reply.expected_ms / 1000
        report = self._event_or_reboot(
            lambda e, f: isinstance(e, m.SelfTestReport) and f.ref == exchange.seq,
            max(expected_s * 1.5, SELF_TEST_COMMANDED_S),
            cursor,
        )
        return self_test_dict(report.message) if report else self._self_test_from_status()

    def measure(self, sample_ms: int) -> MeasurementOutcome:
        """MEASURE, its RESULT (REF = its SEQ), then RAW, the calibration and the samples.

        UnitRebooted if the unit rebooted before or during any of it: the result's raw data
        lived in RAM, so the measurement must be repeated.
        """
        self._check_boot()
        cursor = self.link.event_cursor()
        self._measured_in = self.boot_id
        try:
            exchange = self._exchange(m.Measure(sample_ms))
        except UnitRefused:
            self._check_boot(ask=True)  # SELF_TEST_FAILED from a unit that rebooted since
            raise
        expected_s = exchange.reply.expected_ms / 1000
        record = self._event_or_reboot(
            lambda e, f: isinstance(e, m.ResultEvent) and f.ref == exchange.seq,
            expected_s * 1.2 + RESULT_MARGIN_S,
            cursor,
        )
        result = m.message_fields(record.message) if record else self._lost_result(auto=False)
        return self._outcome(result)

    def outcome_of(self, result: dict[str, Any]) -> MeasurementOutcome:
        """A RESULT this boot made (the automatic one at power-on) with its RAW, samples and
        calibration, as a measurement's outcome."""
        return self._outcome(result)

    def _outcome(self, result: dict[str, Any]) -> MeasurementOutcome:
        """`result` with its RAW, samples and the calibration, all read in the boot that made
        it: UnitRebooted if the unit rebooted before they were read."""
        self._last_result_id = max(self._last_result_id, result["result_id"])
        try:
            raw = self.raw(result["result_id"])
            samples = self.samples(result["result_id"], raw) if raw else []
            calibration = self.calibration()
        except UnitRefused:
            self._check_boot(ask=True)  # NO_RESULT: the results went with a reboot
            raise
        self._check_boot()
        return MeasurementOutcome(result, raw, calibration, samples)

    def _lost_result(self, *, auto: bool) -> dict[str, Any]:
        """The RESULT event did not come: if the unit is READY in the same boot, the latest
        result is the one the line lost (one host, stop-and-wait); else the unit is lost."""
        status = self._status()
        self._check_boot()
        if status.state != m.State.READY:
            raise UnitLost(
                f"{self.link.url}: no RESULT in time, unit in state {m.enum_name(status.state)}"
            )
        try:
            result = self._exchange(m.GetResult()).reply
        except UnitRefused:
            self._check_boot(ask=True)
            raise
        if (m.ResultFlags.AUTO in result.flags) != auto or result.result_id <= self._last_result_id:
            raise UnitLost(f"{self.link.url}: no RESULT in time, and GET_RESULT has none newer")
        self.notify("warn", f"RESULT {result.result_id} lost on the line; read with GET_RESULT")
        return m.message_fields(result)

    def raw(self, result_id: int) -> list[dict[str, Any]] | None:
        try:
            reply = self._exchange(m.GetRaw(result_id)).reply
        except NakError:
            self._check_boot(ask=True)  # a reboot emptied the results; else there is no RAW
            return None
        return [m.message_fields(position) for position in reply.positions]

    def samples(self, result_id: int, raw: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
        """The 1 Hz samples behind both positions, when the unit keeps them (capability b1)."""
        if m.Capabilities.GET_SAMPLES not in self.capabilities:
            return []
        positions = []
        for position, means in enumerate(raw):
            samples: list[dict[str, Any]] = []
            while len(samples) < means["samples"]:
                count = min(m.SAMPLES_MAX, means["samples"] - len(samples))
                reply = self._exchange(m.GetSamples(result_id, position, len(samples), count)).reply
                if not reply.samples:
                    break
                samples += [m.message_fields(sample) for sample in reply.samples]
            positions.append(samples)
        return positions

    def calibration(self) -> dict[str, Any]:
        return m.message_fields(self._exchange(m.GetCal()).reply)

    def write_calibration(self, eta_deg: float, mu_deg: float) -> dict[str, Any]:
        """SET_CAL, read back with GET_CAL; both must hold the values and the right crc32."""
        written = self._exchange(m.SetCal(eta_deg, mu_deg)).reply
        read_back = self._exchange(m.GetCal()).reply
        expected_crc = m.calibration_crc(eta_deg, mu_deg)
        for name, reply in (("SET_CAL", written), ("GET_CAL", read_back)):
            if (reply.eta_deg, reply.mu_deg, reply.crc32) != (eta_deg, mu_deg, expected_crc):
                raise CalibrationNotStored(
                    f"{self.link.url}: {name} answered eta={reply.eta_deg!r} "
                    f"mu={reply.mu_deg!r} crc32={reply.crc32:#010x}, expected {eta_deg!r}, "
                    f"{mu_deg!r}, {expected_crc:#010x}",
                    m.message_fields(reply),
                )
        return {**m.message_fields(read_back), "verified": True}

    def reestablish(
        self,
        latitude_deg: float,
        serial: str,
        *,
        automatic: AutomaticPolicy = "abort",
        still_since: float | None = None,
    ) -> MeasurementOutcome | None:
        """After a reboot, a reopened port or at a resumed run: the same unit (by serial, when
        one is known), then `recover`; `boot_id` is then the BOOT_ID it runs."""
        info = self.identify()
        if serial and info.serial != serial:
            raise UnitLost(
                f"{self.link.url}: another unit answers (serial {info.serial!r}, "
                f"expected {serial!r})"
            )
        return self.recover(latitude_deg, automatic=automatic, still_since=still_since)

    def recover(
        self,
        latitude_deg: float,
        *,
        automatic: AutomaticPolicy = "abort",
        still_since: float | None = None,
    ) -> MeasurementOutcome | None:
        """The unit READY in the boot it runs now, its latitude set, as at power-on (A.5).

        STATUS at every event and at least every STATUS_POLL_S, and in each state only what
        the ICD allows there: in BOOT, SPIN_UP or READY the latitude, once in the boot; during
        the unit's automatic measurement (capability b0: a measurement in a boot the bench
        has not measured in) its RESULT is waited for (`automatic` "wait") or it is aborted
        ("abort"); a measurement the bench started itself (before a link loss) is aborted;
        a self-test ends by itself. READY counts once the boot has nothing of its own to
        come: a unit with b0 whose self-test passed measures first.

        Returns the automatic measurement, with its RAW, samples and calibration, when it can
        stand for the measurement the loss interrupted: waited for, made with `latitude_deg`,
        not aborted, and begun after `still_since` (host monotonic seconds since which the
        table stands still at a known orientation; None: it does not). Else None. Another
        boot on the way is UnitRebooted: the caller records it and calls again.
        """
        deadline = time.monotonic() + 2 * FIRST_NORTH_S / self.time_scale + WALL_MARGIN_S
        boot = None
        waited = False
        kept = None
        while time.monotonic() < deadline:
            cursor = self.link.event_cursor()
            status = self._status()
            if boot is None:
                boot = self.boot_id = status.boot_id
            elif status.boot_id != boot:
                raise UnitRebooted(status.boot_id)
            if status.state in MEASURING:
                if boot == self._measured_in or automatic == "abort":
                    self._exchange(m.Abort())  # its ABORTED RESULT may be lost: STATUS tells
                elif not waited:
                    waited = True
                    kept = self._automatic_measurement(cursor, latitude_deg, still_since)
                    continue
                if boot != self._measured_in:
                    self._automatic_seen_in = boot
            elif status.state in LATITUDE_STATES:
                # Refused "not now": the automatic measurement began just then; its STATE
                # event ends the wait below at once.
                latitude_set = self._latitude_in == boot or self._latitude_taken(latitude_deg)
                ready = status.state == m.State.READY
                if latitude_set and ready and not self._automatic_to_come(status):
                    return kept
            self._wait_quietly(cursor, STATUS_POLL_S)
        raise UnitLost(f"{self.link.url}: unit did not become READY")

    def _latitude_taken(self, latitude_deg: float) -> bool:
        """SET_LATITUDE in a state that takes it; False if the unit refused it "not now"."""
        try:
            self.set_latitude(latitude_deg, wait_if_busy=False)
        except UnitRefused as refusal:
            if refusal.nak.code not in NOT_NOW:
                raise
            return False
        return True

    def _automatic_to_come(self, status: m.Status) -> bool:
        """READY, but the unit is about to begin its automatic measurement (A.5): it has b0,
        its self-test passed, and neither the bench measured in this boot nor has its
        automatic measurement been seen (by the driver, or as the unit's latest result)."""
        if (
            m.Capabilities.AUTO_MEASURE not in self.capabilities
            or m.StatusFlags.SELF_TEST_PASSED not in status.flags
            or status.boot_id in (self._measured_in, self._automatic_seen_in)
            or status.uptime_ms > FIRST_NORTH_S * 1000  # it would have come by now
        ):
            return False
        if m.StatusFlags.RESULT_AVAILABLE in status.flags:
            latest = self._exchange(m.GetResult()).reply
            if m.ResultFlags.AUTO in latest.flags and latest.result_id > self._last_result_id:
                self._automatic_seen_in = status.boot_id  # it ended before the bench came
                self._last_result_id = latest.result_id
                return False
        return True

    def _automatic_measurement(
        self, cursor: int, latitude_deg: float, still_since: float | None
    ) -> MeasurementOutcome | None:
        """The automatic RESULT of this boot, awaited; with its RAW, samples and calibration
        when it can stand for an interrupted measurement (see `recover`), else None."""
        self._automatic_seen_in = self.boot_id
        record = self._event_or_reboot(
            lambda e, f: isinstance(e, m.ResultEvent) and m.ResultFlags.AUTO in e.flags,
            FIRST_NORTH_S,
            cursor,
        )
        if record is None:
            return None  # lost on the line: when it began is not known, so it is not kept
        result = m.message_fields(record.message)
        self._last_result_id = max(self._last_result_id, result["result_id"])
        began = record.received_at - result["duration_ms"] / 1000 / self.time_scale
        if "ABORTED" in result["flags"]:
            why = "aborted"
        elif result["latitude_deg"] != latitude_deg:
            why = f"made with latitude {result['latitude_deg']} (it began before it was set)"
        elif still_since is None or began < still_since:
            why = "the table was not still at a known orientation all through it"
        else:
            return self._outcome(result)
        self.notify("info", f"automatic RESULT {result['result_id']} not kept: {why}")
        return None

    def _wait_for_ready(self) -> None:
        """STATUS at every event and at least every STATUS_POLL_S until READY, sending
        nothing else: the boot, or an operation under way, ends by itself. Another boot than
        the driver's is UnitRebooted."""
        deadline = time.monotonic() + FIRST_NORTH_S / self.time_scale + WALL_MARGIN_S
        while time.monotonic() < deadline:
            cursor = self.link.event_cursor()
            status = self._status()
            self._check_boot()
            if status.state == m.State.READY:
                return
            self._wait_quietly(cursor, STATUS_POLL_S)
        raise UnitLost(f"{self.link.url}: unit did not become READY")

    def _wait_quietly(self, cursor: int, instrument_s: float) -> None:
        """Sleep until the next event or `instrument_s`, whichever comes first."""
        self._event(lambda e, f: True, instrument_s, cursor, wall_margin_s=0.0)

    def link_counters(self) -> dict[str, Any]:
        """The link's counters, those of every link the port had in this run added in."""
        total = self.link.counters().as_dict()
        for earlier in self._earlier_links:
            total = _added(total, earlier)
        return total

    def close(self) -> None:
        """Close the link for good: an operation still under way ends with UnitLost."""
        self._closed = True
        self.link.close()
        if self._opener is not None:
            self._opener.close()


def _added(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Two counter dicts (nested, as LinkCounters.as_dict gives them) added key by key."""
    return {
        key: _added(value, b[key]) if isinstance(value, dict) else value + b[key]
        for key, value in a.items()
    }


def open_unit(
    port: str,
    baudrate: int,
    *,
    slot: int,
    time_scale: float,
    capture_dir: Path,
    reconnect_s: float = RECONNECT_WINDOW_S,
    reconnect_port: str | None = None,
) -> NorthFinder:
    """Open the unit's link, locked, with a capture of every byte in `capture_dir`; after a
    loss the port is reopened at its path or at `reconnect_port`."""
    # The baud rate in the header lets `northbench decode` replay the line's frame timeouts.
    metadata = {"url": port, "baudrate": baudrate}
    capture = CaptureWriter(fresh_capture_path(capture_dir, slot), metadata)
    opener = PortOpener(port, baudrate, capture=capture, alternate=reconnect_port)
    try:
        link = opener()
    except LinkError as exc:
        capture.close()
        raise UnitLost(f"slot {slot}: {exc}") from None
    return NorthFinder(link, time_scale=time_scale, opener=opener, reconnect_s=reconnect_s)
