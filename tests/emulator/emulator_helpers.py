"""Helpers of the emulator conformance tests.

The tests talk to the emulator only as the bench would: through each unit's pty (with
`protocol.link.Link`, or raw frames over pyserial) and the table's Modbus socket (a pymodbus
client writing the ICD part B registers by their addresses). The emulator's handle is used
to start and stop it and to read what it knows that a unit does not (its truth).
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import serial
from pymodbus.client import ModbusTcpClient
from scipy.spatial.transform import Rotation

from bench.emulator.profile import UnitProfile
from bench.emulator.runner import EmulatorHandle, start_emulator
from protocol.frame import Frame, FrameDecoder, encode_frame
from protocol.link import EventRecord, Link, LinkError
from protocol.messages import GetStatus, Hello, Packed, ResultEvent, State, StateChange

# ICD part B, the default register map, by address.
HOLD_TARGETS, HOLD_RATE, HOLD_MODE = 0, 6, 10
HOLD_COMMAND = 11
INPUT_STATUS = 8
MODE_POSITION, MODE_RATE = 1, 2
COMMAND_GO, COMMAND_STOP = 1, 2
STATUS_IN_POSITION, STATUS_MOVING = 0x01, 0x02
COIL_DUT_POWER = 0
DEVICE_ID = 1

# True errors of a unit without noise: they must cancel or be compensated exactly.
NOISE_FREE_SENSOR = {
    "eta_deg": 0.2,
    "mu_deg": -0.4,
    "drift_x_dph": 0.7,
    "drift_y_dph": -0.3,
    "accel_bias_x_g": 3e-4,
    "accel_bias_y_g": -2e-4,
}


def make_profile(**sections: Any) -> UnitProfile:
    """A profile from keyword sections (merged into the defaults); no automatic measurement
    unless asked, so that a test finds the unit READY."""
    data: dict[str, Any] = {"serial": "NF-TEST", "capabilities": {"auto_measure": False}}
    for key, value in sections.items():
        base = data.get(key)
        data[key] = {**base, **value} if isinstance(base, dict) else value
    return UnitProfile.model_validate(data)


def noise_free_profile(**sections: Any) -> UnitProfile:
    """Errors that cancel (drift, bias) or are calibrated out (eta, mu), and no noise."""
    calibration = {"eta_deg": NOISE_FREE_SENSOR["eta_deg"], "mu_deg": NOISE_FREE_SENSOR["mu_deg"]}
    return make_profile(sensor=NOISE_FREE_SENSOR, calibration=calibration, **sections)


@contextmanager
def emulator(*profiles: UnitProfile, **options: Any) -> Iterator[EmulatorHandle]:
    handle = start_emulator(list(profiles) or [make_profile()], **options)
    try:
        yield handle
    finally:
        handle.stop()


def f32_words(value: float) -> list[int]:
    """ICD part B: IEEE-754 float32, high word first."""
    return list(struct.unpack(">HH", struct.pack(">f", value)))


class TableClient:
    """The rate table over Modbus TCP, by the ICD's register addresses."""

    def __init__(self, url: str):
        host, port = url.removeprefix("tcp://").split(":")
        self.client = ModbusTcpClient(host, port=int(port), timeout=2)
        assert self.client.connect()

    def power(self, on: bool) -> None:
        assert not self.client.write_coil(COIL_DUT_POWER, on, device_id=DEVICE_ID).isError()

    def _write(self, address: int, words: list[int]) -> None:
        assert not self.client.write_registers(address, words, device_id=DEVICE_ID).isError()

    def status(self) -> int:
        reply = self.client.read_input_registers(INPUT_STATUS, count=1, device_id=DEVICE_ID)
        return reply.registers[0]

    def go_to(self, azimuth: float, pitch: float = 0.0, roll: float = 0.0) -> None:
        """POSITION mode, targets and GO in one write."""
        targets = f32_words(azimuth) + f32_words(pitch) + f32_words(roll)
        self._write(HOLD_TARGETS, targets)
        self._write(HOLD_MODE, [MODE_POSITION, COMMAND_GO])

    def move(self, azimuth: float, pitch: float = 0.0, roll: float = 0.0) -> None:
        """GO to the targets and wait for IN_POSITION."""
        self.go_to(azimuth, pitch, roll)
        deadline = time.monotonic() + 5.0
        while not self.status() & STATUS_IN_POSITION:
            assert time.monotonic() < deadline, "table not in position"
            time.sleep(0.002)

    def spin(self, rate_dps: float) -> None:
        self._write(HOLD_RATE, f32_words(rate_dps))
        self._write(HOLD_MODE, [MODE_RATE, COMMAND_GO])

    def stop(self) -> None:
        self._write(HOLD_COMMAND, [COMMAND_STOP])

    def close(self) -> None:
        self.client.close()


@contextmanager
def table_client(handle: EmulatorHandle) -> Iterator[TableClient]:
    client = TableClient(handle.table_url)
    try:
        yield client
    finally:
        client.close()


def is_a(kind: type[Packed], **fields: Any) -> Callable[[Packed, Frame], bool]:
    """An event predicate: this type with these field values."""

    def match(event: Packed, frame: Frame) -> bool:
        return isinstance(event, kind) and all(getattr(event, k) == v for k, v in fields.items())

    return match


