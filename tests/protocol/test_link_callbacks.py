"""The link's callbacks run off the reader thread; a capture that fails closes the link."""

from __future__ import annotations

import errno
import logging
import os
import re
import struct
import threading
import time

import pytest
from icd_part_a import icd_frame
from pty_unit import BOOT_ID, PtyUnit, until

from protocol import messages as m
from protocol.capture import CaptureWriter, Direction
from protocol.device import IncomingCommand
from protocol.link import CLOSE_DRAIN_S, LinkClosed

# ICD A.1 FLAGS and A.3 ids and layouts, written out from the ICD.
RESP, EVENT = 0x01, 0x02
GET_STATUS, HELLO, STATE = 0x0007, 0x0081, 0x0082
READY, SAMPLING_A = 3, 5
SLOW_CALLBACK_S = 0.2


def state_event(seq: int, state: int, uptime_ms: int, ref: int = 0) -> bytes:
    return icd_frame(EVENT, STATE, seq, ref, struct.pack("<BBI", state, 0, uptime_ms))


def hello_event(seq: int, boot_id: int) -> bytes:
    payload = struct.pack("<I16s16sB", boot_id, b"NF-0007", b"3.2.1", 1)
    return icd_frame(EVENT, HELLO, seq, 0, payload)


def status_reply(seq: int, ref: int, uptime_ms: int) -> bytes:
    payload = struct.pack("<BBHIIIdfH", READY, 0, 0, BOOT_ID, uptime_ms, 0, 31.2, 25.0, 0)
    return icd_frame(RESP, GET_STATUS, seq, ref, payload)


def test_a_slow_callback_delays_neither_a_reply_nor_a_frame_split_across_reads(pty_unit, open_link):
    """An event, then the reply in two halves 20 ms apart, while the event's callback sleeps.

    Were the callback run on the reader thread, the second half would be read 200 ms after
    the first, past the receiver's 50 ms stale timeout, and the reply would be dropped.
    """

    def event_then_split_reply(unit: PtyUnit, command: IncomingCommand) -> None:
        reply = status_reply(2, command.frame.seq, uptime_ms=4242)
        unit.write(state_event(1, SAMPLING_A, 1000, ref=command.frame.seq) + reply[:20])
        time.sleep(0.02)
        unit.write(reply[20:])

    link = open_link(pty_unit(event_then_split_reply), timeout_s=1.0, retries=0)
    seen = []

    def slow(event: m.Packed, frame) -> None:
        time.sleep(SLOW_CALLBACK_S)
        seen.append(event)

    link.subscribe(slow)
    started = time.monotonic()
    reply = link.request(m.GetStatus())
    elapsed = time.monotonic() - started
    assert reply.uptime_ms == 4242
    assert elapsed < SLOW_CALLBACK_S * 0.75
    assert link.counters().decoder.timeouts == 0
    assert until(lambda: seen)
    assert seen == [m.StateChange(m.State.SAMPLING_A, 0, 1000)]


def test_callbacks_see_events_and_boot_ids_in_arrival_order(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit)
    calls = []

    def on_event(event: m.Packed, frame) -> None:
        time.sleep(0.01)  # slow enough for the later notifications to queue up behind it
        calls.append(("event", frame.msg_id, frame.seq))

    link.subscribe(on_event)
    link.on_boot_id(lambda old, new: calls.append(("boot", old, new)))
    unit.write(
        hello_event(1, 0xA)
        + state_event(2, READY, 10)
        + hello_event(1, 0xB)  # a reboot: the new boot numbers from 1 again
        + state_event(2, READY, 20)
    )
    assert until(lambda: len(calls) == 6)
    assert calls == [
        ("boot", None, 0xA),
        ("event", HELLO, 1),
        ("event", STATE, 2),
        ("boot", 0xA, 0xB),
        ("event", HELLO, 1),
        ("event", STATE, 2),
    ]


def test_a_failing_callback_is_logged_and_the_others_carry_on(pty_unit, open_link, caplog):
    unit = pty_unit()
    link = open_link(unit)
    seen = []

    def broken(event: m.Packed, frame) -> None:
        raise ZeroDivisionError("a bug in the bench")

    link.subscribe(broken)
    link.subscribe(lambda event, frame: seen.append(frame.seq))
    with caplog.at_level(logging.ERROR, logger="protocol.link"):
        unit.write(state_event(1, READY, 10) + state_event(2, READY, 20))
        assert until(lambda: len(seen) == 2)
    assert seen == [1, 2]
    failures = [r for r in caplog.records if r.exc_info and r.exc_info[0] is ZeroDivisionError]
    assert len(failures) == 2
    assert link.request(m.GetStatus()).boot_id == BOOT_ID  # the link itself is unharmed


