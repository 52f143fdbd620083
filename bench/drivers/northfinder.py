"""The north finder driver: the unit's operations (ICD A.3, A.5) on top of a protocol Link.

The driver speaks in instrument time, like the unit: every wait is an instrument duration
turned into wall time with the station's time scale, plus a small wall margin for the host's
own scheduling. It never hides what the unit did: a reboot surfaces as `UnitRebooted`, a
silent or lost unit as `UnitLost` (the run cannot go on: exit 3).
"""

from __future__ import annotations

import contextlib
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.errors import RunAborted
from protocol import messages as m
from protocol.capture import CaptureWriter
from protocol.link import Link, LinkClosed, LinkError, LinkTimeout, NakError

# ICD A.5, instrument seconds, with headroom for a unit that is slow but within spec.
HELLO_AFTER_RESET_S = 2.0
SELF_TEST_REPORT_S = 75.0
FIRST_NORTH_S = 240.0
SELF_TEST_COMMANDED_S = 120.0
RESULT_MARGIN_S = 10.0
# Host scheduling jitter does not scale with the time scale: always allow this much more.
WALL_MARGIN_S = 1.0

Notify = Callable[[str, str], None]
StateCallback = Callable[[str, int], None]


class UnitLost(RunAborted):
    """The unit stopped answering or its port went away."""


class UnitRebooted(Exception):
    """A HELLO with a new BOOT_ID arrived while waiting: the operation was lost."""

    def __init__(self, boot_id: int):
        super().__init__(f"unit rebooted (BOOT_ID {boot_id:#010x})")
        self.boot_id = boot_id


@dataclass
class PowerOnOutcome:
    hello: m.Hello
    info: m.Info
    self_test: dict[str, Any] | None
    auto_result: dict[str, Any] | None
    time_to_first_north_s: float | None


@dataclass
class MeasurementOutcome:
    result: dict[str, Any]
    raw: list[dict[str, Any]] | None
    calibration: dict[str, Any] | None
    samples: list[list[dict[str, Any]]] = field(default_factory=list)


def self_test_dict(report: m.SelfTestReport) -> dict[str, Any]:
    fields = m.message_fields(report)
    return {"passed": bool(report.passed), "faults": fields["faults"]}


def stored_calibration_crc(eta_deg: float, mu_deg: float) -> int:
    """ICD A.3: the unit's crc32 over the 16 stored bytes `<dd`."""
    return zlib.crc32(struct.pack("<dd", eta_deg, mu_deg))


