"""An in-memory rate table (`bench.instruments.RateTableInstrument`): it is where it was told
to be at once, turns while in rate mode, and faults, creeps or lacks axes as scripted."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from bench.angles import heading_deg
from bench.config.table_map import TableAttitude
from bench.instruments import TableError

# How far a creeping table has turned by the time the bench reads it back (deg): ten times
# what the procedure tolerates as standing still.
CREEP_DEG = 0.01


@dataclass(frozen=True)
class TableConfig:
    """`fail_at_move`: the move (1, 2, ...) that faults with TableError; `creep_at_moves`:
    moves after which the table turns by CREEP_DEG during the measurement made there;
    `axes`: the axes the table has (one without pitch and roll cannot tilt);
    `tilt_stops_at_deg`: pitch and roll stop short there (and read back where they stopped)."""

    fail_at_move: int | None = None
    creep_at_moves: frozenset[int] = frozenset()
    axes: tuple[str, ...] = ("azimuth", "pitch", "roll")
    power_control: bool = False
    tilt_stops_at_deg: float | None = None


@dataclass
class FakeRateTable:
    config: TableConfig = field(default_factory=TableConfig)
    url: str = "fake-table"

    def __post_init__(self) -> None:
        self.attitude = TableAttitude(0.0, 0.0, 0.0)
        self.rate_dps: float | None = None
        self.moves: list[TableAttitude] = []  # every move commanded, in order
        self.stops = 0
        self.connected = False
        self._power: dict[int | None, bool] = {}
        self._crept_at: int | None = None
        self._lock = threading.Lock()  # the units sample from the sequencer's threads

    # ------------------------------------------------------------------ the Protocol

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def has_axis(self, name: str) -> bool:
        return name in self.config.axes

    def move_to(
        self, azimuth: float, pitch: float = 0.0, roll: float = 0.0, timeout_s: float | None = None
    ) -> TableAttitude:
        if self.rate_dps is not None:
            raise TableError(f"{self.url}: move commanded while turning at {self.rate_dps} deg/s")
        if len(self.moves) + 1 == self.config.fail_at_move:
            raise TableError(f"{self.url}: fault at move {self.config.fail_at_move} (scripted)")
        target = TableAttitude(
            heading_deg(azimuth),
            self._tilt(pitch) if self.has_axis("pitch") else 0.0,
            self._tilt(roll) if self.has_axis("roll") else 0.0,
        )
        self.moves.append(target)
        self.attitude = target
        return target

    def _tilt(self, angle_deg: float) -> float:
        stop = self.config.tilt_stops_at_deg
        return angle_deg if stop is None else max(-stop, min(stop, angle_deg))

    def start_rate(self, rate_dps: float) -> None:
        self.rate_dps = rate_dps

    def stop(self) -> bool:
        self.stops += 1
        self.rate_dps = None
        return True

    def read_attitude(self) -> TableAttitude:
        return self.attitude

    def set_unit_power(self, on: bool, slot: int | None = None) -> None:
        self._power[slot] = on

    def unit_power(self, slot: int | None = None) -> bool:
        return self._power.get(slot, self._power.get(None, not self.config.power_control))

    # ------------------------------------------------------------------ for the units

    def during_measurement(self) -> tuple[TableAttitude, bool]:
        """What a unit sampling now sees: the angles, and whether the table turns. A table
        scripted to creep at this move turns by CREEP_DEG once its first unit has sampled."""
        with self._lock:
            seen = self.attitude, self.rate_dps is not None
            move = len(self.moves)
            if move in self.config.creep_at_moves and self._crept_at != move:
                self._crept_at = move
                azimuth, pitch, roll = self.attitude
                self.attitude = TableAttitude(heading_deg(azimuth + CREEP_DEG), pitch, roll)
            return seen
