"""The emulated rate table: motion physics and the ICD part B state machine, without Modbus.

Nothing ticks. Every command starts a motion *segment* at the instrument time it is taken;
within a segment each axis moves at constant velocity from its start angle for a known
duration and then holds. Any instant's angles, rates and status bits therefore follow
analytically from the segments, which is what lets the emulated north finder ask, exactly,
where the table was and whether it moved during a sampling window that is already over.

Simplifications, all within what the ICD allows:
- POSITION moves run every axis at exactly `slew_dps` (each axis arrives when its own travel
  is done; the others already hold), with no acceleration phase.
- STOP, a fault and an emergency stop hold the table where it is at once (an immediate
  deceleration).
- The table's zero reference is never lost: HOMED stays set from power-up.
- An emergency stop is latched (ESTOP, FAULT code 3) until CLEAR_FAULT, as if the button was
  pressed and released; `inject_estop()` stands in for the button.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from enum import Enum

from bench.angles import heading_deg, short_way
from bench.attitude import ICD_GIMBAL_CHAIN, GimbalChain
from bench.config.table_map import (
    AXES,
    Command,
    Fault,
    Mode,
    StatusBit,
    TableAttitude,
    TableMap,
)
from bench.emulator.clock import InstrumentClock

IN_POSITION_TOLERANCE_DEG = 0.001
SETTLE_S = 0.5  # every axis within tolerance this long before IN_POSITION (ICD part B)

# ICD part B's travel, rate limit and default slew.
ICD_TRAVEL_DEG = {"azimuth": (0.0, 360.0), "pitch": (-30.0, 30.0), "roll": (-30.0, 30.0)}
ICD_RATE_LIMIT_DPS = 100.0
ICD_SLEW_DPS = 20.0

PowerListener = Callable[[int, bool], None]


def valid_slew(slew_dps: float) -> bool:
    """Positive and finite: a slew `set_slew` takes and the Modbus server accepts."""
    return math.isfinite(slew_dps) and slew_dps > 0.0


@dataclass(frozen=True)
class _AxisMotion:
    """Constant velocity from `start_deg` for `duration_s`, then hold at `end_deg`."""

    start_deg: float
    velocity_dps: float = 0.0
    duration_s: float = 0.0
    end_deg: float | None = None

    @classmethod
    def held(cls, angle_deg: float) -> _AxisMotion:
        return cls(start_deg=angle_deg, end_deg=angle_deg)

    @classmethod
    def travel(cls, start_deg: float, delta_deg: float, speed_dps: float) -> _AxisMotion:
        return cls(
            start_deg=start_deg,
            velocity_dps=math.copysign(speed_dps, delta_deg) if delta_deg else 0.0,
            duration_s=abs(delta_deg) / speed_dps,
            end_deg=start_deg + delta_deg,
        )

    def angle(self, elapsed_s: float) -> float:
        if elapsed_s >= self.duration_s and self.end_deg is not None:
            return self.end_deg
        return self.start_deg + self.velocity_dps * max(elapsed_s, 0.0)

    def velocity(self, elapsed_s: float) -> float:
        return self.velocity_dps if 0.0 <= elapsed_s < self.duration_s else 0.0


class _Kind(Enum):
    HOLD = "hold"
    POSITION = "position"
    RATE = "rate"


@dataclass(frozen=True)
class _Segment:
    """The table's motion from `start` until `end` (instrument seconds; inf: still running)."""

    start: float
    kind: _Kind
    motions: Mapping[str, _AxisMotion]
    in_position_at: float = math.inf  # POSITION: when the move ends in position
    end: float = math.inf

    def attitude(self, t: float) -> TableAttitude:
        angles = self.unwrapped(t)
        return TableAttitude(
            heading_deg(angles["azimuth"]), angles.get("pitch", 0.0), angles.get("roll", 0.0)
        )

    def unwrapped(self, t: float) -> dict[str, float]:
        return {axis: motion.angle(t - self.start) for axis, motion in self.motions.items()}

    def moving_at(self, t: float) -> bool:
        return any(motion.velocity(t - self.start) for motion in self.motions.values())

    def moves_within(self, t0: float, t1: float) -> bool:
        """True if an axis moves at some instant of [t0, t1] inside this segment."""
        for motion in self.motions.values():
            until = min(self.start + motion.duration_s, self.end)
            if motion.velocity_dps and self.start < until and self.start <= t1 and until > t0:
                return True
        return False

    def completed_by(self, t: float) -> bool:
        return self.kind is _Kind.POSITION and t >= self.in_position_at


@dataclass(frozen=True)
class TableState:
    """What the table reports at one instant (the input registers, by name)."""

    time: float
    attitude: TableAttitude
    azimuth_rate_dps: float
    status: frozenset[StatusBit]
    fault: Fault
    move_count: int


