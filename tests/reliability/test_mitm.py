"""The serial man-in-the-middle itself, between a pty standing for the unit and a pyserial
port standing for the bench. The truth is the bytes: what went in, what came out."""

from __future__ import annotations

import os
import time
import tty
from collections.abc import Iterator

import numpy as np
import pytest
import serial

from bench.emulator.mitm import LineFaults, SerialMitm
from tests.reliability.bench_setup import wait_for


class Unit:
    """The unit's end: the master of a pty whose slave the MITM opens, as the emulator's."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)

    def read(self, count: int, timeout_s: float = 2.0) -> bytes:
        data = b""
        deadline = time.monotonic() + timeout_s
        os.set_blocking(self.master, False)
        while len(data) < count and time.monotonic() < deadline:
            try:
                data += os.read(self.master, count - len(data))
            except BlockingIOError:
                time.sleep(0.001)
        return data

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


@pytest.fixture
def unit() -> Iterator[Unit]:
    end = Unit()
    yield end
    end.close()


def bench_port(mitm: SerialMitm) -> serial.Serial:
    return serial.Serial(str(mitm.path), timeout=2.0)


def payload(size: int, seed: int = 1) -> bytes:
    return np.random.default_rng(seed).integers(0, 256, size, dtype=np.uint8).tobytes()


def test_a_clean_line_copies_every_byte_both_ways(unit, tmp_path):
    with SerialMitm(unit.port, tmp_path / "tty") as mitm:
        port = bench_port(mitm)
        sent = payload(20_000)
        os.write(unit.master, sent)
        assert port.read(len(sent)) == sent
        port.write(sent[::-1])
        assert unit.read(len(sent)) == sent[::-1]
        port.close()
        assert (
            mitm.counters("to_bench").bytes_out == mitm.counters("to_unit").bytes_out == len(sent)
        )


def test_bit_errors_flip_the_counted_bits_at_the_asked_rate(unit, tmp_path):
    rate, size = 1e-3, 20_000
    with SerialMitm(unit.port, tmp_path / "tty", to_bench=LineFaults(bit_error_rate=rate)) as mitm:
        port = bench_port(mitm)
        sent = payload(size)
        os.write(unit.master, sent)
        got = port.read(size)
        port.close()
        counts = mitm.counters("to_bench")
    flipped = np.unpackbits(np.frombuffer(sent, np.uint8) ^ np.frombuffer(got, np.uint8))
    assert int(flipped.sum()) == counts.bits_flipped
    bits = size * 8
    assert abs(counts.bits_flipped - bits * rate) < 5 * np.sqrt(bits * rate)  # binomial


def test_dropped_bytes_leave_the_rest_in_order(unit, tmp_path):
    rate, size = 0.05, 5_000
    with SerialMitm(unit.port, tmp_path / "tty", to_unit=LineFaults(drop_rate=rate)) as mitm:
        port = bench_port(mitm)
        sent = bytes(range(256)) * (size // 256)
        port.write(sent)
        wait_for(lambda: mitm.counters("to_unit").bytes_in == len(sent), timeout_s=5)
        dropped = mitm.counters("to_unit").bytes_dropped
        got = unit.read(len(sent) - dropped)
        port.close()
    assert len(got) == len(sent) - dropped
    remaining = iter(sent)
    assert all(byte in remaining for byte in got)  # a subsequence: nothing reordered
    assert abs(dropped - len(sent) * rate) < 5 * np.sqrt(len(sent) * rate)  # binomial


def test_a_delay_holds_every_chunk_and_jitter_never_reorders(unit, tmp_path):
    late = LineFaults(delay_s=0.1, jitter_s=0.05)
    with SerialMitm(unit.port, tmp_path / "tty", to_bench=late) as mitm:
        port = bench_port(mitm)
        chunks = [bytes([i]) * 10 for i in range(20)]
        started = time.monotonic()
        for chunk in chunks:
            os.write(unit.master, chunk)
            time.sleep(0.002)
        first = port.read(1)
        first_after = time.monotonic() - started
        rest = port.read(len(chunks) * 10 - 1)
        port.close()
    assert first_after >= 0.1
    assert first + rest == b"".join(chunks)


def test_unplug_kills_the_benchs_port_and_removes_the_path_replug_brings_a_new_one(unit, tmp_path):
    with SerialMitm(unit.port, tmp_path / "ttyUSB0") as mitm:
        port = bench_port(mitm)
        first_pty = mitm.pty_path()
        mitm.unplug()
        assert not mitm.path.exists() and not mitm.plugged
        with pytest.raises(serial.SerialException):
            port.read(1)
        os.write(unit.master, b"into the void")
        time.sleep(0.05)
        mitm.replug()
        assert mitm.path.is_symlink() and mitm.plugged
        port.close()
        port = bench_port(mitm)
        os.write(unit.master, b"hello again")
        assert port.read(11) == b"hello again"  # nothing from while it was unplugged
        port.close()
        assert mitm.counters("to_bench").bytes_unplugged == len(b"into the void")
        assert first_pty is not None
    assert not mitm.path.exists()


@pytest.mark.parametrize(
    "faults",
    [{"bit_error_rate": 1.5}, {"drop_rate": -0.1}, {"delay_s": float("nan")}, {"jitter_s": -1}],
)
def test_impossible_faults_are_refused(faults):
    with pytest.raises(ValueError):
        LineFaults(**faults)
