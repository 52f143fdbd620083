"""A unit profile: everything that makes one emulated north finder differ from another.

A profile is a TOML file (see fixtures/units/) describing the unit's identity, its true sensor
errors (what the physics uses), the calibration its non-volatile memory holds when the
emulator starts (what the unit's own computation uses), its timings (ICD A.5) and the faults
to inject. The true errors and the stored calibration are separate on purpose: a badly
calibrated unit is one whose stored calibration differs from its true eta and mu.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator, model_validator

from bench.config.loader import StrictModel, load_toml
from bench.model import UnitParams
from protocol.messages import COMMANDS, Capabilities, MsgId, SelfTestFaults

NonNegative = Annotated[float, Field(ge=0.0)]
Probability = Annotated[float, Field(ge=0.0, le=1.0)]
Positive = Annotated[float, Field(gt=0.0)]

# ICD A.3: MEASURE's sample time per position, 0 meaning this default.
SAMPLE_MS_MIN = 1000
SAMPLE_MS_MAX = 600_000
# ICD A.3: SET_LATITUDE's and SET_CAL's ranges, each -limit..limit.
LATITUDE_LIMIT_DEG = 80.0
CAL_ETA_LIMIT_DEG = 1.0
CAL_MU_LIMIT_DEG = 5.0


def _ascii_field(value: str, size: int = 16) -> str:
    """Serial and firmware travel as NUL-padded 16-byte ASCII (GET_INFO, HELLO)."""
    if not value.isascii() or len(value) > size or "\0" in value:
        raise ValueError(f"must be at most {size} ASCII characters without NUL")
    return value


class CapabilitiesSection(StrictModel):
    """GET_INFO capability bits."""

    auto_measure: bool = True
    samples: bool = True

    def flags(self) -> Capabilities:
        bits = Capabilities(0)
        if self.auto_measure:
            bits |= Capabilities.AUTO_MEASURE
        if self.samples:
            bits |= Capabilities.GET_SAMPLES
        return bits


class SensorSection(StrictModel):
    """The unit's true errors, in the sensor frame (ICD A.4), and its environment.

    The drift change is what the gyro's drift does between the two positions: a constant part
    and a random part drawn for each measurement (1-sigma per axis). Accelerometer noise is the
    1-sigma of one 1 Hz sample; ARW is the gyro's angle random walk. The slow noise is
    optional (none when absent): bias instability (flicker, the Allan deviation's floor divided
    by 0.664) of the gyros and the accelerometers, and the gyros' rate random walk
    (`bench.sensor_noise`).
    """

    eta_deg: float = 0.0
    mu_deg: float = 0.0
    drift_x_dph: float = 0.0
    drift_y_dph: float = 0.0
    drift_change_x_dph: float = 0.0
    drift_change_y_dph: float = 0.0
    drift_change_sigma_dph: NonNegative = 0.0
    accel_bias_x_g: float = 0.0
    accel_bias_y_g: float = 0.0
    accel_noise_g: NonNegative = 0.0
    arw_dpsh: NonNegative = 0.0
    bias_instability_dph: NonNegative = 0.0
    rrw_dphph: NonNegative = 0.0
    accel_bias_instability_g: NonNegative = 0.0
    temperature_c: float = 25.0


class CalibrationSection(StrictModel):
    """What the non-volatile memory holds at the emulator's start (SET_CAL's ranges)."""

    eta_deg: Annotated[float, Field(ge=-CAL_ETA_LIMIT_DEG, le=CAL_ETA_LIMIT_DEG)] = 0.0
    mu_deg: Annotated[float, Field(ge=-CAL_MU_LIMIT_DEG, le=CAL_MU_LIMIT_DEG)] = 0.0


class TimingSection(StrictModel):
    """Instrument-time instants after power-on (ICD A.5) and operation lengths, in seconds.

    Defaults follow the ICD. A profile may break the ICD's limits on purpose (a slow unit
    whose first north comes late); only the order of the power-on events is enforced.
    """

    sample_ms: Annotated[int, Field(ge=SAMPLE_MS_MIN, le=SAMPLE_MS_MAX)] = 50_000
    hello_s: NonNegative = 0.2
    spin_up_s: NonNegative = 10.0
    self_test_report_s: NonNegative = 58.0
    ready_s: NonNegative = 60.0
    indexing_s: NonNegative = 6.0
    computing_s: NonNegative = 0.5
    self_test_s: Positive = 10.0
    idle_power_off_s: Positive = 1800.0

    @model_validator(mode="after")
    def _power_on_order(self) -> TimingSection:
        order = (self.hello_s, self.spin_up_s, self.self_test_report_s, self.ready_s)
        if list(order) != sorted(order):
            raise ValueError("need hello_s <= spin_up_s <= self_test_report_s <= ready_s")
        return self


# Command names a reboot may follow (ICD A.3): RESET and POWER_OFF end the boot themselves.
REBOOT_AFTER_COMMANDS = tuple(
    msg_id.name for msg_id in COMMANDS if msg_id not in (MsgId.RESET, MsgId.POWER_OFF)
)


class RebootFault(StrictModel):
    """One spontaneous reboot (a brown-out) at a chosen point of one boot.

    `boot` counts the unit's boots since the emulator started: 1 is the first power-up, and
    every RESET, power cycle and reboot starts the next. The reboot comes at the instrument
    uptime `at_uptime_s` of that boot (0.1: before its HELLO, 30: in SPIN_UP, 100: during
    the automatic measurement), or right after the unit answered the `nth` command named
    `after_command` (an ICD A.3 name such as GET_RAW) in that boot.
    """

    boot: int = Field(ge=1)
    at_uptime_s: NonNegative | None = None
    after_command: str | None = None
    nth: int = Field(default=1, ge=1)

    @field_validator("after_command")
    @classmethod
    def _known_command(cls, name: str | None) -> str | None:
        if name is not None and name not in REBOOT_AFTER_COMMANDS:
            raise ValueError(
                f"unknown command {name!r} (known: {', '.join(REBOOT_AFTER_COMMANDS)})"
            )
        return name

    @model_validator(mode="after")
    def _one_point(self) -> RebootFault:
        if (self.at_uptime_s is None) == (self.after_command is None):
            raise ValueError("give exactly one of at_uptime_s and after_command")
        return self


class FaultsSection(StrictModel):
    """Faults to inject.

    self_test_faults: names of SELF_TEST_REPORT bits (POWER, SPIN, REBALANCE, GYRO, ACCEL,
    INDEXER, TEMPERATURE, MEMORY); any of them fails the self-test, MEMORY also fails every
    SET_CAL (A.6). cal_write_fails: the non-volatile write fails although the self-test does
    not see it. reboot_after_commands: the unit reboots by itself after answering that many
    commands since its boot, in every boot. reboots: reboots at chosen points of chosen
    boots (`RebootFault`), e.g. `reboots = [{boot = 2, after_command = "MEASURE", nth = 2},
    {boot = 3, at_uptime_s = 100}]`. Line faults: each bit the unit sends is flipped with
    tx_bit_error_rate, each byte it receives is lost with rx_drop_rate.
    """

    self_test_faults: list[str] = Field(default_factory=list)
    reboot_after_commands: Annotated[int, Field(ge=1)] | None = None
    reboots: list[RebootFault] = Field(default_factory=list)
    cal_write_fails: bool = False
    tx_bit_error_rate: Probability = 0.0
    rx_drop_rate: Probability = 0.0

    @field_validator("self_test_faults")
    @classmethod
    def _known_faults(cls, names: list[str]) -> list[str]:
        unknown = [name for name in names if name not in SelfTestFaults.__members__]
        if unknown:
            known = ", ".join(SelfTestFaults.__members__)
            raise ValueError(f"unknown fault {unknown[0]!r} (known: {known})")
        return names

    def fault_bits(self) -> SelfTestFaults:
        bits = SelfTestFaults(0)
        for name in self.self_test_faults:
            bits |= SelfTestFaults[name]
        return bits

    def cal_write_refused(self) -> bool:
        return self.cal_write_fails or "MEMORY" in self.self_test_faults

    def reboots_in(self, boot: int) -> list[RebootFault]:
        """The chosen reboots of boot number `boot` (1: the first power-up)."""
        return [reboot for reboot in self.reboots if reboot.boot == boot]


class UnitProfile(StrictModel):
    """One emulated north finder."""

    serial: str = "NF-0001"
    firmware: str = "1.0.0"
    # The panel dial's latitude setting; None: set to the station's true latitude.
    dial_latitude_deg: (
        Annotated[float, Field(ge=-LATITUDE_LIMIT_DEG, le=LATITUDE_LIMIT_DEG)] | None
    ) = None
    # How the unit sits on its table slot, turned about the platform's z axis.
    slot_offset_deg: float = 0.0
    # The line's baud rate (ICD: 115200 by default; 38400 and 921600 too). A pty carries
    # bytes at any speed, so it only sets the unit's stale-frame timeout (A.2); like the
    # timings, a profile may leave the ICD's list on purpose (a slow 9600 line).
    baudrate: Annotated[int, Field(gt=0)] = 115200
    capabilities: CapabilitiesSection = CapabilitiesSection()
    sensor: SensorSection = SensorSection()
    calibration: CalibrationSection = CalibrationSection()
    timing: TimingSection = TimingSection()
    faults: FaultsSection = FaultsSection()

    _serial_ascii = field_validator("serial", "firmware")(_ascii_field)

    def unit_params(
        self, sample_s: float, random_drift_change_dph: tuple[float, float] = (0.0, 0.0)
    ) -> UnitParams:
        """The reference model's parameters for one measurement of this unit."""
        s = self.sensor
        return UnitParams(
            eta_deg=s.eta_deg,
            mu_deg=s.mu_deg,
            drift_x_dph=s.drift_x_dph,
            drift_y_dph=s.drift_y_dph,
            drift_change_x_dph=s.drift_change_x_dph + random_drift_change_dph[0],
            drift_change_y_dph=s.drift_change_y_dph + random_drift_change_dph[1],
            accel_bias_x_g=s.accel_bias_x_g,
            accel_bias_y_g=s.accel_bias_y_g,
            arw_dpsh=s.arw_dpsh,
            accel_noise_g=s.accel_noise_g,
            sample_s=sample_s,
        )


def load_profile(path: Path) -> UnitProfile:
    """Read a unit profile; a bad file raises BadInput naming file, key and value."""
    return load_toml(path, UnitProfile)