class TableSimulator:
    """One rate table in instrument time, driven by setpoints and commands (ICD part B).

    Setpoints (targets, rate, slew, mode) are only stored when written; they act when GO is
    taken, as on the real table. Thread-safe: the Modbus server and the emulated units run on
    the emulator's loop, tests and the runner may call in from other threads.
    """

    def __init__(
        self,
        clock: InstrumentClock,
        limits: Mapping[str, tuple[float, float]] = ICD_TRAVEL_DEG,
        axes: tuple[str, ...] = AXES,
        power_coils: int = 1,
        rate_limit_dps: float = ICD_RATE_LIMIT_DPS,
        slew_dps: float = ICD_SLEW_DPS,
        history: int = 4096,
        gimbal: GimbalChain = ICD_GIMBAL_CHAIN,
    ):
        if "azimuth" not in axes or not set(axes) <= set(AXES):
            raise ValueError(f"axes must include azimuth and come from {AXES}, not {axes}")
        self._clock = clock
        self.axes = tuple(axis for axis in AXES if axis in axes)
        # The axes' order and senses from outer to inner: what the platform's attitude is made
        # of (`bench.attitude.case_attitude`); the motion physics below does not depend on it.
        self.gimbal = gimbal
        self._limits = {axis: limits[axis] for axis in self.axes}
        self._rate_limit_dps = rate_limit_dps
        self._lock = threading.RLock()
        self._targets = dict.fromkeys(self.axes, 0.0)
        self._rate_dps = 0.0
        self._slew_dps = 0.0
        self.set_slew(slew_dps)
        self._mode = Mode.STOP
        self._fault = Fault.NONE
        self._estop = False
        # The first segment reaches back forever: before power-up the table stood at zero.
        rest = {axis: _AxisMotion.held(0.0) for axis in self.axes}
        self._segments: deque[_Segment] = deque([_Segment(-math.inf, _Kind.HOLD, rest)], history)
        self._completed_moves = 0  # moves ended in position, in segments no longer current
        self._power = [False] * power_coils
        self._power_listeners: list[PowerListener] = []

    @classmethod
    def from_map(cls, clock: InstrumentClock, table_map: TableMap) -> TableSimulator:
        """The table a map file describes: its axes, gimbal chain, travel, rate limit, slew
        and coils."""
        travel = {axis: table_map.axes.travel(axis) for axis in table_map.axes.names}
        return cls(
            clock,
            limits={axis: (t.min_deg, t.max_deg) for axis, t in travel.items()},
            axes=table_map.axes.names,
            # Without coils the units hang on one supply outside the map, switched by nobody.
            power_coils=len(table_map.coils.addresses) if table_map.coils else 1,
            rate_limit_dps=table_map.rate_limit_dps,
            slew_dps=table_map.slew_default_dps,
            gimbal=table_map.axes.gimbal_chain,
        )

    # --- setpoints (holding registers) ---

    def target(self, axis: str) -> float:
        return self._targets[axis]

    def set_target(self, axis: str, angle_deg: float) -> None:
        with self._lock:
            self._targets[axis] = angle_deg

    @property
    def rate_dps(self) -> float:
        return self._rate_dps

    def set_rate(self, rate_dps: float) -> None:
        with self._lock:
            self._rate_dps = rate_dps

    @property
    def slew_dps(self) -> float:
        return self._slew_dps

    def set_slew(self, slew_dps: float) -> None:
        """ValueError unless positive and finite: a table cannot be told to move at 0."""
        if not valid_slew(slew_dps):
            raise ValueError(f"slew must be positive and finite, not {slew_dps!r}")
        with self._lock:
            self._slew_dps = slew_dps

    @property
    def mode(self) -> Mode:
        return self._mode

    def set_mode(self, mode: Mode) -> None:
        with self._lock:
            self._mode = mode

    # --- commands ---

    def execute(self, command: Command) -> None:
        """Take one command now (the `command` register then reads 0 again)."""
        with self._lock:
            t = self._clock.now()
            if command is Command.STOP:
                self._hold(t)
            elif command is Command.CLEAR_FAULT:
                self._fault, self._estop = Fault.NONE, False
            elif self._fault is not Fault.NONE:
                return  # a fault blocks GO and HOME until CLEAR_FAULT
            elif command is Command.HOME:
                self._move_to(t, dict.fromkeys(self.axes, 0.0))
            elif self._mode is Mode.POSITION:
                self._go_position(t)
            elif self._mode is Mode.RATE:
                self._go_rate(t)
            else:
                self._hold(t)  # GO in mode STOP: nothing to go to

    def inject_estop(self) -> None:
        """The emergency-stop button: motion stops, ESTOP and FAULT (code 3) latch."""
        with self._lock:
            self._estop = True
            self._set_fault(self._clock.now(), Fault.EMERGENCY_STOP)

    def _go_position(self, t: float) -> None:
        targets = dict(self._targets)
        for axis, target in targets.items():
            low, high = self._limits[axis]
            if not low <= target <= high:  # NaN fails too
                self._set_fault(t, Fault.TRAVEL_LIMIT)
                return
        self._move_to(t, targets)

    def _go_rate(self, t: float) -> None:
        if not abs(self._rate_dps) <= self._rate_limit_dps:
            self._set_fault(t, Fault.TRAVEL_LIMIT)
            return
        start = self._segments[-1].unwrapped(t)
        motions = {axis: _AxisMotion.held(angle) for axis, angle in start.items()}
        motions["azimuth"] = _AxisMotion(
            start["azimuth"], velocity_dps=self._rate_dps, duration_s=math.inf
        )
        self._begin(_Segment(t, _Kind.RATE, motions))

    def _move_to(self, t: float, targets: Mapping[str, float]) -> None:
        """A POSITION segment to `targets`, azimuth the short way round."""
        start = self._segments[-1].unwrapped(t)
        motions: dict[str, _AxisMotion] = {}
        settled_from = t
        for axis, target in targets.items():
            if axis == "azimuth":
                delta = short_way(heading_deg(start[axis]), target)
            else:
                delta = target - start[axis]
            motions[axis] = _AxisMotion.travel(start[axis], delta, self._slew_dps)
            within = max(abs(delta) - IN_POSITION_TOLERANCE_DEG, 0.0) / self._slew_dps
            settled_from = max(settled_from, t + within)
        self._begin(_Segment(t, _Kind.POSITION, motions, in_position_at=settled_from + SETTLE_S))

    def _set_fault(self, t: float, fault: Fault) -> None:
        self._fault = fault
        self._hold(t)

    def _hold(self, t: float) -> None:
        current = self._segments[-1]
        if current.kind is _Kind.HOLD:
            return  # already holding; do not grow the history on repeated stops
        held = {axis: _AxisMotion.held(angle) for axis, angle in current.unwrapped(t).items()}
        self._begin(_Segment(t, _Kind.HOLD, held))

    def _begin(self, segment: _Segment) -> None:
        current = self._segments[-1]
        if current.completed_by(segment.start):
            self._completed_moves += 1
        self._segments[-1] = replace(current, end=segment.start)
        self._segments.append(segment)

    # --- what the table reports ---

    def state(self) -> TableState:
        """The input registers now, all from one instant."""
        with self._lock:
            t = self._clock.now()
            segment = self._segments[-1]
            status = {StatusBit.HOMED}
            if segment.moving_at(t):
                status.add(StatusBit.MOVING)
            if segment.completed_by(t):
                status.add(StatusBit.IN_POSITION)
            if self._fault is not Fault.NONE:
                status.add(StatusBit.FAULT)
            if self._estop:
                status.add(StatusBit.ESTOP)
            return TableState(
                time=t,
                attitude=segment.attitude(t),
                azimuth_rate_dps=segment.motions["azimuth"].velocity(t - segment.start),
                status=frozenset(status),
                fault=self._fault,
                move_count=self._completed_moves + int(segment.completed_by(t)),
            )

    def attitude_at(self, t: float) -> TableAttitude:
        """The angles at instrument time `t`, exactly (a later t assumes no new command)."""
        with self._lock:
            return self._segment_at(t).attitude(t)

    def moving_during(self, t0: float, t1: float) -> bool:
        """True if any axis moved at any instant of [t0, t1] (instrument seconds)."""
        if t1 < t0:
            raise ValueError(f"empty interval [{t0}, {t1}]")
        with self._lock:
            self._segment_at(t0)  # raises if t0 is older than the kept history
            return any(
                segment.moves_within(t0, t1)
                for segment in self._segments
                if segment.start <= t1 and segment.end > t0
            )

    def _segment_at(self, t: float) -> _Segment:
        for segment in reversed(self._segments):
            if segment.start <= t:
                return segment
        raise LookupError(f"instrument time {t} is older than the table's kept history")

    # --- unit power coils ---

    @property
    def power_coils(self) -> int:
        return len(self._power)

    def power(self, coil: int) -> bool:
        return self._power[coil]

    def set_power(self, coil: int, on: bool) -> None:
        """Switch one dut_power coil; listeners hear of changes only, after the switch."""
        with self._lock:
            changed = self._power[coil] != on
            self._power[coil] = on
            listeners = list(self._power_listeners)
        if changed:
            for listener in listeners:
                listener(coil, on)

    def add_power_listener(self, callback: PowerListener) -> None:
        """`callback(coil_index, on)` each time a coil changes."""
        with self._lock:
            self._power_listeners.append(callback)