def wait_event(
    link: Link, predicate: Callable[[Packed, Frame], bool], since: int, timeout_s: float = 5.0
) -> EventRecord:
    return link.wait_for_event(predicate, timeout_s, since=since)


def wait_result(
    link: Link, since: int, ref: int | None = None, timeout_s: float = 5.0
) -> EventRecord:
    def match(event: Packed, frame: Frame) -> bool:
        return isinstance(event, ResultEvent) and (ref is None or frame.ref == ref)

    return wait_event(link, match, since, timeout_s)


def wait_ready(link: Link, timeout_s: float = 5.0) -> None:
    """Poll STATUS until the unit answers READY (the unit may have booted before the link)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if link.request(GetStatus(), timeout_s=0.2, retries=0).state == State.READY:
                return
        except LinkError:
            pass  # still before HELLO: the unit does not listen yet
        time.sleep(0.005)
    raise AssertionError("the unit never became READY")


@contextmanager
def ready_link(handle: EmulatorHandle, slot: int = 0) -> Iterator[Link]:
    link = Link(handle.unit_ports[slot])
    try:
        wait_ready(link)
        yield link
    finally:
        link.close()


@dataclass
class Booted:
    """An emulator whose unit was powered through the coil with the link already open."""

    emu: EmulatorHandle
    table: TableClient
    link: Link
    # Host monotonic times around the coil write: the power came on in between.
    write_started: float
    write_done: float

    @property
    def powered_at(self) -> float:
        return (self.write_started + self.write_done) / 2


@contextmanager
def booted(*profiles: UnitProfile, **options: Any) -> Iterator[Booted]:
    """Start with dut_power off, open the unit's port, switch the coil on, wait for HELLO:
    nothing of the boot is missed."""
    with (
        emulator(*profiles, power_on=False, **options) as emu,
        table_client(emu) as table,
        Link(emu.unit_ports[0]) as link,
    ):
        write_started = time.monotonic()
        table.power(True)
        write_done = time.monotonic()
        wait_event(link, is_a(Hello), 0)
        yield Booted(emu, table, link, write_started, write_done)


def state_events(records: list[EventRecord]) -> list[tuple[State, int]]:
    """(state, REF) of every STATE event among `records`."""
    return [(r.message.state, r.frame.ref) for r in records if isinstance(r.message, StateChange)]


class RawPort:
    """The unit's pty as bare bytes, for what Link will not do (replays, bad frames)."""

    def __init__(self, path: str):
        self.port = serial.Serial(path, timeout=0.01)
        self.decoder = FrameDecoder()

    def send(self, data: bytes) -> None:
        self.port.write(data)

    def send_frame(self, frame: Frame) -> bytes:
        data = encode_frame(frame)
        self.send(data)
        return data

    def replies(self, want: int = 1, wait_s: float = 0.5) -> list[Frame]:
        """Reply frames, returning as soon as `want` are in or `wait_s` has passed."""
        got: list[Frame] = []
        deadline = time.monotonic() + wait_s
        while len(got) < want and time.monotonic() < deadline:
            got += [f for f in self.decoder.feed(self.port.read(4096)) if f.is_reply]
        return got

    def close(self) -> None:
        self.port.close()


@contextmanager
def raw_port(path: str) -> Iterator[RawPort]:
    port = RawPort(path)
    try:
        yield port
    finally:
        port.close()


# ICD part B's gimbals, outer to inner, each (axis, sense); and the intrinsic axis each turns.
ICD_PART_B_GIMBALS = (("azimuth", 1), ("pitch", 1), ("roll", 1))
SCIPY_AXIS = {"azimuth": "Z", "pitch": "Y", "roll": "X"}


def scipy_case_attitude(
    table_deg: tuple[float, float, float],
    north_offset_deg: float,
    slot_offset_deg: float,
    gimbals: tuple[tuple[str, int], ...] = ICD_PART_B_GIMBALS,
) -> tuple[float, float, float]:
    """The case's 3-2-1 angles by an independent composition: scipy rotations, body to NED.

    From true north the base is turned by the table's north offset about down; each gimbal,
    outer to inner, is an intrinsic turn about its own axis by its angle times its sense (for
    ICD part B: the intrinsic z-y-x turn of azimuth plus north offset, pitch, roll); the case
    is the platform turned about its own z by the slot offset.
    """
    angle = dict(zip(("azimuth", "pitch", "roll"), table_deg, strict=True))
    platform = Rotation.from_euler("Z", north_offset_deg, degrees=True)
    for axis, sense in gimbals:
        platform = platform * Rotation.from_euler(SCIPY_AXIS[axis], sense * angle[axis], True)
    case = platform * Rotation.from_euler("Z", slot_offset_deg, degrees=True)
    yaw, theta, gamma = case.as_euler("ZYX", degrees=True)
    return float(np.mod(yaw, 360.0)), float(theta), float(gamma)


def angle_error(measured: float, true: float) -> float:
    """measured - true, the short way round."""
    return (measured - true + 180.0) % 360.0 - 180.0
