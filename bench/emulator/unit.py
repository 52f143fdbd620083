"""One emulated north finder on its own pty: the state machine of ICD part A.

The unit reads and writes the master side of a pty on the emulator's asyncio loop; the bench
opens the slave's path exactly as it would open a USB-RS422 adapter. Frames, replays and the
NAKs that need no unit logic are `protocol.device.DeviceEndpoint`'s job; this module decides
what each command does in each state, runs the timings of A.5 in instrument time and takes
each result's raw data from the rate table's actual attitude during the sampling windows.

Nothing sleeps: every step of an operation is a `loop.call_at` at the wall time the shared
`InstrumentClock` maps its instrument time to, and each step works with the instrument time
it was scheduled for, so reported durations are exact whatever the loop's latency. The line
itself (the decoder's 50 ms stale-frame rule) lives in wall time, like the host's port: the
unit runs it on a timer at the profile's baud rate, as a DSP's firmware does, so a command held
behind a stale partial frame is answered without more bytes from the host.

Choices where the ICD is silent (a careful vendor's, kept consistent):
- State is checked before parameters: a busy unit answers BUSY even to an out-of-range value.
- BUSY covers a measurement and a commanded self-test alike, for SELF_TEST, MEASURE,
  SET_LATITUDE and SET_CAL; ABORT ends a measurement only.
- Results live in RAM (lost at a reboot); the result_id counter and the calibration are in
  non-volatile memory. An aborted measurement has a RESULT but no RAW or samples.
- The power-on sequence counts as an operation: idle time starts at READY (or when the
  automatic measurement ends). Any valid command frame, a retransmission included, resets it.
- A command's reply comes before the events of the operation it starts; STATE READY comes
  before the RESULT event, so a host that reacts to RESULT finds the unit ready.
- `last_error` in STATUS is the code of the last NAK the unit's logic sent since boot.
- Until its HELLO a booting unit does not listen: a command sent then gets no answer.
- GET_SAMPLES: an offset at or beyond the number of samples is "past the end".
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import tty
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import ClassVar

import numpy as np

from bench import sensor_noise
from bench.attitude import case_attitude
from bench.emulator import line_faults, physics
from bench.emulator.clock import InstrumentClock
from bench.emulator.profile import (
    CAL_ETA_LIMIT_DEG,
    CAL_MU_LIMIT_DEG,
    LATITUDE_LIMIT_DEG,
    SAMPLE_MS_MAX,
    SAMPLE_MS_MIN,
    UnitProfile,
)
from bench.emulator.table import TableSimulator
from bench.model import UnitParams
from protocol.device import DeviceEndpoint, IncomingCommand
from protocol.messages import (
    SAMPLES_MAX,
    Abort,
    Accepted,
    Cal,
    Capabilities,
    Empty,
    GetCal,
    GetInfo,
    GetLatitude,
    GetRaw,
    GetResult,
    GetSamples,
    GetStatus,
    Hello,
    Info,
    Latitude,
    LatitudeInfo,
    LatitudeSource,
    Measure,
    MsgId,
    NakCode,
    Packed,
    PowerOff,
    Raw,
    RawPosition,
    Reset,
    Result,
    ResultEvent,
    ResultFlags,
    Sample,
    Samples,
    SelfTest,
    SelfTestReport,
    SetCal,
    SetLatitude,
    Shutdown,
    ShutdownReason,
    State,
    StateChange,
    Status,
    StatusFlags,
    calibration_crc,
)

PROTOCOL_VERSION = 1
RESULTS_KEPT = 64  # results the unit's RAM holds for GET_RAW / GET_SAMPLES
OUTPUT_BUFFER_MAX = 1 << 20  # bytes queued for a host that does not read; beyond: lost
_U32 = 1 << 32

# Random streams of one unit, each its own child of the unit's seed (see `EmulatedUnit`):
# separate streams keep each one's draws independent of how the others interleave.
_STREAM_BOOT_ID, _STREAM_TX, _STREAM_RX, _STREAM_MEASUREMENT = 0, 1, 2, 3


class _Operation(Enum):
    POWER_ON = "power-on"
    SELF_TEST = "self-test"
    MEASUREMENT = "measurement"


@dataclass
class _Measurement:
    result_id: int
    ref: int
    auto: bool
    sample_ms: int
    started: float  # instrument time SAMPLING_A began
    params: UnitParams
    rng: np.random.Generator
    slow: sensor_noise.SlowNoise
    positions: list[physics.PositionData] = field(default_factory=list)
    window_b_start: float = math.nan

    @property
    def sample_s(self) -> float:
        return self.sample_ms / 1000.0


@dataclass(frozen=True)
class _StoredResult:
    result: Result
    positions: tuple[physics.PositionData, physics.PositionData] | None


class _Refused(Exception):
    """A command the unit answers with a NAK."""

    def __init__(self, code: NakCode, text: str, detail: int = 0):
        super().__init__(text)
        self.code, self.text, self.detail = code, text, detail


def _u32(value: float) -> int:
    return int(value) % _U32


class EmulatedUnit:
    """One north finder on a pty, on a shared loop, powered by a table coil.

    Create it on the loop's thread, then `start()`. `port` is the path the bench opens.
    `seed` makes it deterministic: BOOT_IDs, line faults and each result's noise come from
    separate children of it, the noise of a result from its result_id alone.
    """

    def __init__(
        self,
        profile: UnitProfile,
        *,
        clock: InstrumentClock,
        table: TableSimulator,
        seed: np.random.SeedSequence,
        latitude_deg: float,
        north_offset_deg: float = 0.0,
        slot_offset_deg: float | None = None,
        dial_latitude_deg: float | None = None,
        power_coil: int = 0,
        serial: str | None = None,
    ):
        self.profile = profile
        self.serial = profile.serial if serial is None else serial
        self.latitude_deg = latitude_deg  # the station's true latitude: the physics
        self.north_offset_deg = north_offset_deg
        self.slot_offset_deg = (
            profile.slot_offset_deg if slot_offset_deg is None else slot_offset_deg
        )
        if dial_latitude_deg is None:
            dial_latitude_deg = profile.dial_latitude_deg
        self.dial_latitude_deg = latitude_deg if dial_latitude_deg is None else dial_latitude_deg
        self.power_coil = power_coil
        self._clock = clock
        self._table = table
        self._seed = seed
        self._loop = asyncio.get_running_loop()
        self._boot_rng = np.random.default_rng(self._child_seed(_STREAM_BOOT_ID))
        self._tx_rng = np.random.default_rng(self._child_seed(_STREAM_TX))
        self._rx_rng = np.random.default_rng(self._child_seed(_STREAM_RX))

        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._out = bytearray()
        self._writer_armed = False
        self._closed = False
        self._endpoint = DeviceEndpoint(self._transmit, profile.baudrate)

        # Non-volatile memory: survives RESET and power cycles.
        self._cal = (profile.calibration.eta_deg, profile.calibration.mu_deg)
        self._next_result_id = 1
        self.boots = 0

        # Volatile state, set at every boot.
        self._alive = False  # running firmware (powered, not shut down)
        self._listening = False  # after HELLO
        self.boot_id = 0
        self._boot_t = 0.0
        self._state = State.BOOT
        self._remote_latitude: float | None = None
        self._self_test_done = False
        self._self_test_faults = profile.faults.fault_bits()
        self._results: OrderedDict[int, _StoredResult] = OrderedDict()
        self._commands_since_boot = 0
        self._answered: Counter[str] = Counter()  # commands answered in this boot, by name
        self._last_error = 0
        self._idle_since = 0.0
        self._operation: _Operation | None = None
        self._op_ref = 0
        self._op_start = 0.0
        self._op_length_s = 0.0
        self._measurement: _Measurement | None = None
        self._step: asyncio.TimerHandle | None = None
        self._idle_timer: asyncio.TimerHandle | None = None
        self._reboot_timers: list[asyncio.TimerHandle] = []  # the profile's reboots by uptime
        self._stale_timer: asyncio.TimerHandle | None = None

    def _child_seed(self, *key: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self._seed.entropy, spawn_key=(*self._seed.spawn_key, *key))

    # --- life cycle -------------------------------------------------------------------

    def start(self) -> None:
        """Listen to the pty and the power coil; boot now if the coil is on."""
        self._loop.add_reader(self._master, self._on_readable)
        self._table.add_power_listener(self._on_power_listener)
        if self._table.power(self.power_coil):
            self._power_on(self._clock.now())

    def close(self) -> None:
        """Stop everything and close the pty (the emulator is shutting down)."""
        self._closed = True  # the table keeps its listeners: ignore any later power change
        self._halt()
        self._loop.remove_reader(self._master)
        if self._writer_armed:
            self._loop.remove_writer(self._master)
        os.close(self._master)
        os.close(self._slave)

    def _on_power_listener(self, coil: int, on: bool) -> None:
        # The table may switch from any thread; the unit lives on its loop.
        if coil == self.power_coil:
            self._loop.call_soon_threadsafe(self._on_power, on)

    def _on_power(self, on: bool) -> None:
        if self._closed:
            return
        if on and not self._alive:
            self._power_on(self._clock.now())
        elif not on:
            self._halt()  # power gone: silence at once, RAM lost

    def _halt(self) -> None:
        """Firmware stops: no more timers, events or answers until the next boot."""
        for timer in (self._step, self._idle_timer, self._stale_timer, *self._reboot_timers):
            if timer is not None:
                timer.cancel()
        self._step = self._idle_timer = self._stale_timer = None
        self._reboot_timers = []
        self._alive = self._listening = False
        self._operation = self._measurement = None

    def _power_on(self, t: float) -> None:
        """A boot (power-on, RESET, spontaneous reboot): new BOOT_ID, the A.5 sequence."""
        self._halt()
        self._endpoint.reboot()
        self.boots += 1
        self.boot_id = int(self._boot_rng.integers(0, _U32))
        self._alive = True
        self._boot_t = t
        self._state = State.BOOT
        self._remote_latitude = None
        self._self_test_done = False
        self._results.clear()
        self._commands_since_boot = 0
        self._answered.clear()
        self._last_error = 0
        self._begin(_Operation.POWER_ON, 0, t, self.profile.timing.ready_s)
        self._at(t + self.profile.timing.hello_s, self._hello)
        for reboot in self.profile.faults.reboots_in(self.boots):
            if reboot.at_uptime_s is not None:
                at = t + reboot.at_uptime_s
                timer = self._loop.call_at(self._clock.wall_at(at), self._power_on, at)
                self._reboot_timers.append(timer)

    def _hello(self, t: float) -> None:
        self._listening = True
        p = self.profile
        self._endpoint.event(Hello(self.boot_id, self.serial, p.firmware, PROTOCOL_VERSION))
        self._send_state(t)
        self._at(self._boot_t + p.timing.spin_up_s, self._spin_up)

    def _spin_up(self, t: float) -> None:
        self._set_state(State.SPIN_UP, t)
        self._at(self._boot_t + self.profile.timing.self_test_report_s, self._power_on_report)

    def _power_on_report(self, t: float) -> None:
        self._report_self_test(0)
        self._at(self._boot_t + self.profile.timing.ready_s, self._power_on_ready)

    def _power_on_ready(self, t: float) -> None:
        self._end_operation(t)
        if self.profile.capabilities.auto_measure and self._self_test_passed():
            self._start_measurement(t, self.profile.timing.sample_ms, ref=0, auto=True)

    def _reboot(self) -> None:
        """RESET or a spontaneous reboot: silence, then HELLO with a new BOOT_ID."""
        self._power_on(self._clock.now())

    def _shut_down(self, reason: ShutdownReason, ref: int) -> None:
        self._endpoint.event(Shutdown(reason), ref=ref)
        self._halt()

    # --- scheduling -------------------------------------------------------------------

    def _at(self, t: float, step: Callable[[float], None]) -> None:
        """Run the operation's next `step(t)` at instrument time t (one step pending at once)."""
        self._step = self._loop.call_at(self._clock.wall_at(t), self._run_step, t, step)

    def _run_step(self, t: float, step: Callable[[float], None]) -> None:
        self._step = None
        step(t)

    def _begin(self, operation: _Operation, ref: int, t: float, length_s: float) -> None:
        self._operation, self._op_ref, self._op_start, self._op_length_s = (
            operation,
            ref,
            t,
            length_s,
        )

    def _end_operation(self, t: float) -> None:
        ref = self._op_ref
        self._operation, self._measurement = None, None
        self._set_state(State.READY, t, ref)
        self._touch_idle(t)

    def _touch_idle(self, t: float) -> None:
        self._idle_since = t
        if self._idle_timer is None:
            deadline = t + self.profile.timing.idle_power_off_s
            self._idle_timer = self._loop.call_at(
                self._clock.wall_at(deadline), self._idle_check, deadline
            )

    def _idle_check(self, t: float) -> None:
        """The idle timer is lazy: commands only move `_idle_since`; this re-arms or fires."""
        self._idle_timer = None
        if self._operation is not None:
            return  # the operation's end touches the idle time again
        deadline = self._idle_since + self.profile.timing.idle_power_off_s
        if t >= deadline:
            self._shut_down(ShutdownReason.AUTOMATIC, ref=0)
        else:
            self._idle_timer = self._loop.call_at(
                self._clock.wall_at(deadline), self._idle_check, deadline
            )

    # --- state reporting ---------------------------------------------------------------

    def _uptime_ms(self, t: float) -> int:
        return _u32((t - self._boot_t) * 1000.0)

    def _progress_pct(self, t: float) -> int:
        if self._operation is None or self._op_length_s <= 0:
            return 0
        return int(min(max((t - self._op_start) / self._op_length_s, 0.0), 1.0) * 100)

    def _send_state(self, t: float, ref: int | None = None) -> None:
        ref = self._op_ref if ref is None else ref
        event = StateChange(self._state, self._progress_pct(t), self._uptime_ms(t))
        self._endpoint.event(event, ref=ref)

    def _set_state(self, state: State, t: float, ref: int | None = None) -> None:
        self._state = state
        self._send_state(t, ref)

    def _self_test_passed(self) -> bool:
        return self._self_test_done and not self._self_test_faults

    def _report_self_test(self, ref: int) -> None:
        self._self_test_done = True
        faults = self._self_test_faults
        self._endpoint.event(SelfTestReport(int(not faults), faults), ref=ref)

    def _latitude(self) -> tuple[float, LatitudeSource]:
        if self._remote_latitude is not None:
            return self._remote_latitude, LatitudeSource.REMOTE
        return self.dial_latitude_deg, LatitudeSource.PANEL_DIAL

    # --- the line ----------------------------------------------------------------------

    def _on_readable(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        if not self._listening:
            return  # no firmware running: the bytes fall on the floor
        data = self._drop_received(data)
        self._receive(lambda line_t: self._endpoint.feed(data, line_t))

    def _on_stale(self) -> None:
        """The held partial frame's timeout (A.2) has passed: drop it, take what was behind."""
        self._stale_timer = None
        if self._listening:
            self._receive(self._endpoint.poll)

    def _receive(self, take: Callable[[float], list[IncomingCommand]]) -> None:
        """Execute the commands `take(line time)` completes, then wait for the partial frame
        left behind, if any, to go stale. The line's time is the loop's wall clock."""
        now = self._clock.now()
        idle_before_s = self._idle_s(now)
        commands_before = self._endpoint.command_frames
        commands = take(self._loop.time())
        if self._endpoint.command_frames > commands_before and self._operation is None:
            self._touch_idle(now)  # a command arrived (retransmissions and unknown ones too)
        for command in commands:
            if not self._listening:
                break  # an earlier command in this chunk rebooted or shut the unit down
            self._execute(command, now, idle_before_s)
            idle_before_s = self._idle_s(now)
        self._arm_stale_timer()

    def _arm_stale_timer(self) -> None:
        stale_at = self._endpoint.stale_at if self._listening else None
        timer = self._stale_timer
        if timer is not None and (stale_at is None or timer.when() != stale_at):
            timer.cancel()
            timer = self._stale_timer = None
        if timer is None and stale_at is not None:
            # At stale_at itself the frame is not stale yet (the rule is "older than"): the
            # timer then finds it held still and re-arms, and the loop's clock has moved on.
            self._stale_timer = self._loop.call_at(stale_at, self._on_stale)

    def _drop_received(self, data: bytes) -> bytes:
        rate = self.profile.faults.rx_drop_rate
        if not rate or not data:
            return data
        octets = np.frombuffer(data, dtype=np.uint8)
        return line_faults.drop_bytes(octets, rate, self._rx_rng).tobytes()

    def _transmit(self, data: bytes) -> None:
        """DeviceEndpoint's write: line faults, then the pty (never blocking the loop)."""
        rate = self.profile.faults.tx_bit_error_rate
        if rate and data:
            octets = np.frombuffer(data, dtype=np.uint8)
            data = line_faults.flip_bits(octets, rate, self._tx_rng)[0].tobytes()
        if len(self._out) + len(data) <= OUTPUT_BUFFER_MAX:
            self._out += data
        self._flush()

    def _flush(self) -> None:
        try:
            written = os.write(self._master, self._out) if self._out else 0
        except (BlockingIOError, InterruptedError):
            written = 0
        del self._out[:written]
        if self._out and not self._writer_armed:
            self._loop.add_writer(self._master, self._flush)
            self._writer_armed = True
        elif not self._out and self._writer_armed:
            self._loop.remove_writer(self._master)
            self._writer_armed = False

    # --- commands ----------------------------------------------------------------------

    def _idle_s(self, t: float) -> float:
        """A.6 idle time: since the last command or operation, 0 while one runs."""
        return 0.0 if self._operation is not None else max(t - self._idle_since, 0.0)

    def _execute(self, command: IncomingCommand, t: float, idle_before_s: float) -> None:
        """Run one command. A handler returns its reply, or None when it replied itself
        because events or a reboot must follow the reply."""
        handler = self._HANDLERS[type(command.message)]
        boots = self.boots
        try:
            reply = handler(self, command, t, idle_before_s)
        except _Refused as refusal:
            self._last_error = int(refusal.code)
            self._endpoint.nak(command, refusal.code, refusal.detail, refusal.text)
        else:
            if reply is not None:
                self._endpoint.reply(command, reply)
        if self.boots != boots or not self._alive:
            return  # RESET or POWER_OFF: the count belongs to the boot that has ended
        self._commands_since_boot += 1
        name = MsgId(command.frame.msg_id).name
        self._answered[name] += 1
        limit = self.profile.faults.reboot_after_commands
        chosen = any(
            reboot.after_command == name and reboot.nth == self._answered[name]
            for reboot in self.profile.faults.reboots_in(self.boots)
        )
        if chosen or (limit is not None and self._commands_since_boot >= limit):
            self._reboot()

    def _require_ready(self) -> None:
        if self._state in (State.BOOT, State.SPIN_UP):
            raise _Refused(NakCode.NOT_READY, f"state {self._state.name}")
        self._require_not_busy()

    def _require_not_busy(self) -> None:
        if self._operation in (_Operation.MEASUREMENT, _Operation.SELF_TEST):
            raise _Refused(NakCode.BUSY, f"{self._operation.value} running")

    def _get_info(self, command: IncomingCommand, t: float, idle_s: float) -> Info:
        caps: Capabilities = self.profile.capabilities.flags()
        return Info(self.serial, self.profile.firmware, PROTOCOL_VERSION, 0, caps, self.boot_id)

    def _reset(self, command: IncomingCommand, t: float, idle_s: float) -> None:
        self._endpoint.reply(command, Empty())
        self._reboot()

    def _self_test(self, command: IncomingCommand, t: float, idle_s: float) -> None:
        self._require_ready()
        length_s = self.profile.timing.self_test_s
        self._endpoint.reply(command, Accepted(1, round(length_s * 1000)))  # before its events
        self._begin(_Operation.SELF_TEST, command.frame.seq, t, length_s)
        self._set_state(State.SELF_TEST, t)
        self._at(t + length_s, self._self_test_done_step)

    def _self_test_done_step(self, t: float) -> None:
        self._report_self_test(self._op_ref)
        self._end_operation(t)

    def _set_latitude(self, command: IncomingCommand, t: float, idle_s: float) -> Latitude:
        self._require_not_busy()
        latitude = command.message.latitude_deg
        if not abs(latitude) <= LATITUDE_LIMIT_DEG:  # NaN fails too
            raise _Refused(NakCode.PARAM_RANGE, "latitude outside -80..80", 0)
        self._remote_latitude = latitude
        return Latitude(latitude)

    def _get_latitude(self, command: IncomingCommand, t: float, idle_s: float) -> LatitudeInfo:
        return LatitudeInfo(*self._latitude())

    def _measure(self, command: IncomingCommand, t: float, idle_s: float) -> None:
        self._require_ready()
        if not self._self_test_passed():
            raise _Refused(NakCode.SELF_TEST_FAILED, "last self-test failed")
        sample_ms = command.message.sample_ms or self.profile.timing.sample_ms
        if not SAMPLE_MS_MIN <= sample_ms <= SAMPLE_MS_MAX:
            raise _Refused(NakCode.PARAM_RANGE, "sample_ms outside 1000..600000", 0)
        expected_ms = round(self._measurement_length_s(sample_ms) * 1000)
        self._endpoint.reply(command, Accepted(1, expected_ms))  # before its events
        self._start_measurement(t, sample_ms, command.frame.seq, auto=False)

    def _get_status(self, command: IncomingCommand, t: float, idle_s: float) -> Status:
        flags = StatusFlags(0)
        latitude, source = self._latitude()
        if source is LatitudeSource.REMOTE:
            flags |= StatusFlags.LATITUDE_REMOTE
        if self._results:
            flags |= StatusFlags.RESULT_AVAILABLE
        if self._self_test_passed():
            flags |= StatusFlags.SELF_TEST_PASSED
        if self._self_test_done and self._self_test_faults:
            flags |= StatusFlags.FAULT
        return Status(
            self._state,
            self._progress_pct(t),
            flags,
            self.boot_id,
            self._uptime_ms(t),
            _u32(idle_s * 1000.0),
            latitude,
            self.profile.sensor.temperature_c,
            self._last_error,
        )

    def _get_result(self, command: IncomingCommand, t: float, idle_s: float) -> Result:
        if not self._results:
            raise _Refused(NakCode.NO_RESULT, "no result since boot")
        return next(reversed(self._results.values())).result

    def _stored_positions(
        self, result_id: int
    ) -> tuple[int, tuple[physics.PositionData, physics.PositionData]]:
        if result_id == 0 and self._results:
            result_id = next(reversed(self._results))
        stored = self._results.get(result_id)
        if stored is None:
            raise _Refused(NakCode.NO_RESULT, f"no result {result_id}")
        if stored.positions is None:
            raise _Refused(NakCode.NO_RESULT, f"result {result_id} was aborted: no raw data")
        return result_id, stored.positions

    def _get_raw(self, command: IncomingCommand, t: float, idle_s: float) -> Raw:
        result_id, positions = self._stored_positions(command.message.result_id)
        raw = tuple(RawPosition(*p.means(), p.count, p.temperature_c) for p in positions)
        return Raw(result_id, raw)

    def _get_samples(self, command: IncomingCommand, t: float, idle_s: float) -> Samples:
        if not self.profile.capabilities.samples:
            raise _Refused(NakCode.UNKNOWN_MSG, "no GET_SAMPLES on this unit")
        request: GetSamples = command.message
        result_id, positions = self._stored_positions(request.result_id)
        if request.position > 1:
            raise _Refused(NakCode.PARAM_RANGE, "position is 0 or 1", 1)
        data = positions[request.position].samples
        if request.offset >= len(data):
            raise _Refused(NakCode.PARAM_RANGE, f"offset past the {len(data)} samples", 2)
        if request.count > SAMPLES_MAX:
            raise _Refused(NakCode.PARAM_RANGE, f"count above {SAMPLES_MAX}", 3)
        rows = data[request.offset : request.offset + request.count]
        samples = tuple(Sample(*(float(v) for v in row)) for row in rows)
        return Samples(result_id, request.position, request.offset, len(samples), samples)

    def _set_cal(self, command: IncomingCommand, t: float, idle_s: float) -> Cal:
        self._require_not_busy()
        eta, mu = command.message.eta_deg, command.message.mu_deg
        if not abs(eta) <= CAL_ETA_LIMIT_DEG:
            raise _Refused(NakCode.PARAM_RANGE, "eta outside -1..1", 0)
        if not abs(mu) <= CAL_MU_LIMIT_DEG:
            raise _Refused(NakCode.PARAM_RANGE, "mu outside -5..5", 1)
        if self.profile.faults.cal_write_refused():
            raise _Refused(NakCode.CAL_WRITE_FAILED, "non-volatile write failed")
        self._cal = (eta, mu)
        return self._cal_reply()

    def _get_cal(self, command: IncomingCommand, t: float, idle_s: float) -> Cal:
        return self._cal_reply()

    def _cal_reply(self) -> Cal:
        return Cal(*self._cal, calibration_crc(*self._cal))

    def _abort(self, command: IncomingCommand, t: float, idle_s: float) -> None:
        self._endpoint.reply(command, Empty())
        if self._measurement is not None:
            self._abort_measurement(t)

    def _power_off(self, command: IncomingCommand, t: float, idle_s: float) -> None:
        self._endpoint.reply(command, Empty())
        self._shut_down(ShutdownReason.COMMANDED, ref=command.frame.seq)

    _HANDLERS: ClassVar[dict[type[Packed], Callable[..., Packed | None]]] = {
        GetInfo: _get_info,
        Reset: _reset,
        SelfTest: _self_test,
        SetLatitude: _set_latitude,
        GetLatitude: _get_latitude,
        Measure: _measure,
        GetStatus: _get_status,
        GetResult: _get_result,
        GetRaw: _get_raw,
        SetCal: _set_cal,
        GetCal: _get_cal,
        Abort: _abort,
        PowerOff: _power_off,
        GetSamples: _get_samples,
    }

    # --- a measurement (A.5): SAMPLING_A, INDEXING, SAMPLING_B, COMPUTING -----------------

    def _measurement_length_s(self, sample_ms: int) -> float:
        timing = self.profile.timing
        return 2 * sample_ms / 1000.0 + timing.indexing_s + timing.computing_s

    def _start_measurement(self, t: float, sample_ms: int, ref: int, auto: bool) -> None:
        """SAMPLING_A begins at instrument time t."""
        result_id = self._next_result_id
        self._next_result_id += 1
        rng = np.random.default_rng(self._child_seed(_STREAM_MEASUREMENT, result_id))
        drift_change = physics.draw_drift_change(self.profile, rng)
        count = physics.samples_per_position(sample_ms)
        params = self.profile.unit_params(float(count), drift_change)
        slow = physics.slow_noise(self.profile, rng)
        self._measurement = _Measurement(result_id, ref, auto, sample_ms, t, params, rng, slow)
        self._begin(_Operation.MEASUREMENT, ref, t, self._measurement_length_s(sample_ms))
        self._set_state(State.SAMPLING_A, t)
        self._at(t + sample_ms / 1000.0, self._end_window_a)

    def _sample_window(self, position: int, start: float) -> physics.PositionData:
        m = self._measurement
        assert m is not None
        instants = physics.sample_instants(start, physics.samples_per_position(m.sample_ms))
        table = np.array([self._table.attitude_at(float(ti)) for ti in instants]).reshape(-1, 3)
        case = case_attitude(
            table[:, 0],
            table[:, 1],
            table[:, 2],
            self.north_offset_deg,
            self.slot_offset_deg,
            self._table.gimbal,
        )
        return physics.simulate_position(
            position,
            case,
            self.latitude_deg,
            m.params,
            self.profile.sensor.temperature_c,
            m.rng,
            m.slow.at(instants) if m.slow.active else None,
        )

    def _end_window_a(self, t: float) -> None:
        m = self._measurement
        assert m is not None
        m.positions.append(self._sample_window(0, m.started))
        self._set_state(State.INDEXING, t)
        self._at(t + self.profile.timing.indexing_s, self._start_window_b)

    def _start_window_b(self, t: float) -> None:
        m = self._measurement
        assert m is not None
        m.window_b_start = t
        self._set_state(State.SAMPLING_B, t)
        self._at(t + m.sample_s, self._end_window_b)

    def _end_window_b(self, t: float) -> None:
        m = self._measurement
        assert m is not None
        m.positions.append(self._sample_window(1, m.window_b_start))
        self._set_state(State.COMPUTING, t)
        self._at(t + self.profile.timing.computing_s, self._finish_measurement)

    def _finish_measurement(self, t: float) -> None:
        m = self._measurement
        assert m is not None
        positions = (m.positions[0], m.positions[1])
        moved = self._table.moving_during(m.started, m.window_b_start + m.sample_s)
        latitude, _ = self._latitude()
        answer = physics.compute_answer(positions, latitude, *self._cal, moved, self.profile)
        flags = answer.flags | (ResultFlags.AUTO if m.auto else ResultFlags(0))
        result = Result(
            m.result_id,
            answer.azimuth_deg,
            answer.pitch_deg,
            answer.roll_deg,
            latitude,
            _u32((t - m.started) * 1000.0),
            flags,
            answer.sigma_deg,
        )
        self._publish(result, positions, t)

    def _abort_measurement(self, t: float) -> None:
        m = self._measurement
        assert m is not None
        if self._step is not None:
            self._step.cancel()
            self._step = None
        flags = ResultFlags.ABORTED | physics.calibration_flag(*self._cal)
        if m.auto:
            flags |= ResultFlags.AUTO
        latitude, _ = self._latitude()
        duration_ms = _u32((t - m.started) * 1000.0)
        nan = math.nan
        result = Result(m.result_id, nan, nan, nan, latitude, duration_ms, flags, nan)
        self._publish(result, None, t)

    def _publish(
        self,
        result: Result,
        positions: tuple[physics.PositionData, physics.PositionData] | None,
        t: float,
    ) -> None:
        ref = self._op_ref
        self._results[result.result_id] = _StoredResult(result, positions)
        while len(self._results) > RESULTS_KEPT:
            self._results.popitem(last=False)
        self._end_operation(t)
        self._endpoint.event(ResultEvent(**dataclasses.asdict(result)), ref=ref)
