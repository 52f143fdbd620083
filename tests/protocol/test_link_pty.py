"""The host link against a unit on a real pty pair (and once over socket://)."""

from __future__ import annotations

import json
import socket
import struct
import threading
import time

import pytest
from icd_part_a import icd_frame
from pty_unit import BAUD, BOOT_ID, CANNED, PtyUnit, answer, until

from protocol import messages as m
from protocol.capture import CaptureWriter, read_capture
from protocol.decode import main as decode_main
from protocol.device import DeviceEndpoint, IncomingCommand
from protocol.frame import FrameDecoder
from protocol.link import EventsLost, Link, LinkClosed, LinkTimeout, NakError

QUICK = 0.1  # s: a per-attempt timeout the tests can afford to run out


def status(uptime_ms: int, boot_id: int = BOOT_ID) -> m.Status:
    return m.Status(m.State.READY, 0, m.StatusFlags(0), boot_id, uptime_ms, 0, 31.2, 25.0, 0)


def test_a_command_gets_its_reply_and_the_counters_follow(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit, first_seq=1)
    info = link.request(m.GetInfo())
    assert info == CANNED[m.GetInfo]
    assert link.boot_id == BOOT_ID
    assert bytes(unit.received) == bytes.fromhex("a55a010001000100000000000f8c64328ea0")
    counters = link.counters()
    assert (counters.commands, counters.bytes_tx, counters.decoder.frames) == (1, 18, 1)
    assert counters.bytes_rx == 18 + struct.calcsize("<16s16sBBHI")  # frame overhead + INFO
    assert counters.as_dict()["decoder"]["frames"] == 1


def test_seq_wraps_from_65535_to_1(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit, first_seq=65535)
    link.request(m.GetStatus())
    link.request(m.GetStatus())
    assert [c.frame.seq for c in unit.executed] == [65535, 1]


def test_a_nak_raises_nak_error_carrying_it(pty_unit, open_link):
    def refuse(unit: PtyUnit, command: IncomingCommand) -> None:
        unit.endpoint.nak(command, m.NakCode.SELF_TEST_FAILED, 0, "self-test failed")

    link = open_link(pty_unit(refuse))
    with pytest.raises(NakError) as raised:
        link.request(m.Measure(60000))
    assert raised.value.nak == m.Nak(
        m.MsgId.MEASURE, m.NakCode.SELF_TEST_FAILED, 0, "self-test failed"
    )
    assert link.counters().naks == 1


def test_a_retransmission_is_executed_once_and_answered_twice(pty_unit, open_link, tmp_path):
    def slow_first(unit: PtyUnit, command: IncomingCommand) -> None:
        if len(unit.executed) == 1:
            assert unit.input_pending(2.0)  # answer only once the host has retransmitted
        unit.endpoint.reply(command, status(len(unit.executed)))

    unit = pty_unit(slow_first)
    capture = CaptureWriter(tmp_path / "retx.nbcap")
    link = open_link(unit, timeout_s=QUICK, retries=2, capture=capture, first_seq=300)
    exchange = link.exchange(m.GetStatus())
    assert exchange.seq == 300 and exchange.reply.uptime_ms == 1
    assert until(lambda: link.counters().unmatched_replies == 1)
    counters = link.counters()
    assert (counters.retransmissions, counters.commands, counters.timeouts) == (1, 1, 0)
    # The unit got the identical bytes twice, executed them once, replayed its reply once.
    assert bytes(unit.received) == icd_frame(0x00, 0x0007, 300, 0, b"") * 2
    assert (len(unit.executed), unit.endpoint.replays) == (1, 1)
    link.close()
    capture.close()
    rx = b"".join(
        r.data for r in read_capture(tmp_path / "retx.nbcap").records if r.direction == "rx"
    )
    first, second = FrameDecoder().feed(rx, now=0.0)
    assert first == second and first.ref == 300 and first.seq == 1


