"""An in-memory north finder (`bench.instruments.NorthFinderInstrument`).

Its physics is the reference model's, not a copy of the bench's evaluation: each RAW is
`bench.model.forward_raw` at the case attitude (`bench.attitude.case_attitude`) of the unit
on the fake table, at the site's latitude, with the unit's own noise; its answer is ICD part
C in float32 (`bench.model.solve`) on that RAW with the calibration it stores and the
latitude it was given. A unit `azimuth_bias_deg` off carries that much mounting error the
stored calibration does not undo, so its firmware arithmetic is right and its azimuth wrong.

Faults are scripted by operation and count (`Fault`): a reboot (its automatic measurement
then standing in for the interrupted one, or not), a lost operation (PortReopened), a NAK, a
result without VALID. No time passes: durations are reported in instrument seconds as
configured, and nothing sleeps.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from bench import attitude, model
from bench.config.plan import UNIT_DEFAULT_SAMPLE_S
from bench.fakes.table import FakeRateTable
from bench.instruments import (
    AutomaticPolicy,
    MeasurementOutcome,
    Notify,
    PortReopened,
    PowerCame,
    PowerOnOutcome,
    StateCallback,
    UnitLost,
    UnitRebooted,
    UnitRefused,
)
from protocol import messages as m
from protocol.link import NakError

Operation = Literal[
    "power_on",
    "self_test",
    "probe_latitude",
    "set_latitude",
    "measure",
    "outcome_of",
    "write_calibration",
    "reestablish",
]
# ICD A.5: beyond this pitch or roll a RESULT is TILT_EXCEEDED (at the 0.01 deg it reports).
TILT_LIMIT_DEG = 15.0
TILT_RESOLUTION_DEG = 0.01
# ICD A.3: SET_LATITUDE takes -80..80.
LATITUDE_LIMIT_DEG = 80.0
PROTOCOL_VERSION = 1
TEMPERATURE_C = 25.0


@dataclass(frozen=True)
class Fault:
    """At the `at`-th call (1, 2, ...) of `operation`, instead of doing it:

    - "reboot": the unit boots again (new BOOT_ID, latitude and results gone) and raises
      UnitRebooted; with `stands_in` its automatic measurement after the boot is offered as
      the interrupted measurement when the bench re-establishes it and waits for it;
    - "lost": the operation is lost with the link, which comes back (PortReopened);
    - "nak": the unit refuses it with NAK `nak` (UnitRefused);
    - "invalid" (a measurement): the result comes, flagged MOTION, without VALID.
    """

    operation: Operation
    at: int
    kind: Literal["reboot", "lost", "nak", "invalid"]
    nak: str = "SELF_TEST_FAILED"
    stands_in: bool = True


@dataclass(frozen=True)
class UnitConfig:
    """One unit: identity, noise, errors, timing and faults. `eta_deg` and `mu_deg` are the
    stored calibration, which matches the unit's true index and mounting errors except for
    `azimuth_bias_deg` of mounting error it does not undo."""

    serial: str = "FAKE-0001"
    firmware: str = "fake-1.0"
    capabilities: tuple[str, ...] = ("AUTO_MEASURE",)
    seed: int = 0
    arw_dpsh: float = 0.001
    accel_noise_g: float = 2e-5
    azimuth_bias_deg: float = 0.0
    eta_deg: float = 0.0
    mu_deg: float = 0.0
    # ICD A.5: boot, spin-up, self-test and the automatic measurement, instrument seconds.
    first_north_s: float = 150.0
    self_test_faults: tuple[str, ...] = ()
    # The NAK the unit gives an out-of-range SET_LATITUDE ("ACCEPTED": it takes it).
    latitude_range_answer: str = "PARAM_RANGE"
    faults: tuple[Fault, ...] = ()


@dataclass
class FakeNorthFinder:
    """One unit on `table` at `slot_offset_deg`, at a site at `latitude_deg` whose table's
    zero points at `north_offset_deg` true."""

    table: FakeRateTable
    latitude_deg: float
    config: UnitConfig = field(default_factory=UnitConfig)
    north_offset_deg: float = 0.0
    slot_offset_deg: float = 0.0
    gimbal: attitude.GimbalChain = attitude.ICD_GIMBAL_CHAIN
    url: str = "fake-unit"

    def __post_init__(self) -> None:
        self.notify: Notify = lambda level, text: None
        self.on_state: StateCallback = lambda state, progress: None
        self.calls: Counter[str] = Counter()  # every operation asked of the unit, by name
        self.measurements = 0  # MEASURE commands that produced a result
        self.calibration_writes: list[tuple[float, float]] = []
        self._rng = np.random.default_rng(self.config.seed)
        self._capabilities = m.Capabilities(0)
        for name in self.config.capabilities:
            self._capabilities |= m.Capabilities[name]
        self._boot = 0x1000 * (self.config.seed + 1)
        self._settings_boot: int | None = None  # the boot the bench's latitude was set in
        self._latitude: float | None = None
        self._cal = (self.config.eta_deg, self.config.mu_deg)
        self._results: dict[int, MeasurementOutcome] = {}
        self._last_result_id = 0
        self._automatic_stands_in = False

    # ------------------------------------------------------------------ faults

    def _operation(self, name: Operation) -> Fault | None:
        """Count the call; a scripted reboot, loss or NAK is raised here, an "invalid" fault
        is returned for the measurement to apply."""
        self.calls[name] += 1
        for fault in self.config.faults:
            if fault.operation != name or fault.at != self.calls[name]:
                continue
            if fault.kind == "reboot":
                self._reboot(stands_in=fault.stands_in)
                raise UnitRebooted(self._boot)
            if fault.kind == "lost":
                raise PortReopened(self.url, f"port closed during {name} (scripted)", 0.5)
            if fault.kind == "nak":
                self._refuse(fault.nak, name)
            return fault
        return None

    def _refuse(self, code: str, what: str) -> None:
        nak = m.Nak(0, m.NakCode[code], 0, f"{what} refused")
        raise UnitRefused(self.url, NakError(nak, m.GetStatus()))

    def _reboot(self, *, stands_in: bool) -> None:
        self._boot += 1
        self._latitude = None
        self._results.clear()
        self._automatic_stands_in = stands_in and self._measures_at_power_on()

    def _measures_at_power_on(self) -> bool:
        return m.Capabilities.AUTO_MEASURE in self._capabilities and self._self_test_passed()

    def _self_test_passed(self) -> bool:
        return not self.config.self_test_faults

    # ------------------------------------------------------------------ physics

    def _case_attitude(self, table: tuple[float, float, float]) -> tuple[float, float, float]:
        azimuth, pitch, roll = attitude.case_attitude(
            *table, self.north_offset_deg, self.slot_offset_deg, self.gimbal
        )
        return float(azimuth), float(pitch), float(roll)

    def _measurement(self, sample_ms: int, *, auto: bool, invalid: bool = False) -> dict:
        """One measurement at the table's attitude now: RAW from the forward model, the
        answer from part C in float32, kept for `outcome_of`; returns the RESULT's fields."""
        assert self._latitude is not None
        table, turning = self.table.during_measurement()
        sample_s = sample_ms // 1000  # A.6: whole 1 Hz samples per position
        eta, mu = self._cal
        params = model.UnitParams(
            eta_deg=eta,
            mu_deg=mu + self.config.azimuth_bias_deg,
            arw_dpsh=self.config.arw_dpsh,
            accel_noise_g=self.config.accel_noise_g,
            sample_s=float(sample_s),
        )
        raw = model.forward_raw(*self._case_attitude(table), self.latitude_deg, params, self._rng)
        solved = model.solve(raw, self._latitude, eta, mu, dtype=np.float32)
        pitch, roll = float(solved.pitch_deg), float(solved.roll_deg)
        flags = m.ResultFlags.CAL_APPLIED if (eta, mu) != (0.0, 0.0) else m.ResultFlags(0)
        if auto:
            flags |= m.ResultFlags.AUTO
        if turning or invalid:
            flags |= m.ResultFlags.MOTION
        if max(abs(pitch), abs(roll)) - TILT_LIMIT_DEG > TILT_RESOLUTION_DEG / 2:
            flags |= m.ResultFlags.TILT_EXCEEDED
        azimuth = sigma = math.nan
        if not flags & (m.ResultFlags.MOTION | m.ResultFlags.TILT_EXCEEDED):
            flags |= m.ResultFlags.VALID
            azimuth = float(solved.azimuth_deg)
            budget = model.error_budget(
                azimuth,
                pitch,
                roll,
                self._latitude,
                model.UnitSpec(arw_dpsh=self.config.arw_dpsh),
                total_sample_s=2.0 * sample_s,
                accel_noise_g=self.config.accel_noise_g,
            )
            sigma = float(np.float32(budget.noise_sigma_deg))
        self._last_result_id += 1
        # Two measurement windows and the index turn between them, as the unit reports it.
        duration_ms = 2 * sample_s * 1000 + 2000
        result = m.message_fields(
            m.Result(
                self._last_result_id,
                azimuth,
                pitch,
                roll,
                self._latitude,
                duration_ms,
                flags,
                sigma,
            )
        )
        positions = [
            m.message_fields(m.RawPosition(*(float(v) for v in p), sample_s, TEMPERATURE_C))
            for p in raw.positions()
        ]
        self._results[result["result_id"]] = MeasurementOutcome(
            result, positions, self._calibration()
        )
        return result

    def _calibration(self) -> dict[str, Any]:
        eta, mu = self._cal
        return m.message_fields(m.Cal(eta, mu, m.calibration_crc(eta, mu)))

    # ------------------------------------------------------------------ the Protocol

    @property
    def boot_id(self) -> int | None:
        return self._settings_boot

    def event_cursor(self) -> int:
        return sum(self.calls.values())

    def identify(self) -> m.Info:
        return m.Info(
            self.config.serial,
            self.config.firmware,
            PROTOCOL_VERSION,
            0,
            self._capabilities,
            self._boot,
        )

    def power_on(self, latitude_deg: float, *, powered: PowerCame | None = None) -> PowerOnOutcome:
        """A fresh boot (the power just came, or a RESET), the latitude during spin-up, the
        power-on self-test, and with capability b0 the automatic measurement."""
        self._operation("power_on")
        if self.table.config.power_control and not self.table.unit_power():
            raise UnitLost(f"{self.url}: no answer, the unit's power is off")
        self._reboot(stands_in=False)
        self._settings_boot = self._boot
        self._latitude = float(np.float32(latitude_deg))
        info = self.identify()
        hello = m.Hello(self._boot, info.serial, info.firmware, PROTOCOL_VERSION)
        auto_result = None
        first_north = None
        if self._measures_at_power_on():
            auto_result = self._measurement(round(UNIT_DEFAULT_SAMPLE_S * 1000), auto=True)
            if "VALID" in auto_result["flags"]:
                first_north = self.config.first_north_s
        return PowerOnOutcome(hello, info, self._self_test_report(), auto_result, first_north)

    def _self_test_report(self) -> dict[str, Any]:
        return {"passed": self._self_test_passed(), "faults": list(self.config.self_test_faults)}

    def self_test(self) -> dict[str, Any]:
        self._operation("self_test")
        return self._self_test_report()

    def probe_latitude(self, latitude_deg: float) -> str:
        self._operation("probe_latitude")
        if (
            abs(latitude_deg) <= LATITUDE_LIMIT_DEG
            or self.config.latitude_range_answer == "ACCEPTED"
        ):
            self._latitude = float(np.float32(latitude_deg))
            return "ACCEPTED"
        return self.config.latitude_range_answer

    def set_latitude(self, latitude_deg: float, *, wait_if_busy: bool = True) -> float:
        self._operation("set_latitude")
        if abs(latitude_deg) > LATITUDE_LIMIT_DEG:
            self._refuse("PARAM_RANGE", "SET_LATITUDE")
        self._latitude = float(np.float32(latitude_deg))
        self._settings_boot = self._boot
        return self._latitude

    def measure(self, sample_ms: int) -> MeasurementOutcome:
        fault = self._operation("measure")
        if not self._self_test_passed():
            self._refuse("SELF_TEST_FAILED", "MEASURE")
        if self._latitude is None or self._settings_boot != self._boot:
            self._refuse("NOT_READY", "MEASURE in a boot the bench has not set up")
        result = self._measurement(sample_ms, auto=False, invalid=fault is not None)
        self.measurements += 1
        return self._results[result["result_id"]]

    def outcome_of(self, result: dict[str, Any]) -> MeasurementOutcome:
        self._operation("outcome_of")
        kept = self._results.get(result["result_id"])
        if kept is None:
            self._refuse("NO_RESULT", "GET_RAW")
        assert kept is not None
        return kept

    def write_calibration(self, eta_deg: float, mu_deg: float) -> dict[str, Any]:
        self._operation("write_calibration")
        self._cal = (eta_deg, mu_deg)
        self.calibration_writes.append(self._cal)
        return {**self._calibration(), "verified": True}

    def reestablish(
        self,
        latitude_deg: float,
        serial: str,
        *,
        automatic: AutomaticPolicy = "abort",
        still_since: float | None = None,
    ) -> MeasurementOutcome | None:
        """The same unit READY with its latitude; after a reboot whose automatic measurement
        may stand in, that measurement when the bench waits for it with the table still."""
        self._operation("reestablish")
        if serial and serial != self.config.serial:
            raise UnitLost(f"{self.url}: another unit answers (serial {self.config.serial!r})")
        self._latitude = float(np.float32(latitude_deg))
        self._settings_boot = self._boot
        stands_in, self._automatic_stands_in = self._automatic_stands_in, False
        if not (stands_in and automatic == "wait" and still_since is not None):
            return None
        result = self._measurement(round(UNIT_DEFAULT_SAMPLE_S * 1000), auto=True)
        return self._results[result["result_id"]]

    def link_counters(self) -> dict[str, Any]:
        return {"operations": dict(sorted(self.calls.items()))}

    def close(self) -> None:
        """Nothing to close: no port."""
