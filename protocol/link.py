"""The host's end of the serial link (ICD A.2): stop-and-wait commands, events, boot detection.

One reader thread owns the port's input: it decodes frames, hands the reply of the command
outstanding to the thread waiting in `request()`, counts and drops replies that match
nothing, and records every event in a bounded history. It never runs a subscriber: a slow
callback would stop it reading, and the second half of a frame read late is dropped as
stale by the receiver. Callbacks are queued instead, in arrival order, to one dispatcher
thread per link. Waiting for an event is a scan of the history from a cursor the caller
took *before* sending the command that causes the event, so an event that arrives before
the caller starts waiting is never lost.
"""

from __future__ import annotations

import itertools
import logging
import queue
import random
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any

import serial

from protocol.capture import CaptureWriter, Direction
from protocol.closing import Closing
from protocol.frame import (
    MAX_PAYLOAD,
    MIN_FRAME_SIZE,
    DecoderCounters,
    Frame,
    FrameDecoder,
    encode_frame,
    next_seq,
    transfer_time_s,
)
from protocol.messages import (
    COMMANDS,
    Hello,
    Info,
    MessageError,
    MsgId,
    Nak,
    Packed,
    Status,
    decode_message,
    enum_name,
)

log = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 0.5  # per attempt, on top of the wire time of the command and a full reply
DEFAULT_RETRIES = 2
DEFAULT_EVENT_HISTORY = 1024
# A.6: the replay memory does not survive a reboot, so these two are sent once only.
NEVER_RETRANSMITTED = frozenset({MsgId.RESET, MsgId.POWER_OFF})
_READ_POLL_S = 0.1  # how often an idle reader wakes to notice close()
# How long close() lets the callbacks of events already received run before dropping the rest.
CLOSE_DRAIN_S = 1.0


class LinkError(Exception):
    """The link cannot be opened or used."""


class LinkTimeout(LinkError):
    """No matching reply (or event) in time, after every allowed retransmission."""


class LinkClosed(LinkError):
    """The port went away (or close() was called); nothing more can be sent or received."""


class EventsLost(LinkError):
    """The events after the cursor given have already left the bounded history."""


class NakError(LinkError):
    """The unit refused the command; `nak` says why."""

    def __init__(self, nak: Nak, command: Packed):
        super().__init__(
            f"{type(command).__name__} refused: NAK {enum_name(nak.code)}, detail {nak.detail}, "
            f"{nak.text!r}"
        )
        self.nak = nak
        self.command = command


class BadReply(LinkError):
    """The reply matched the command but its payload cannot be read (too short, unknown)."""

    def __init__(self, frame: Frame, reason: str):
        super().__init__(reason)
        self.frame = frame


@dataclass(frozen=True)
class Exchange:
    """One completed command: what was sent with which SEQ, and the reply with its frame."""

    command: Packed
    seq: int
    reply: Packed
    frame: Frame


@dataclass(frozen=True)
class EventRecord:
    """An event as kept in the history; `index + 1` is the cursor just after it."""

    index: int
    message: Packed
    frame: Frame
    received_at: float  # host monotonic seconds


@dataclass(frozen=True)
class LinkCounters:
    decoder: DecoderCounters
    commands: int = 0
    retransmissions: int = 0
    timeouts: int = 0  # commands that got no reply after all their attempts
    unmatched_replies: int = 0
    naks: int = 0
    events: int = 0
    boot_id_changes: int = 0  # changes from a known BOOT_ID; the first one seen is not counted
    undecodable: int = 0  # frames that passed their CRCs but whose payload cannot be read
    ignored_commands: int = 0  # command frames arriving at the host (an echoing adapter)
    bytes_tx: int = 0
    bytes_rx: int = 0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Pending:
    seq: int
    msg_id: int
    frame: Frame | None = None
    message: Packed | None = None
    error: str | None = None


EventCallback = Callable[[Packed, Frame], None]
BootIdCallback = Callable[[int | None, int], None]
# One queued notification: the callbacks registered when it arrived, the list they must
# still be in when their turn comes (an unsubscribed callback is not called), the arguments.
_Call = tuple[list[Any], list[Any], tuple[Any, ...]]


def _gateway_hint(url: str, error: Exception) -> str:
    """What to change when an RFC 2217 gateway (ser2net) cannot set modem lines that its port
    does not have (a pty, many USB adapters): pyserial waits for that option and gives up."""
    if url.startswith("rfc2217://") and "ign_set_control" not in url and "option" in str(error):
        return "; a gateway port without modem lines needs rfc2217://HOST:PORT?ign_set_control"
    return ""