def test_an_unsubscribed_callback_is_not_called_for_events_already_queued(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit)
    first_started, release = threading.Event(), threading.Event()
    late = []

    def blocking(event: m.Packed, frame) -> None:
        first_started.set()
        assert release.wait(2.0)

    link.subscribe(blocking)
    unsubscribe = link.subscribe(lambda event, frame: late.append(frame.seq))
    unit.write(state_event(1, READY, 10) + state_event(2, READY, 20))
    assert first_started.wait(2.0)
    assert until(lambda: link.counters().events == 2)  # both queued behind the blocked one
    unsubscribe()
    release.set()
    link.close()
    assert late == []


def test_a_callback_cannot_send_a_command(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit)
    outcome = []

    def impatient(event: m.Packed, frame) -> None:
        try:
            link.request(m.GetStatus())
        except RuntimeError as exc:
            outcome.append(exc)

    link.subscribe(impatient)
    unit.write(state_event(1, READY, 10))
    assert until(lambda: outcome)
    assert link.counters().commands == 0


def test_close_runs_the_callbacks_already_queued(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit)
    seen = []

    def slowish(event: m.Packed, frame) -> None:
        time.sleep(0.05)
        seen.append(frame.seq)

    link.subscribe(slowish)
    unit.write(b"".join(state_event(seq, READY, seq) for seq in (1, 2, 3)))
    assert until(lambda: link.counters().events == 3)
    link.close()
    assert seen == [1, 2, 3]


def test_close_returns_in_time_with_a_callback_blocked(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit)
    blocked, release = threading.Event(), threading.Event()
    seen = []

    def stuck(event: m.Packed, frame) -> None:
        seen.append(frame.seq)
        blocked.set()
        release.wait(10.0)

    link.subscribe(stuck)
    link.subscribe(lambda event, frame: seen.append(("second", frame.seq)))
    try:
        unit.write(state_event(1, READY, 10) + state_event(2, READY, 20))
        assert blocked.wait(2.0)
        assert until(lambda: link.counters().events == 2)
        started = time.monotonic()
        link.close()
        assert time.monotonic() - started < CLOSE_DRAIN_S + 1.0
    finally:
        release.set()
    time.sleep(0.05)  # the blocked callback returns: no callback may start after close()
    assert seen == [1]


class FailingCapture(CaptureWriter):
    """A capture whose file fails with `error` when bytes of `direction` are recorded."""

    def __init__(self, path, direction: Direction, error: Exception):
        super().__init__(path)
        self.direction, self.error = direction, error

    def write(self, direction: Direction, t: float, data: bytes) -> None:
        if direction == self.direction:
            raise self.error
        super().write(direction, t, data)


@pytest.mark.parametrize("direction", ["tx", "rx"])
def test_a_capture_that_cannot_be_written_closes_the_link(pty_unit, open_link, tmp_path, direction):
    path = tmp_path / "full.nbcap"
    disk_full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    with FailingCapture(path, direction, disk_full) as capture:
        link = open_link(pty_unit(), capture=capture, timeout_s=5.0, retries=0)
        started = time.monotonic()
        with pytest.raises(LinkClosed, match=re.escape(str(path))) as raised:
            link.request(m.GetStatus())
        assert time.monotonic() - started < 2.0  # woken, not left to time out
        assert os.strerror(errno.ENOSPC) in str(raised.value)
        with pytest.raises(LinkClosed, match=re.escape(str(path))):
            link.request(m.GetStatus())


def test_an_unexpected_error_in_the_reader_closes_the_link(pty_unit, open_link, tmp_path):
    bug = ValueError("not an OSError")
    with FailingCapture(tmp_path / "bug.nbcap", "rx", bug) as capture:
        link = open_link(pty_unit(), capture=capture, timeout_s=5.0, retries=0)
        with pytest.raises(LinkClosed, match="not an OSError"):
            link.request(m.GetStatus())
