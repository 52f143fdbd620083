"""What the procedure needs of its instruments: the north finder and the rate table as typing
Protocols, with the outcomes and the failures they report.

The procedure (`bench.run`) talks only to these. The real drivers (`bench.drivers.northfinder`
on a serial link, `bench.drivers.ratetable` on Modbus) implement them, and so do the in-memory
instruments of `bench.fakes` that `tests/procedure` runs the procedure on: labgrid's split of
protocol, driver and fake.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from bench.config.table_map import TableAttitude
from bench.errors import RunAborted
from protocol import messages as m
from protocol.link import NakError

AutomaticPolicy = Literal["wait", "abort"]
"""What to do with the measurement a unit with capability b0 starts by itself after a boot:
wait for its RESULT, or ABORT it."""

Notify = Callable[[str, str], None]
StateCallback = Callable[[str, int], None]


class UnitLost(RunAborted):
    """The unit stopped answering or its port went away for good."""


class UnitRefused(NakError, RunAborted):
    """A NAK the operation cannot live with; still a NakError for callers that expect one."""

    def __init__(self, url: str, refusal: NakError):
        super().__init__(refusal.nak, refusal.command)
        self.args = (f"{url}: {refusal}",)


class CalibrationNotStored(RunAborted):
    """SET_CAL or GET_CAL answered other values than were written; `reply` holds its fields."""

    def __init__(self, message: str, reply: dict[str, Any]):
        super().__init__(message)
        self.reply = reply


class OperationLost(RunAborted):
    """The operation under way was lost; `NorthFinder.reestablish` and a repeat recover it.
    Left unhandled it ends the run like any RunAborted (exit 3)."""


class UnitRebooted(OperationLost):
    """A new BOOT_ID appeared: whatever the unit was doing, and its latitude, are gone."""

    def __init__(self, boot_id: int):
        super().__init__(f"unit rebooted (BOOT_ID {boot_id:#010x})")
        self.boot_id = boot_id


class PortReopened(OperationLost):
    """The link died (port closed, or the unit fell silent) and was re-established."""

    def __init__(self, url: str, reason: str, downtime_s: float):
        super().__init__(f"{url}: {reason}; link back after {downtime_s:.2f} s")
        self.reason = reason
        self.downtime_s = downtime_s


@dataclass(frozen=True)
class PowerCame:
    """The bench switched a unit's power on: its link's event cursor from just before, and
    the instant it did (host monotonic seconds), from which its time to first north runs."""

    cursor: int
    at: float


@dataclass
class PowerOnOutcome:
    hello: m.Hello
    info: m.Info
    self_test: dict[str, Any] | None
    auto_result: dict[str, Any] | None
    time_to_first_north_s: float | None


@dataclass
class MeasurementOutcome:
    result: dict[str, Any]
    raw: list[dict[str, Any]] | None
    calibration: dict[str, Any] | None
    samples: list[list[dict[str, Any]]] = field(default_factory=list)


# ICD A.5: a unit sends HELLO this soon (instrument seconds, with headroom) after its power
# came or a RESET; before it, nothing it is sent is answered.
HELLO_AFTER_BOOT_S = 2.0


class TableError(RunAborted):
    """The table faulted, refused, timed out or could not be reached (exit code 3)."""


class NorthFinderInstrument(Protocol):
    """One north finder on the table (ICD part A), as the procedure uses it.

    Every operation raises `OperationLost` (a reboot, a reopened port: re-establish and
    repeat), `UnitLost` or `UnitRefused`; none hides what the unit did.
    """

    notify: Notify
    on_state: StateCallback

    @property
    def boot_id(self) -> int | None:
        """The BOOT_ID the bench's settings were made in (None before the first HELLO)."""
        ...

    def event_cursor(self) -> int:
        """Where the unit's events stand now: a power-on waits for those after it."""
        ...

    def identify(self) -> m.Info: ...

    def power_on(
        self, latitude_deg: float, *, powered: PowerCame | None = None
    ) -> PowerOnOutcome: ...

    def self_test(self) -> dict[str, Any]: ...

    def probe_latitude(self, latitude_deg: float) -> str:
        """SET_LATITUDE that must be refused: the NAK code's name, or "ACCEPTED"."""
        ...

    def set_latitude(self, latitude_deg: float, *, wait_if_busy: bool = True) -> float: ...

    def measure(self, sample_ms: int) -> MeasurementOutcome: ...

    def outcome_of(self, result: dict[str, Any]) -> MeasurementOutcome: ...

    def write_calibration(self, eta_deg: float, mu_deg: float) -> dict[str, Any]: ...

    def reestablish(
        self,
        latitude_deg: float,
        serial: str,
        *,
        automatic: AutomaticPolicy = "abort",
        still_since: float | None = None,
    ) -> MeasurementOutcome | None: ...

    def link_counters(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


class RateTableInstrument(Protocol):
    """The rate table (ICD part B), as the procedure uses it; failures are `TableError`."""

    url: str

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def has_axis(self, name: str) -> bool: ...

    def move_to(
        self, azimuth: float, pitch: float = 0.0, roll: float = 0.0, timeout_s: float | None = None
    ) -> TableAttitude:
        """Move, wait until in position, return the angles read there (the reference)."""
        ...

    def start_rate(self, rate_dps: float) -> None: ...

    def stop(self) -> bool:
        """STOP; False if the table could not be told (it never raises)."""
        ...

    def read_attitude(self) -> TableAttitude: ...

    def set_unit_power(self, on: bool, slot: int | None = None) -> None: ...

    def unit_power(self, slot: int | None = None) -> bool: ...