class NorthFinder:
    """One unit on one serial link; `notify` and `on_state` report to the run as it goes."""

    def __init__(self, link: Link, *, slot: int, time_scale: float):
        self.link = link
        self.slot = slot
        self.time_scale = time_scale
        self.capabilities = m.Capabilities(0)
        self.notify: Notify = lambda level, text: None
        self.on_state: StateCallback = lambda state, progress: None
        link.subscribe(self._on_event)
        link.on_boot_id(self._on_boot_id)

    # ------------------------------------------------------------------ plumbing

    def wall(self, instrument_s: float) -> float:
        return instrument_s / self.time_scale + WALL_MARGIN_S

    def _on_event(self, event: m.Packed, frame: Any) -> None:
        if isinstance(event, m.StateChange):
            state = event.state.name if isinstance(event.state, m.State) else str(event.state)
            self.on_state(state, event.progress_pct)
        else:
            fields = ", ".join(f"{k}={v}" for k, v in m.message_fields(event).items())
            self.notify("info", f"{m.msg_name(frame.msg_id)} REF {frame.ref}: {fields}")

    def _on_boot_id(self, old: int | None, new: int) -> None:
        if old is not None:
            self.notify("warn", f"new BOOT_ID {new:#010x} (was {old:#010x})")

    def _exchange(self, command: m.Packed, **kwargs: Any) -> Any:
        """One command; a NAK is the caller's business, a dead link ends the run."""
        try:
            return self.link.exchange(command, **kwargs)
        except NakError as nak:
            self.notify(
                "warn", f"NAK {nak.nak.code!r} for {type(command).__name__}: {nak.nak.text}"
            )
            raise
        except (LinkTimeout, LinkClosed) as exc:
            raise UnitLost(f"{self.link.url}: {exc}") from None
        except LinkError as exc:
            raise UnitLost(f"{self.link.url}: {exc}") from None

    def _wait(
        self, predicate: Callable[[m.Packed, Any], bool], instrument_s: float, since: int, what: str
    ) -> Any:
        try:
            return self.link.wait_for_event(predicate, self.wall(instrument_s), since=since)
        except LinkTimeout:
            raise UnitLost(f"{self.link.url}: no {what} within {instrument_s:g} s") from None
        except LinkError as exc:
            raise UnitLost(f"{self.link.url}: {exc}") from None

    # ------------------------------------------------------------------ operations

    def identify(self) -> m.Info:
        info = self._exchange(m.GetInfo()).reply
        self.capabilities = info.capabilities
        return info

    def power_on(self, latitude_deg: float, *, reset: bool = True) -> PowerOnOutcome:
        """RESET (or a power-up already under way), then A.5 to the first north.

        The latitude goes in during spin-up, as an operator would dial it; the time to first
        north runs from HELLO to the automatic RESULT, in instrument time.
        """
        cursor = self.link.event_cursor()
        if reset:
            self._exchange(m.Reset())
        hello_record = self._wait(
            lambda e, f: isinstance(e, m.Hello), HELLO_AFTER_RESET_S, cursor, "HELLO"
        )
        after_hello = hello_record.index + 1
        self.set_latitude(latitude_deg)
        info = self.identify()
        report = self._wait(
            lambda e, f: isinstance(e, m.SelfTestReport) and f.ref == 0,
            SELF_TEST_REPORT_S,
            after_hello,
            "power-on SELF_TEST_REPORT",
        )
        self_test = self_test_dict(report.message)
        # READY follows the report at 60 s, passed or not (A.6); commands need READY.
        self._wait(
            lambda e, f: isinstance(e, m.StateChange) and e.state == m.State.READY,
            SELF_TEST_REPORT_S,
            after_hello,
            "state READY",
        )
        auto_result = None
        first_north = None
        if self_test["passed"] and m.Capabilities.AUTO_MEASURE in self.capabilities:
            result = self._wait(
                lambda e, f: isinstance(e, m.ResultEvent) and m.ResultFlags.AUTO in e.flags,
                FIRST_NORTH_S,
                after_hello,
                "automatic first RESULT",
            )
            auto_result = m.message_fields(result.message)
            first_north = round(
                (result.received_at - hello_record.received_at) * self.time_scale, 3
            )
        return PowerOnOutcome(hello_record.message, info, self_test, auto_result, first_north)

    def set_latitude(self, latitude_deg: float) -> float:
        return self._exchange(m.SetLatitude(latitude_deg)).reply.latitude_deg

    def probe_latitude(self, latitude_deg: float) -> str:
        """Send an out-of-range latitude; the name of the NAK code, or ACCEPTED if taken."""
        try:
            self._exchange(m.SetLatitude(latitude_deg))
        except NakError as nak:
            code = nak.nak.code
            return code.name if isinstance(code, m.NakCode) else str(code)
        return "ACCEPTED"

    def self_test(self) -> dict[str, Any]:
        cursor = self.link.event_cursor()
        exchange = self._exchange(m.SelfTest())
        expected_s = exchange.reply.expected_ms / 1000
        report = self._wait(
            lambda e, f: isinstance(e, m.SelfTestReport) and f.ref == exchange.seq,
            max(expected_s * 1.5, SELF_TEST_COMMANDED_S),
            cursor,
            "SELF_TEST_REPORT",
        )
        return self_test_dict(report.message)

    def measure(self, sample_ms: int) -> MeasurementOutcome:
        """MEASURE, its RESULT (REF = its SEQ), then RAW, the calibration and the samples."""
        cursor = self.link.event_cursor()
        exchange = self._exchange(m.Measure(sample_ms))
        expected_s = exchange.reply.expected_ms / 1000
        record = self._wait(
            lambda e, f: (
                (isinstance(e, m.ResultEvent) and f.ref == exchange.seq) or isinstance(e, m.Hello)
            ),
            expected_s * 1.2 + RESULT_MARGIN_S,
            cursor,
            "RESULT",
        )
        if isinstance(record.message, m.Hello):
            raise UnitRebooted(record.message.boot_id)
        result = m.message_fields(record.message)
        raw = self.raw(result["result_id"])
        samples = self.samples(result["result_id"], raw) if raw else []
        return MeasurementOutcome(result, raw, self.calibration(), samples)

    def raw(self, result_id: int) -> list[dict[str, Any]] | None:
        try:
            reply = self._exchange(m.GetRaw(result_id)).reply
        except NakError:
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
        expected_crc = stored_calibration_crc(eta_deg, mu_deg)
        for name, reply in (("SET_CAL", written), ("GET_CAL", read_back)):
            if (reply.eta_deg, reply.mu_deg, reply.crc32) != (eta_deg, mu_deg, expected_crc):
                raise RunAborted(
                    f"{self.link.url}: {name} answered eta={reply.eta_deg!r} "
                    f"mu={reply.mu_deg!r} crc32={reply.crc32:#010x}, expected {eta_deg!r}, "
                    f"{mu_deg!r}, {expected_crc:#010x}"
                )
        return {**m.message_fields(read_back), "verified": True}

    def recover(self, latitude_deg: float) -> None:
        """After a reboot: latitude again, wait for READY, abort the automatic measurement."""
        self.set_latitude(latitude_deg)
        for _ in range(int(FIRST_NORTH_S)):
            status = self._exchange(m.GetStatus()).reply
            if status.state == m.State.READY:
                return
            if status.state in (m.State.SAMPLING_A, m.State.INDEXING, m.State.SAMPLING_B):
                cursor = self.link.event_cursor()
                self._exchange(m.Abort())
                self._wait(
                    lambda e, f: isinstance(e, m.ResultEvent) and m.ResultFlags.ABORTED in e.flags,
                    RESULT_MARGIN_S,
                    cursor,
                    "ABORTED RESULT",
                )
                continue
            cursor = self.link.event_cursor()
            self._wait_quietly(cursor, 1.0)
        raise UnitLost(f"{self.link.url}: unit did not become READY after a reboot")

    def _wait_quietly(self, cursor: int, instrument_s: float) -> None:
        """Sleep until the next event or `instrument_s`, whichever comes first."""
        with contextlib.suppress(LinkTimeout):
            self.link.wait_for_event(
                lambda e, f: True, instrument_s / self.time_scale, since=cursor
            )

    def link_counters(self) -> dict[str, Any]:
        return self.link.counters().as_dict()

    def close(self) -> None:
        self.link.close()


def open_unit(
    port: str, baudrate: int, *, slot: int, time_scale: float, capture_dir: Path
) -> NorthFinder:
    """Open the unit's link with a capture of every byte in `capture_dir`."""
    capture = CaptureWriter(capture_dir / f"capture-slot{slot}.nbcap")
    try:
        link = Link(port, baudrate, capture=capture)
    except LinkError as exc:
        capture.close()
        raise UnitLost(f"slot {slot}: {exc}") from None
    return NorthFinder(link, slot=slot, time_scale=time_scale)
