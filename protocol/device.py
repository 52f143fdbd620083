"""The unit's end of the serial link, for the emulator: everything A.2 and A.6 ask of a unit
that does not depend on what the unit does.

`feed()` returns the commands to execute. It answers by itself what needs no unit logic:
retransmissions (the remembered reply again, not executed twice), unknown MSG_IDs
(NAK UNKNOWN_MSG) and short payloads (NAK BAD_LENGTH); it ignores frames with RESP or EVENT
set and commands with SEQ 0 (A.6). Replies and events are numbered with the unit's own SEQ.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

from protocol.frame import FLAG_EVENT, FLAG_RESP, Frame, FrameDecoder, encode_frame, next_seq
from protocol.messages import (
    COMMANDS,
    EVENTS,
    NAK_TEXT_MAX,
    MsgId,
    Nak,
    NakCode,
    Packed,
    PayloadTooShort,
    UnknownMessage,
    decode_message,
    msg_name,
)


@dataclass(frozen=True)
class IncomingCommand:
    """A command for the unit to execute and answer with `reply()` or `nak()`."""

    frame: Frame
    message: Packed


class DeviceEndpoint:
    """Frames in, commands out; replies and events back through `write` (called under a lock,
    so the SEQ order on the wire is the numbering order even with events from other threads).
    """

    def __init__(self, write: Callable[[bytes], None], baudrate: int = 115200):
        self._write = write
        self.baudrate = baudrate  # the line's, for the receiver's stale-frame timeout (A.2)
        self._lock = threading.Lock()
        self.ignored_frames = 0  # RESP/EVENT frames and SEQ 0 commands (A.6)
        # Command frames taken (retransmissions and unknown ones too): the host spoke.
        self.command_frames = 0
        self.replays = 0  # retransmissions answered from the replay memory
        self._boot()

    def _boot(self) -> None:
        self.decoder = FrameDecoder(self.baudrate)
        self._seq = 0
        # Replay memory (A.2, A.6): the last command taken for execution and its reply bytes,
        # plus the retransmissions that arrived before that reply existed.
        self._last_command: Frame | None = None
        self._last_reply: bytes | None = None
        self._owed_replays = 0

    def reboot(self) -> None:
        """A power cycle or RESET: SEQ restarts at 1; replay memory and partial input are lost."""
        with self._lock:
            self._boot()

    def feed(self, data: bytes, now: float | None = None) -> list[IncomingCommand]:
        """Bytes from the host; returns the commands the unit itself must execute, in order."""
        return self._take_all(self.decoder.feed(data, now))

    @property
    def stale_at(self) -> float | None:
        """When the partial frame held now goes stale (None: nothing held); call `poll()`
        then, without waiting for the host's next bytes, as a unit's firmware would."""
        return self.decoder.stale_at

    def poll(self, now: float | None = None) -> list[IncomingCommand]:
        """No bytes, only time: the commands that were held behind a partial frame that has
        gone stale by `now` (A.2), in order, as `feed()` returns them."""
        return self._take_all(self.decoder.poll(now))

    def _take_all(self, frames: list[Frame]) -> list[IncomingCommand]:
        commands = []
        for frame in frames:
            command = self._take(frame)
            if command is not None:
                commands.append(command)
        return commands

    def _take(self, frame: Frame) -> IncomingCommand | None:
        if not frame.is_command or frame.seq == 0:
            self.ignored_frames += 1
            return None
        self.command_frames += 1
        with self._lock:
            # Same SEQ and identical bytes: a retransmission. Frames compare field by field, and
            # an accepted frame's fields determine its bytes, so equality is byte identity.
            if frame == self._last_command:
                if self._last_reply is None:
                    self._owed_replays += 1
                else:
                    self.replays += 1
                    self._write(self._last_reply)
                return None
            self._last_command, self._last_reply, self._owed_replays = frame, None, 0
        try:
            message = decode_message(frame)
        except UnknownMessage:
            self._send_reply(frame, Nak(frame.msg_id, NakCode.UNKNOWN_MSG, 0, "unknown"))
            return None
        except PayloadTooShort as exc:
            # The exception's text is ASCII, so characters are bytes here.
            text = str(exc)[:NAK_TEXT_MAX]
            self._send_reply(frame, Nak(frame.msg_id, NakCode.BAD_LENGTH, 0, text))
            return None
        return IncomingCommand(frame, message)

    def reply(self, command: IncomingCommand, message: Packed) -> None:
        """Answer `command` with its reply payload (the type COMMANDS names for it)."""
        expected = COMMANDS[command.frame.msg_id][1]
        if type(message) is not expected:
            raise TypeError(
                f"{msg_name(command.frame.msg_id)} is answered with {expected.__name__}, "
                f"not {type(message).__name__}"
            )
        self._send_reply(command.frame, message)

    def nak(self, command: IncomingCommand, code: NakCode, detail: int = 0, text: str = "") -> None:
        """Refuse `command`; the NAK is remembered for a replay like any reply (A.6)."""
        self._send_reply(command.frame, Nak(command.frame.msg_id, code, detail, text))

    def event(self, message: Packed, ref: int = 0) -> None:
        """Send an event; `ref` is the SEQ of the command that started the operation, or 0."""
        msg_id = getattr(message, "MSG_ID", None)
        if EVENTS.get(msg_id) is not type(message):
            raise TypeError(f"{type(message).__name__} is not an event of ICD A.3")
        payload = message.encode()
        with self._lock:
            self._seq = next_seq(self._seq)
            self._write(encode_frame(Frame(FLAG_EVENT, msg_id, self._seq, ref, payload)))

    def _send_reply(self, command: Frame, message: Packed) -> None:
        msg_id = MsgId.NAK if isinstance(message, Nak) else command.msg_id
        payload = message.encode()
        with self._lock:
            self._seq = next_seq(self._seq)
            data = encode_frame(Frame(FLAG_RESP, msg_id, self._seq, command.seq, payload))
            self._write(data)
            # Only the latest command's reply is remembered; a reply to an older one (or one
            # from before a reboot) is sent but cannot be replayed.
            if command == self._last_command and self._last_reply is None:
                self._last_reply = data
                for _ in range(self._owed_replays):
                    self.replays += 1
                    self._write(data)
                self._owed_replays = 0