class Link(Closing):
    """A host link to one north finder over any pyserial URL (a tty path, socket://, ...).

    Callbacks run, one at a time and in arrival order, on the link's dispatcher thread, so a
    slow one delays the callbacks after it but never a reply or an event's arrival in the
    history. They must not call `request()`: a command from inside the notification stream
    would hold up every later callback for a round trip (or its retransmissions).
    A `capture` is written to, not closed: it belongs to the caller; a capture that cannot be
    written closes the link, since a run must not go on without its evidence.
    """

    def __init__(
        self,
        url: str,
        baudrate: int = 115200,
        capture: CaptureWriter | None = None,
        *,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
        event_history: int = DEFAULT_EVENT_HISTORY,
        first_seq: int | None = None,
    ):
        if first_seq is not None and not 1 <= first_seq <= 0xFFFF:
            raise ValueError(f"first_seq must be 1..65535, not {first_seq!r}")
        try:
            self._port = serial.serial_for_url(url, baudrate=baudrate, timeout=_READ_POLL_S)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {url}: {exc}{_gateway_hint(url, exc)}") from None
        self.url = url
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.retries = retries
        self._capture = capture
        self._decoder = FrameDecoder(baudrate)  # the reader thread's alone
        self._decoder_counters = self._decoder.counters
        # A random start makes a replay of the previous session's last command, with the
        # same SEQ and the same bytes, improbable (A.2 replay rule; see SPEC.md).
        self._seq = (first_seq if first_seq is not None else random.randint(1, 0xFFFF)) - 1
        self._request_lock = threading.Lock()  # stop-and-wait: one command outstanding
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._pending: _Pending | None = None
        self._events: deque[EventRecord] = deque(maxlen=event_history)
        self._event_index = 0
        self._subscribers: list[EventCallback] = []
        self._boot_id_callbacks: list[BootIdCallback] = []
        self._boot_id: int | None = None
        self._closed: str | None = None
        self._stopping = False
        self._calls: queue.SimpleQueue[_Call | None] = queue.SimpleQueue()  # None: no more
        self._calls_dropped = False  # set by close() once it stops waiting for the callbacks
        self._counts = dict.fromkeys(
            (field.name for field in fields(LinkCounters) if field.name != "decoder"), 0
        )
        self._dispatcher = threading.Thread(
            target=self._run_callbacks, name=f"link callbacks {url}", daemon=True
        )
        self._reader = threading.Thread(target=self._read_loop, name=f"link {url}", daemon=True)
        self._dispatcher.start()
        self._reader.start()

    # Commands.

    def request(
        self, command: Packed, timeout_s: float | None = None, retries: int | None = None
    ) -> Packed:
        """Send `command` and return its reply message (see `exchange`)."""
        return self.exchange(command, timeout_s, retries).reply

    def exchange(
        self, command: Packed, timeout_s: float | None = None, retries: int | None = None
    ) -> Exchange:
        """Send `command`, wait for its reply, retransmitting the same bytes on a timeout.

        Raises NakError for a NAK, LinkTimeout when every attempt timed out, LinkClosed when
        the port is gone, BadReply for a matching reply that cannot be decoded. RESET and
        POWER_OFF are never retransmitted.
        """
        if threading.current_thread() is self._dispatcher:
            raise RuntimeError("request() from a link callback would hold up every later one")
        msg_id = getattr(command, "MSG_ID", None)
        if msg_id not in COMMANDS or type(command) is not COMMANDS[msg_id][0]:
            raise TypeError(f"{type(command).__name__} is not a command of ICD A.3")
        retries = self.retries if retries is None else retries
        attempts = 1 + (0 if msg_id in NEVER_RETRANSMITTED else retries)
        with self._request_lock:
            self._seq = next_seq(self._seq)
            data = encode_frame(Frame(0, msg_id, self._seq, 0, command.encode()))
            # Each attempt waits for the command's own wire time and a full-size reply's too,
            # so the defaults hold at 38400 baud as well as on a pty.
            wire_s = transfer_time_s(len(data) + MIN_FRAME_SIZE + MAX_PAYLOAD, self.baudrate)
            wait_s = (self.timeout_s if timeout_s is None else timeout_s) + wire_s
            pending = _Pending(self._seq, msg_id)
            with self._lock:
                self._check_open()
                self._pending = pending
                self._counts["commands"] += 1
            try:
                for attempt in range(attempts):
                    if attempt:
                        self._count("retransmissions")
                    self._write(data)
                    if self._await_reply(pending, wait_s):
                        break
                else:
                    self._count("timeouts")
                    raise LinkTimeout(
                        f"no reply to {type(command).__name__} (SEQ {pending.seq}) after "
                        f"{attempts} attempt(s) of {wait_s:.3f} s"
                    )
            finally:
                with self._lock:
                    self._pending = None
        assert pending.frame is not None
        if pending.message is None:
            raise BadReply(pending.frame, f"reply to {type(command).__name__}: {pending.error}")
        if isinstance(pending.message, Nak):
            self._count("naks")
            raise NakError(pending.message, command)
        return Exchange(command, pending.seq, pending.message, pending.frame)

    def _await_reply(self, pending: _Pending, wait_s: float) -> bool:
        deadline = time.monotonic() + wait_s
        with self._lock:
            while pending.frame is None:
                self._check_open()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
        return True

    def _write(self, data: bytes) -> None:
        self._record("tx", time.monotonic(), data)
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            self._fail(f"write failed: {exc}")
            raise LinkClosed(f"{self.url}: write failed: {exc}") from None
        self._count("bytes_tx", len(data))

    def _record(self, direction: Direction, now: float, data: bytes) -> None:
        """Append `data` to the capture; a capture that fails (disk full) closes the link."""
        if self._capture is None or not data:
            return
        try:
            self._capture.write(direction, now, data)
        except OSError as exc:
            reason = f"capture {self._capture.path} failed: {exc}"
            self._fail(reason)
            raise LinkClosed(f"{self.url}: {reason}") from None

    # Events and boot detection.

    def subscribe(self, callback: EventCallback) -> Callable[[], None]:
        """Call `callback(event, frame)` for every event from now on; returns the unsubscriber.

        An unsubscribed callback is not called again, not even for events already queued.
        """
        with self._lock:
            self._subscribers.append(callback)
        return lambda: self._remove(self._subscribers, callback)

    def on_boot_id(self, callback: BootIdCallback) -> Callable[[], None]:
        """Call `callback(old, new)` whenever a new BOOT_ID is seen (old is None the first time)."""
        with self._lock:
            self._boot_id_callbacks.append(callback)
        return lambda: self._remove(self._boot_id_callbacks, callback)

    def _remove(self, callbacks: list[Any], callback: Any) -> None:
        with self._lock:
            if callback in callbacks:
                callbacks.remove(callback)

    @property
    def boot_id(self) -> int | None:
        """The BOOT_ID last seen in HELLO, INFO or STATUS; None before any."""
        with self._lock:
            return self._boot_id

    def event_cursor(self) -> int:
        """A position in the event history: take it before sending what causes the event."""
        with self._lock:
            return self._event_index

    def events_since(self, cursor: int) -> list[EventRecord]:
        """Every event received at or after `cursor`, oldest first."""
        with self._lock:
            return self._history_from(cursor)

    def wait_for_event(
        self, predicate: Callable[[Packed, Frame], bool], timeout_s: float, *, since: int
    ) -> EventRecord:
        """The first event at or after cursor `since` for which `predicate(event, frame)` holds.

        Raises LinkTimeout if none comes within `timeout_s`, LinkClosed if the port dies first,
        EventsLost if the history no longer reaches back to `since`.
        """
        deadline = time.monotonic() + timeout_s
        cursor = since
        while True:
            with self._lock:
                records = self._history_from(cursor)
                if not records:
                    self._check_open()
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        raise LinkTimeout(f"no matching event within {timeout_s} s")
                    self._changed.wait(remaining)
                    continue
            # The predicate runs without the lock, so it may use the link itself.
            for record in records:
                if predicate(record.message, record.frame):
                    return record
            cursor = records[-1].index + 1

    def _history_from(self, cursor: int) -> list[EventRecord]:
        oldest = self._event_index - len(self._events)
        if cursor < oldest:
            raise EventsLost(f"events {cursor}..{oldest - 1} are no longer in the history")
        return list(itertools.islice(self._events, cursor - oldest, None))

    # Counters and life cycle.

    def counters(self) -> LinkCounters:
        """A consistent snapshot of every counter, the receiver's included."""
        with self._lock:
            return LinkCounters(decoder=self._decoder_counters, **self._counts)

    def _count(self, name: str, amount: int = 1) -> None:
        with self._lock:
            self._counts[name] += amount

    def _check_open(self) -> None:
        """Raise LinkClosed if the link is closed; the caller holds the lock."""
        if self._closed is not None:
            raise LinkClosed(f"{self.url}: {self._closed}")

    def _fail(self, reason: str) -> None:
        with self._lock:
            if self._closed is None:
                self._closed = reason
            self._changed.notify_all()

    def close(self) -> None:
        """Stop the reader and close the port; waiting calls raise LinkClosed.

        The callbacks of the events already received still run, so that none is lost, for up
        to CLOSE_DRAIN_S: then close() returns anyway (a callback may be blocked) and the
        callbacks not started yet are dropped, so none starts after close() has returned.
        """
        self._stopping = True
        cancel_read = getattr(self._port, "cancel_read", None)
        if cancel_read is not None:
            cancel_read()
        self._reader.join(timeout=2 * _READ_POLL_S + 1)
        self._port.close()
        self._fail("closed by the host")
        if threading.current_thread() is self._dispatcher:
            return  # a callback closing the link: the ones after it still run
        self._dispatcher.join(timeout=CLOSE_DRAIN_S)
        if self._dispatcher.is_alive():
            self._calls_dropped = True
            log.warning(
                "%s: callbacks still running %s s after close(); dropping the rest",
                self.url,
                CLOSE_DRAIN_S,
            )

    # The reader thread.

    def _read_loop(self) -> None:
        # However the reader ends, waiters learn why (LinkClosed) and the dispatcher finishes
        # the callbacks queued so far, then stops.
        try:
            self._read_until_stopped()
        except LinkClosed as exc:
            log.error("link reader stopped: %s", exc)
        except Exception as exc:  # a bug must not leave the link open with nobody reading
            log.exception("link reader of %s failed", self.url)
            self._fail(f"reader failed: {exc!r}")
        finally:
            self._calls.put(None)

    def _read_until_stopped(self) -> None:
        port = self._port
        while not self._stopping:
            try:
                data = port.read(port.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                if not self._stopping:
                    self._fail(f"read failed: {exc}")
                return
            now = time.monotonic()
            self._record("rx", now, data)
            # An empty read still lets the receiver drop a partial frame gone stale.
            frames = self._decoder.feed(data, now)
            with self._lock:
                # Taken between feeds, so a snapshot never shows a scan half done.
                self._decoder_counters = self._decoder.counters
                self._counts["bytes_rx"] += len(data)
            for frame in frames:
                self._take_frame(frame, now)

    def _take_frame(self, frame: Frame, now: float) -> None:
        if frame.is_command:
            self._count("ignored_commands")
            return
        message: Packed | None
        try:
            message = decode_message(frame)
            error = None
        except MessageError as exc:
            message, error = None, str(exc)
            self._count("undecodable")
        if isinstance(message, Hello | Info | Status):
            self._note_boot_id(message.boot_id)
        if frame.is_reply:
            self._take_reply(frame, message, error)
        elif message is not None:
            self._record_event(frame, message, now)

    def _take_reply(self, frame: Frame, message: Packed | None, error: str | None) -> None:
        with self._lock:
            pending = self._pending
            if (
                pending is not None
                and pending.frame is None
                and frame.ref == pending.seq
                and frame.msg_id in (pending.msg_id, MsgId.NAK)
            ):
                pending.frame, pending.message, pending.error = frame, message, error
                self._changed.notify_all()
            else:
                self._counts["unmatched_replies"] += 1

    def _record_event(self, frame: Frame, message: Packed, now: float) -> None:
        with self._lock:
            self._events.append(EventRecord(self._event_index, message, frame, now))
            self._event_index += 1
            self._counts["events"] += 1
            self._changed.notify_all()
            self._queue_call(self._subscribers, message, frame)

    def _note_boot_id(self, boot_id: int) -> None:
        with self._lock:
            old = self._boot_id
            if old == boot_id:
                return
            self._boot_id = boot_id
            if old is not None:
                self._counts["boot_id_changes"] += 1
            self._queue_call(self._boot_id_callbacks, old, boot_id)

    def _queue_call(self, registry: list[Any], *args: Any) -> None:
        """Queue a call of the callbacks registered now; the caller holds the lock."""
        if registry:
            self._calls.put((list(registry), registry, args))

    # The dispatcher thread.

    def _run_callbacks(self) -> None:
        while (call := self._calls.get()) is not None and not self._calls_dropped:
            callbacks, registry, args = call
            for callback in callbacks:
                with self._lock:
                    wanted = callback in registry and not self._calls_dropped
                if wanted:
                    self._call(callback, *args)

    @staticmethod
    def _call(callback: Callable[..., None], *args: Any) -> None:
        # A failing callback is the caller's bug; it must not stop the callbacks after it.
        try:
            callback(*args)
        except Exception:
            log.exception("link callback %r failed", callback)
