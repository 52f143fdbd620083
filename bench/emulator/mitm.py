"""A serial man-in-the-middle: a bad line and a USB adapter that comes and goes, on demand.

    unit's port  <->  SerialMitm  <->  a new pty, reached through a symlink you name

The bench is given the symlink's path as the unit's port, exactly as it would be given
/dev/ttyUSB0. Bytes are copied both ways; each way has its own faults (`LineFaults`): bits
flipped at a bit error rate, bytes dropped at a drop rate, and a delay with jitter (bytes are
never reordered, as on a real line). `unplug()` closes the bench's pty, so the bench's reads
and writes fail as when a USB adapter is pulled, and removes the symlink, as udev removes
/dev/ttyUSB0; `replug()` makes a new pty and points the symlink at it. What the unit sends
while unplugged is lost.

The unit's side is any device path pyserial opens: an emulated unit's pty, or a real unit on
its USB adapter. For a firmware developer, against a real unit:

    northbench mitm /dev/ttyUSB0 "$PWD/nf0" --to-bench-ber 1e-4 --to-unit-drop 1e-3
    northbench run plan.toml --station lab.toml --instrument "$PWD/nf0"
    kill -USR1 <pid>    # unplug the bench's side
    kill -USR2 <pid>    # plug it back in (a new pty behind the same path)

In a test, against the emulator:

    with SerialMitm(handle.units[0].port, tmp_path / "nf0", to_bench=LineFaults(1e-3)) as mitm:
        ... run the bench on str(mitm.path); mitm.unplug(); mitm.replug(); mitm.counters()

All copying happens on one thread that alone touches the file descriptors; the methods post
their work to it and wait, so they are safe from any thread.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import select
import signal
import sys
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
import serial

from bench.emulator import line_faults
from protocol.closing import Closing

Direction = Literal["to_bench", "to_unit"]
DIRECTIONS: tuple[Direction, ...] = ("to_bench", "to_unit")

_IDLE_WAKE_S = 0.05  # the loop's longest sleep: how late a queued command may start
_CALL_TIMEOUT_S = 5.0
_READ_SIZE = 4096

T = TypeVar("T")


@dataclass(frozen=True)
class LineFaults:
    """What one direction of the line does to the bytes that cross it."""

    bit_error_rate: float = 0.0  # each bit flipped with this probability
    drop_rate: float = 0.0  # each byte lost with this probability (before bits are flipped)
    delay_s: float = 0.0  # every chunk arrives this much later (wall seconds)
    jitter_s: float = 0.0  # plus a uniform 0..jitter_s, order kept

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            limit = 1.0 if name.endswith("rate") else math.inf
            if not 0.0 <= value <= limit or value == math.inf:  # NaN fails too
                raise ValueError(f"{name} must be within 0..{limit:g}, not {value!r}")


@dataclass
class LaneCounters:
    """What happened to the bytes of one direction; the truth a test checks the bench against."""

    bytes_in: int = 0  # read from the sender
    bytes_out: int = 0  # written to the receiver
    bytes_dropped: int = 0  # by the drop rate
    bits_flipped: int = 0
    bytes_corrupted: int = 0  # bytes with at least one flipped bit
    bytes_unplugged: int = 0  # lost because the bench's side was unplugged


@dataclass
class _Lane:
    """One direction: faults applied as bytes arrive, delivery in order when they are due."""

    rng: np.random.Generator
    faults: LineFaults = LineFaults()
    counters: LaneCounters = field(default_factory=LaneCounters)
    pending: deque[tuple[float, bytes]] = field(default_factory=deque)
    last_due: float = 0.0

    def accept(self, data: bytes, now: float) -> None:
        faults, counts = self.faults, self.counters
        counts.bytes_in += len(data)
        octets = line_faults.drop_bytes(
            np.frombuffer(data, dtype=np.uint8), faults.drop_rate, self.rng
        )
        counts.bytes_dropped += len(data) - len(octets)
        octets, flips = line_faults.flip_bits(octets, faults.bit_error_rate, self.rng)
        counts.bits_flipped += int(flips.sum())
        counts.bytes_corrupted += int(flips.any(axis=1).sum())
        if not len(octets):
            return
        due = now + faults.delay_s
        if faults.jitter_s:
            due += float(self.rng.uniform(0.0, faults.jitter_s))
        self.last_due = max(due, self.last_due)  # a line delays bytes, it never reorders them
        self.pending.append((self.last_due, octets.tobytes()))

    def take_due(self, now: float) -> bytes:
        chunks = []
        while self.pending and self.pending[0][0] <= now:
            chunks.append(self.pending.popleft()[1])
        return b"".join(chunks)

    def discard(self) -> None:
        self.counters.bytes_unplugged += sum(len(data) for _, data in self.pending)
        self.pending.clear()


class SerialMitm(Closing):
    """Copies bytes between the unit's `device` and a pty the bench opens at `link_path`.

    `link_path` must not exist or be a symlink this class may replace. The bench's side is
    plugged in on start. Use as a context manager, or call `close()`.
    """

    def __init__(
        self,
        device: str,
        link_path: Path | str,
        *,
        baudrate: int = 115200,
        to_bench: LineFaults = LineFaults(),
        to_unit: LineFaults = LineFaults(),
        seed: int = 0,
    ):
        self.path = Path(link_path)
        if self.path.exists() and not self.path.is_symlink():
            raise FileExistsError(f"{self.path} exists and is not a symlink")
        self._device = serial.Serial(device, baudrate=baudrate, timeout=0)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
        self._lanes: dict[Direction, _Lane] = {
            "to_bench": _Lane(rngs[0], to_bench),
            "to_unit": _Lane(rngs[1], to_unit),
        }
        self._master: int | None = None  # the bench's side, None while unplugged
        self._slave: int | None = None
        self._outbox = bytearray()  # for the bench, waiting for its pty to take it
        self._calls: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._wake_read, self._wake_write = os.pipe()
        self._stopping = False
        self._device_open = True
        self._plug()
        self._thread = threading.Thread(target=self._run, name=f"mitm {self.path}", daemon=True)
        self._thread.start()

    # --- the public side: every change runs on the copying thread -------------------------

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def pty_path(self) -> str | None:
        """The pty the symlink points at now; None while unplugged."""
        return self._call(lambda: None if self._slave is None else os.ttyname(self._slave))

    def unplug(self) -> None:
        """Pull the adapter: the bench's pty closes, the symlink goes, bytes in flight are lost."""
        self._call(self._unplug)

    def replug(self) -> None:
        """Plug it back in: a new pty, and the symlink pointing at it."""
        self._call(self._plug)

    def set_faults(
        self, *, to_bench: LineFaults | None = None, to_unit: LineFaults | None = None
    ) -> None:
        def change() -> None:
            for direction, faults in (("to_bench", to_bench), ("to_unit", to_unit)):
                if faults is not None:
                    self._lanes[direction].faults = faults

        self._call(change)

    def counters(self, direction: Direction) -> LaneCounters:
        """A snapshot of one direction's counters."""
        return self._call(lambda: replace(self._lanes[direction].counters))

    def close(self) -> None:
        """Stop copying, close both sides, remove the symlink. Safe to call twice."""
        if self._stopping:
            return
        self._call(self._unplug)
        self._stopping = True
        os.write(self._wake_write, b"\0")
        self._thread.join(_CALL_TIMEOUT_S)
        self._device.close()
        os.close(self._wake_read)
        os.close(self._wake_write)

    def _call(self, function: Callable[[], T]) -> T:
        """Run `function` on the copying thread and return its result (or raise its error)."""
        if self._stopping:
            raise RuntimeError("the man-in-the-middle is closed")
        done = threading.Event()
        box: list[Any] = []

        def run() -> None:
            try:
                box.append((True, function()))
            except BaseException as exc:  # handed back to the caller's thread
                box.append((False, exc))
            done.set()

        self._calls.put(run)
        os.write(self._wake_write, b"\0")
        if not done.wait(_CALL_TIMEOUT_S):
            raise TimeoutError("the man-in-the-middle's thread did not answer")
        ok, value = box[0]
        if not ok:
            raise value
        return value

    # --- the copying thread ----------------------------------------------------------------

    def _plug(self) -> None:
        if self._master is not None:
            return
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        # The slave stays open here too, or the master would read EIO until the bench opens it.
        fresh = self.path.with_name(self.path.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            fresh.unlink()
        fresh.symlink_to(os.ttyname(slave))
        os.replace(fresh, self.path)  # atomic: the path never points at nothing half-way

    def _unplug(self) -> None:
        if self._master is None or self._slave is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self._master)
        os.close(self._slave)
        self._master = self._slave = None
        lane = self._lanes["to_bench"]
        lane.counters.bytes_unplugged += len(self._outbox)
        self._outbox.clear()
        for each in self._lanes.values():
            each.discard()

    def _run(self) -> None:
        device_fd = self._device.fileno()
        while not self._stopping:
            while not self._calls.empty():
                self._calls.get()()
            now = time.monotonic()
            readers = [self._wake_read] + ([device_fd] if self._device_open else [])
            if self._master is not None:
                readers.append(self._master)
            writers = [self._master] if self._master is not None and self._outbox else []
            due = [lane.pending[0][0] for lane in self._lanes.values() if lane.pending]
            timeout = min([_IDLE_WAKE_S, *(max(t - now, 0.0) for t in due)])
            readable, writable, _ = select.select(readers, writers, [], timeout)
            now = time.monotonic()
            if self._wake_read in readable:
                os.read(self._wake_read, _READ_SIZE)
            if device_fd in readable:
                self._from_unit(now)
            if self._master is not None and self._master in readable:
                self._from_bench(now)
            self._deliver(time.monotonic(), bool(writable))
        while not self._calls.empty():
            self._calls.get()()

    def _from_unit(self, now: float) -> None:
        try:
            data = self._device.read(self._device.in_waiting or 1)
        except (serial.SerialException, OSError):
            self._device_open = False  # the unit's port is gone (the emulator stopped)
            return
        if self._master is None:
            self._lanes["to_bench"].counters.bytes_unplugged += len(data)
        elif data:
            self._lanes["to_bench"].accept(data, now)

    def _from_bench(self, now: float) -> None:
        assert self._master is not None
        try:
            data = os.read(self._master, _READ_SIZE)
        except OSError:  # EAGAIN, or EIO while nobody holds the bench's side open
            return
        self._lanes["to_unit"].accept(data, now)

    def _deliver(self, now: float, bench_writable: bool) -> None:
        to_unit = self._lanes["to_unit"].take_due(now)
        if to_unit and self._device_open:
            self._device.write(to_unit)
            self._lanes["to_unit"].counters.bytes_out += len(to_unit)
        self._outbox += self._lanes["to_bench"].take_due(now)
        if self._master is None or not self._outbox:
            return
        try:
            written = os.write(self._master, self._outbox)
        except (BlockingIOError, InterruptedError):
            written = 0  # the bench's input buffer is full: the rest waits for it to read
        self._lanes["to_bench"].counters.bytes_out += written
        del self._outbox[:written]


