"""Performance of the protocol layer, written to reports/perf/protocol.json.

- Receiver throughput: a 10 MB stream of realistic frames with 5% of its bytes garbage (random
  bytes and cut frames, which carry SYNCs and headers to resynchronise on), fed in 4 KiB
  chunks as a serial read would deliver it. Goal: >= 10 MB/s (MB = 10^6 bytes). A second
  stream of only short frames gives the worst case per byte.
- GET_STATUS round trip through `Link` and `DeviceEndpoint` over a pty pair: median and p90.
  Goal: median < 1 ms.

Run: `.venv/bin/python benchmarks/protocol_perf.py`.
"""

from __future__ import annotations

import json
import os
import platform
import random
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from protocol import messages as m  # noqa: E402
from protocol.frame import FLAG_EVENT, FLAG_RESP, Frame, FrameDecoder, encode_frame  # noqa: E402
from protocol.link import Link  # noqa: E402
from tests.protocol.pty_unit import PtyUnit  # noqa: E402

STREAM_BYTES = 10_000_000
GARBAGE_FRACTION = 0.05
CHUNK_BYTES = 4096
DECODER_RUNS = 7
ROUND_TRIPS = 3000
WARMUP_ROUND_TRIPS = 300
OUT = ROOT / "reports" / "perf" / "protocol.json"

STATUS = m.Status(m.State.READY, 0, m.StatusFlags(5), 0x1234, 61000, 10, 31.2, 25.0, 0)


def realistic_frames(rng: random.Random) -> list[bytes]:
    """The frames a measurement produces: status polls, states, results, raw data, samples."""
    position = m.RawPosition(12.5, -3.25, 0.001, -0.002, 50, 40.0)
    samples = tuple(m.Sample(rng.random(), rng.random(), 0.0, 0.0) for _ in range(60))
    payloads = [
        (FLAG_RESP, m.MsgId.GET_STATUS, STATUS),
        (FLAG_EVENT, m.MsgId.STATE, m.StateChange(m.State.SAMPLING_A, 10, 5000)),
        (FLAG_EVENT, m.MsgId.RESULT, m.ResultEvent(1, 123.4, 0.5, -0.2, 31.2, 106000, 1, 0.01)),
        (FLAG_RESP, m.MsgId.GET_RAW, m.Raw(1, (position, position))),
        (FLAG_RESP, m.MsgId.GET_SAMPLES, m.Samples(1, 0, 0, 60, samples)),
    ]
    return [
        encode_frame(Frame(flags, msg_id, seq, seq, message.encode()))
        for seq, (flags, msg_id, message) in enumerate(payloads, start=1)
    ]


def garbage(rng: random.Random, frames: list[bytes], size: int) -> bytes:
    """Random bytes, or the first half of a frame at most: what a noisy or dropped line leaves.

    (A frame cut just before its end could be completed, byte for byte, by the next frame.)
    """
    if rng.random() < 0.3:
        frame = rng.choice(frames)
        return frame[: min(size, len(frame) // 2)]
    return rng.randbytes(size)


def build_stream(frames: list[bytes], seed: int = 1) -> tuple[bytes, int]:
    """STREAM_BYTES of frames with GARBAGE_FRACTION of garbage between them; and the count."""
    rng = random.Random(seed)
    parts, total, junk, count = [], 0, 0, 0
    while total < STREAM_BYTES:
        frame = rng.choice(frames)
        parts.append(frame)
        total += len(frame)
        count += 1
        while junk < GARBAGE_FRACTION * total:
            piece = garbage(rng, frames, rng.randint(1, 64))
            parts.append(piece)
            junk += len(piece)
            total += len(piece)
    return b"".join(parts), count


def decoder_throughput(stream: bytes, expected_frames: int) -> dict[str, object]:
    rates = []
    view = memoryview(stream)
    for _ in range(DECODER_RUNS):
        decoder = FrameDecoder()
        found = 0
        started = time.perf_counter()
        for offset in range(0, len(stream), CHUNK_BYTES):
            found += len(decoder.feed(view[offset : offset + CHUNK_BYTES], now=0.0))
        found += len(decoder.flush())
        elapsed = time.perf_counter() - started
        if found != expected_frames:
            raise SystemExit(f"decoder lost frames: {found} of {expected_frames}")
        rates.append(len(stream) / elapsed / 1e6)
    counters = decoder.counters
    return {
        "stream_bytes": len(stream),
        "garbage_fraction": counters.discarded_bytes / len(stream),
        "frames": expected_frames,
        "mean_frame_bytes": (len(stream) - counters.discarded_bytes) / expected_frames,
        "chunk_bytes": CHUNK_BYTES,
        "runs": DECODER_RUNS,
        "mb_per_s_median": statistics.median(rates),
        "mb_per_s_runs": rates,
        "goal_mb_per_s": 10.0,
    }


def status_round_trip() -> dict[str, object]:
    # A unit answering every GET_STATUS on the pty's master side.
    unit = PtyUnit(lambda unit, command: unit.endpoint.reply(command, STATUS))
    times_ms = []
    try:
        with Link(unit.path) as link:
            for index in range(WARMUP_ROUND_TRIPS + ROUND_TRIPS):
                started = time.perf_counter()
                link.request(m.GetStatus())
                if index >= WARMUP_ROUND_TRIPS:
                    times_ms.append((time.perf_counter() - started) * 1e3)
            counters = link.counters()
    finally:
        unit.close()
    deciles = statistics.quantiles(times_ms, n=10)
    return {
        "round_trips": ROUND_TRIPS,
        "median_ms": statistics.median(times_ms),
        "p90_ms": deciles[8],
        "max_ms": max(times_ms),
        "retransmissions": counters.retransmissions,
        "goal_median_ms": 1.0,
    }


def main() -> int:
    rng = random.Random(7)
    frames = realistic_frames(rng)
    mixed, mixed_count = build_stream(frames)
    short = [f for f in frames if len(f) < 100]
    small, small_count = build_stream(short, seed=2)
    report = {
        "decoder_mixed_frames": decoder_throughput(mixed, mixed_count),
        "decoder_short_frames": decoder_throughput(small, small_count),
        "get_status_round_trip_pty": status_round_trip(),
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