def test_a_reply_after_its_timeout_is_unmatched_not_taken_for_the_next(pty_unit, open_link):
    def late_first(unit: PtyUnit, command: IncomingCommand) -> None:
        if len(unit.executed) == 1:
            assert unit.input_pending(2.0)  # hold the reply until the next command is sent
        unit.endpoint.reply(command, status(len(unit.executed)))

    link = open_link(pty_unit(late_first), timeout_s=QUICK, retries=0)
    with pytest.raises(LinkTimeout):
        link.request(m.GetStatus())
    second = link.request(m.GetStatus(), timeout_s=2.0)
    assert second.uptime_ms == 2  # the second execution's reply, not the first's
    counters = link.counters()
    assert (counters.timeouts, counters.unmatched_replies) == (1, 1)


@pytest.mark.parametrize("command", [m.Reset(), m.PowerOff()])
def test_reset_and_power_off_are_never_retransmitted(pty_unit, open_link, command):
    unit = pty_unit(lambda unit, command: None)  # a unit that never answers
    link = open_link(unit, timeout_s=QUICK, retries=3)
    with pytest.raises(LinkTimeout):
        link.request(command)
    time.sleep(0.05)
    assert len(unit.received) == 18
    assert link.counters().retransmissions == 0


def test_events_are_delivered_while_a_command_is_outstanding(pty_unit, open_link):
    host_saw_event = threading.Event()

    def measure(unit: PtyUnit, command: IncomingCommand) -> None:
        unit.endpoint.event(m.StateChange(m.State.SAMPLING_A, 0, 5000), ref=command.frame.seq)
        # The reply waits for the host to have seen the event: it must come through meanwhile.
        unit.endpoint.reply(command, m.Accepted(int(host_saw_event.wait(2.0)), 106000))

    link = open_link(pty_unit(measure), timeout_s=3.0, retries=0)
    seen = []

    def on_event(event: m.Packed, frame) -> None:
        seen.append((event, frame.ref))
        host_saw_event.set()

    link.subscribe(on_event)
    exchange = link.exchange(m.Measure())
    assert exchange.reply.accepted == 1
    assert seen == [(m.StateChange(m.State.SAMPLING_A, 0, 5000), exchange.seq)]
    assert link.counters().events == 1


def test_an_event_that_came_before_the_wait_is_found_from_the_cursor(pty_unit, open_link):
    result = m.ResultEvent(41, 123.5, 0.5, -0.25, 31.2, 106000, m.ResultFlags.VALID, 0.125)

    def measure(unit: PtyUnit, command: IncomingCommand) -> None:
        unit.endpoint.reply(command, m.Accepted(1, 106000))
        unit.endpoint.event(m.StateChange(m.State.SAMPLING_A, 0, 1), ref=command.frame.seq)
        unit.endpoint.event(result, ref=command.frame.seq)

    link = open_link(pty_unit(measure))
    cursor = link.event_cursor()
    exchange = link.exchange(m.Measure(1000))
    assert until(lambda: link.counters().events == 2)  # both arrived before anyone waits
    record = link.wait_for_event(
        lambda event, frame: isinstance(event, m.ResultEvent) and frame.ref == exchange.seq,
        timeout_s=1.0,
        since=cursor,
    )
    assert record.message == result and record.index == cursor + 1
    assert [r.message for r in link.events_since(cursor)][1] == result
    with pytest.raises(LinkTimeout):
        link.wait_for_event(lambda event, frame: True, timeout_s=0.05, since=record.index + 1)


def test_events_lost_from_a_short_history_are_reported(pty_unit, open_link):
    unit = pty_unit()
    link = open_link(unit, event_history=2)
    for uptime in range(3):
        unit.endpoint.event(m.StateChange(m.State.BOOT, 0, uptime))
    assert until(lambda: link.counters().events == 3)
    with pytest.raises(EventsLost):
        link.wait_for_event(lambda event, frame: True, timeout_s=0.1, since=0)