# --- command line ---------------------------------------------------------------------------


def _faults_options(parser: argparse.ArgumentParser, direction: str, what: str) -> None:
    flag = direction.replace("_", "-")
    parser.add_argument(f"--{flag}-ber", type=float, default=0.0, help=f"bit error rate, {what}")
    parser.add_argument(f"--{flag}-drop", type=float, default=0.0, help=f"byte drop rate, {what}")
    parser.add_argument(f"--{flag}-delay", type=float, default=0.0, help=f"delay in s, {what}")
    parser.add_argument(f"--{flag}-jitter", type=float, default=0.0, help=f"jitter in s, {what}")


def _faults_from(args: argparse.Namespace, direction: str) -> LineFaults:
    values = [getattr(args, f"{direction}_{key}") for key in ("ber", "drop", "delay", "jitter")]
    return LineFaults(*values)


def main(argv: list[str] | None = None) -> int:
    """`northbench mitm DEVICE LINK [faults]`: copy until SIGINT or SIGTERM;
    SIGUSR1 unplugs the bench's side, SIGUSR2 plugs it back in."""
    parser = argparse.ArgumentParser(prog="northbench mitm", description=__doc__)
    parser.add_argument("device", help="the unit's serial port (a device path)")
    parser.add_argument("link", type=Path, help="symlink to create for the bench's side")
    parser.add_argument("--baudrate", type=int, default=115200)
    parser.add_argument("--seed", type=int, default=0)
    _faults_options(parser, "to_bench", "what the unit sends")
    _faults_options(parser, "to_unit", "what the bench sends")
    args = parser.parse_args(argv)
    try:
        faults = {direction: _faults_from(args, direction) for direction in DIRECTIONS}
        mitm = SerialMitm(args.device, args.link, baudrate=args.baudrate, seed=args.seed, **faults)
    except (ValueError, OSError, serial.SerialException) as exc:
        print(f"mitm: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGUSR1, lambda *_: mitm.unplug())
    signal.signal(signal.SIGUSR2, lambda *_: mitm.replug())
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(json.dumps({"link": str(mitm.path), "device": args.device}), flush=True)
    with mitm:
        while not stop.wait(1.0):
            pass
        report = {direction: asdict(mitm.counters(direction)) for direction in DIRECTIONS}
    print(json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
