"""`northbench decode FILE`: the frames of a capture file or of a raw dump, one JSON line each.

Each record of a capture is fed to its direction's receiver at the time it was captured, so
timeouts and resynchronisations come out as the live link saw them. A raw dump has no
times: it is decoded as one burst, which can only differ from the live link in its timeouts.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from protocol.capture import Capture, CaptureError, read_capture
from protocol.frame import Frame, FrameDecoder
from protocol.messages import MessageError, decode_message, message_fields, msg_name

EXIT_BAD_INPUT = 2  # as bench.errors.BadInput


def frame_line(capture: Capture, direction: str, t: float | None, frame: Frame) -> dict[str, Any]:
    """One output line: where and when the frame was seen, its header and its fields."""
    wall = capture.wall_time(t)
    line: dict[str, Any] = {
        "direction": direction,
        "t_s": capture.elapsed_s(t),
        "wall": None if wall is None else datetime.fromtimestamp(wall, UTC).isoformat(),
        "kind": frame.kind,
        "msg_id": msg_name(frame.msg_id),
        "seq": frame.seq,
        "ref": frame.ref,
        "flags": frame.flags,
    }
    try:
        line["fields"] = message_fields(decode_message(frame))
    except MessageError as exc:
        line["error"] = str(exc)
        line["payload_hex"] = frame.payload.hex()
    return line


def replay_capture(
    capture: Capture, *, flush: bool
) -> tuple[list[tuple[float | None, str, Frame]], dict[str, FrameDecoder]]:
    """Every frame of the capture as (time, direction, frame), in the order it was completed;
    and each direction's decoder, whose counters tell what failed to decode.

    `flush`: at the end of the file, a partial frame left over times out, and may uncover
    frames behind it (they get the time of their direction's last record)."""
    baudrate = int(capture.header.get("baudrate", 115200))
    decoders = {direction: FrameDecoder(baudrate) for direction in capture.directions}
    last_t: dict[str, float | None] = dict.fromkeys(capture.directions)
    frames: list[tuple[float | None, str, Frame]] = []
    for record in capture.records:
        now = 0.0 if record.t is None else record.t
        last_t[record.direction] = record.t
        for frame in decoders[record.direction].feed(record.data, now):
            frames.append((record.t, record.direction, frame))
    if flush:
        for direction, decoder in decoders.items():
            for frame in decoder.flush():
                frames.append((last_t[direction], direction, frame))
    return frames, decoders


def decode_capture(capture: Capture) -> list[dict[str, Any]]:
    """Every frame of the capture in the order it was completed, then the counters line."""
    frames, decoders = replay_capture(capture, flush=True)
    lines = [frame_line(capture, direction, t, frame) for t, direction, frame in frames]
    lines.append(
        {
            "counters": {d: decoder.counters.as_dict() for d, decoder in decoders.items()},
            "truncated": capture.truncated,
        }
    )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="northbench decode",
        description="Print the frames of a capture file or of a raw byte dump as JSON lines.",
    )
    parser.add_argument("file", type=Path, help="a capture file, or a raw dump of one direction")
    parser.add_argument(
        "--direction",
        choices=("rx", "tx"),
        default="rx",
        help="what a raw dump holds, from the host's view (default rx); ignored for captures",
    )
    args = parser.parse_args(argv)
    try:
        capture = read_capture(args.file, raw_direction=args.direction)
    except OSError as exc:
        print(f"{args.file}: cannot read file: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except CaptureError as exc:
        print(f"{args.file}: not a readable capture: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for line in decode_capture(capture):
        print(json.dumps(line, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