def test_a_new_boot_id_is_surfaced(pty_unit, open_link):
    current = {"boot_id": BOOT_ID}

    def unit_with_reboots(unit: PtyUnit, command: IncomingCommand) -> None:
        if isinstance(command.message, m.Reset):
            unit.endpoint.reply(command, m.Empty())
            unit.endpoint.reboot()
            current["boot_id"] = 0x2222_0002
            unit.endpoint.event(m.Hello(current["boot_id"], "NF-0007", "3.2.1", 1))
        else:
            unit.endpoint.reply(command, status(1, current["boot_id"]))

    unit = pty_unit(unit_with_reboots)
    link = open_link(unit)
    changes = []
    link.on_boot_id(lambda old, new: changes.append((old, new)))
    unit.endpoint.event(m.Hello(BOOT_ID, "NF-0007", "3.2.1", 1))
    link.wait_for_event(lambda event, frame: isinstance(event, m.Hello), 2.0, since=0)
    link.request(m.GetStatus())  # the same BOOT_ID: nothing new
    cursor = link.event_cursor()
    link.request(m.Reset())
    hello = link.wait_for_event(lambda event, frame: isinstance(event, m.Hello), 2.0, since=cursor)
    assert hello.frame.seq == 1  # the rebooted unit numbers from 1 again
    # A reboot whose HELLO was lost shows in the next STATUS.
    unit.endpoint.reboot()
    current["boot_id"] = 0x3333_0003
    link.request(m.GetStatus())
    assert until(lambda: len(changes) == 3)  # callbacks run on the link's dispatcher thread
    assert changes == [(None, BOOT_ID), (BOOT_ID, 0x2222_0002), (0x2222_0002, 0x3333_0003)]
    assert link.boot_id == 0x3333_0003
    assert link.counters().boot_id_changes == 2


def test_a_dead_port_raises_link_closed(pty_unit, open_link):
    def unplug(unit: PtyUnit, command: IncomingCommand) -> None:
        unit.hang_up()

    link = open_link(pty_unit(unplug), timeout_s=5.0)
    started = time.monotonic()
    with pytest.raises(LinkClosed):
        link.request(m.GetStatus())
    assert time.monotonic() - started < 2.0
    with pytest.raises(LinkClosed):
        link.request(m.GetStatus())


def test_capture_then_decode_prints_the_frames(pty_unit, open_link, tmp_path, capsys):
    unit = pty_unit()
    path = tmp_path / "session.nbcap"
    capture = CaptureWriter(path, {"url": unit.path, "baudrate": BAUD})
    link = open_link(unit, capture=capture, first_seq=100)
    link.request(m.GetInfo())
    link.request(m.SetLatitude(31.2))
    cursor = link.event_cursor()
    unit.endpoint.event(m.StateChange(m.State.READY, 100, 60000))
    link.wait_for_event(lambda event, frame: True, 2.0, since=cursor)
    link.close()
    capture.close()
    assert decode_main([str(path)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    frames, last = lines[:-1], lines[-1]
    assert [(f["direction"], f["kind"], f["msg_id"], f["seq"], f["ref"]) for f in frames] == [
        ("tx", "command", "GET_INFO", 100, 0),
        ("rx", "reply", "GET_INFO", 1, 100),
        ("tx", "command", "SET_LATITUDE", 101, 0),
        ("rx", "reply", "SET_LATITUDE", 2, 101),
        ("rx", "event", "STATE", 3, 0),
    ]
    assert frames[1]["fields"]["serial"] == "NF-0007"
    assert frames[2]["fields"] == frames[3]["fields"] == {"latitude_deg": 31.2}
    assert frames[4]["fields"] == {"state": "READY", "progress_pct": 100, "uptime_ms": 60000}
    times = [f["t_s"] for f in frames]
    assert times == sorted(times) and times[0] >= 0
    assert (last["counters"]["tx"]["frames"], last["counters"]["rx"]["frames"]) == (2, 3)


def test_a_socket_url_works_like_a_tty(open_link):
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def serve() -> None:
        connection, _ = server.accept()
        endpoint = DeviceEndpoint(connection.sendall)
        with connection:
            while data := connection.recv(4096):
                for command in endpoint.feed(data):
                    endpoint.reply(command, status(77))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    with server, Link(f"socket://127.0.0.1:{port}", timeout_s=2.0) as link:
        assert link.request(m.GetStatus()).uptime_ms == 77
    thread.join(timeout=2)


def test_a_reply_or_event_is_not_a_command(pty_unit, open_link):
    link = open_link(pty_unit(answer))
    with pytest.raises(TypeError):
        link.request(status(1))
