"""The plan file: what an acceptance or calibration run does, and what passes.

    schema = "northbench.plan/1"
    name = "quick"
    description = "smoke test"
    sample_s = 20                  # per position, instrument seconds (the unit's default: 50)
    repeats = 1
    settle_s = 1                   # wait after IN_POSITION before MEASURE
    after_reboot = "wait"          # or "abort": the automatic measurement after a reboot
    steps = ["power_on", "self_test", "orientations"]
    orientations = [{azimuth_deg = 0}, {azimuth_deg = 45, pitch_deg = 5, roll_deg = -5}]
    [grid]                         # headings times tilts, appended after `orientations`
    headings_deg = [90, 180, 270]
    tilts = [{pitch_deg = 0, roll_deg = 0}]
    [motion]                       # needed by the "motion" step: expect MOTION
    rate_dps = 5.0
    sample_s = 20
    [tilt_alarm]                   # needed by the "tilt_alarm" step: expect TILT_EXCEEDED
    pitch_deg = 20.0
    [latitude_range]               # needed by the "latitude_range" step: expect PARAM_RANGE
    latitude_deg = 95.0
    [limits]                       # pass/fail limits; defaults are the unit's acceptance spec
    [decision]                     # the acceptance rule and its sequential design (optional)
    [unit_spec]                    # nominal error sources behind each predicted error
    [[prompts]]                    # optional operator prompts, as in the station file

Angles are the table's commanded 3-2-1 Euler angles in degrees, times instrument seconds.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    Field,
    PrivateAttr,
    ValidationInfo,
    create_model,
    field_validator,
)
from pydantic_core import PydanticCustomError

from bench.config.loader import Heading, StrictModel, load_toml
from bench.config.prompts import Prompt
from bench.model import UnitSpec
from bench.orientation import Orientation
from bench.run.steps import PLAN_STEPS, STEPS_WITH_SECTION

UNIT_DEFAULT_SAMPLE_S = 50.0
"""ICD A.5: the unit's default sample time per position."""
TILT_ALARM_DEG = 15.0
"""ICD A.5: beyond this pitch or roll the unit flags TILT_EXCEEDED (exactly 15 is valid)."""
UNIT_LATITUDE_LIMIT_DEG = 80.0
"""ICD A.3: SET_LATITUDE accepts -80..80."""

# The registry of steps says which a plan may name (and in which order an error lists them).
StepName = Literal[PLAN_STEPS]  # type: ignore[valid-type]
TableTilt = Annotated[float, Field(ge=-30, le=30)]  # ICD part B: pitch and roll travel
SampleSeconds = Annotated[float, Field(ge=1, le=600)]  # ICD A.3: MEASURE 1000..600000 ms
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class OrientationEntry(StrictModel):
    """One orientation as a plan file writes it; the bench's is `bench.orientation`."""

    azimuth_deg: Heading
    pitch_deg: TableTilt = 0.0
    roll_deg: TableTilt = 0.0

    def at(self, index: int) -> Orientation:
        return Orientation(self.azimuth_deg, self.pitch_deg, self.roll_deg, index)


class Tilt(StrictModel):
    pitch_deg: TableTilt = 0.0
    roll_deg: TableTilt = 0.0


class Grid(StrictModel):
    headings_deg: list[Heading] = Field(min_length=1)
    tilts: list[Tilt] = Field(default_factory=lambda: [Tilt()], min_length=1)

    def expand(self) -> list[OrientationEntry]:
        """Every heading with every tilt: headings in the outer loop, tilts in the inner."""
        return [
            OrientationEntry(azimuth_deg=heading, pitch_deg=tilt.pitch_deg, roll_deg=tilt.roll_deg)
            for heading in self.headings_deg
            for tilt in self.tilts
        ]


class MotionStep(StrictModel):
    """Spin the table during a measurement: the result must be flagged MOTION, not VALID."""

    rate_dps: float = Field(ge=-100, le=100)  # ICD part B: RATE mode range
    sample_s: SampleSeconds

    @field_validator("rate_dps")
    @classmethod
    def _moves(cls, rate_dps: float) -> float:
        if rate_dps == 0:
            raise PydanticCustomError("zero_rate", "must not be 0: the table would not move")
        return rate_dps


class TiltAlarmStep(StrictModel):
    """Tilt past the alarm limit: the result must be flagged TILT_EXCEEDED, not VALID."""

    azimuth_deg: Heading = 0.0
    pitch_deg: TableTilt = 0.0
    # Validated when left out too: an empty [tilt_alarm] would tilt nothing.
    roll_deg: TableTilt = Field(default=0.0, validate_default=True)

    @field_validator("roll_deg")
    @classmethod
    def _beyond_alarm(cls, roll_deg: float, info: ValidationInfo) -> float:
        pitch_deg = info.data.get("pitch_deg", 0.0)
        if max(abs(pitch_deg), abs(roll_deg)) <= TILT_ALARM_DEG:
            raise PydanticCustomError(
                "tilt_not_beyond_alarm",
                "pitch_deg or roll_deg must exceed {limit} degrees in magnitude",
                {"limit": TILT_ALARM_DEG},
            )
        return roll_deg


class LatitudeRangeStep(StrictModel):
    """Send a latitude the unit must refuse with NAK PARAM_RANGE."""

    latitude_deg: float = Field(allow_inf_nan=False)

    @field_validator("latitude_deg")
    @classmethod
    def _outside_unit_range(cls, latitude_deg: float) -> float:
        if abs(latitude_deg) <= UNIT_LATITUDE_LIMIT_DEG:
            raise PydanticCustomError(
                "latitude_in_range",
                "must be outside -{limit}..{limit}, where the unit refuses it",
                {"limit": UNIT_LATITUDE_LIMIT_DEG},
            )
        return latitude_deg


class Limits(StrictModel):
    """Pass/fail limits; the defaults are the unit's acceptance specification."""

    azimuth_rms_deg: Positive = 0.1
    azimuth_max_abs_deg: Positive = 0.3
    azimuth_mean_deg: Positive = 0.1
    pitch_max_abs_deg: Positive = 0.05
    roll_max_abs_deg: Positive = 0.05
    time_to_first_north_s: Positive = 180.0  # ICD A.5
    firmware_arithmetic_deg: Positive = 0.001
    # Orientation results without VALID a unit may give (each retry's too): none by default,
    # because a still orientation without a valid result is a defect of the unit.
    invalid_results: int = Field(default=0, ge=0)
    # The latitude a RESULT says the unit used, against the station's (ICD A.4: f32).
    latitude_used_deg: Positive = 1e-4
    # Confidence of the chi-square upper bound on the RMS: a run whose RMS estimate passes but
    # whose bound does not is marginal.
    rms_confidence: float = Field(default=0.90, gt=0, lt=1)


class DecisionSection(StrictModel):
    """The `[decision]` section: the acceptance rule and, optionally, its sequential design
    (bench.decision.sequential.SequentialDesign; docs/decision.md derives the defaults).

    Without the section a plan gets the guarded rule and a fixed sample: a plan that does
    not state its rule gets the one whose consumer's risk is bounded (ISO 14253-1's default,
    conformance proven), never silently the one that passes half the units at the limit."""

    rule: Literal["guarded", "simple"] = "guarded"
    sequential: bool = False
    good_rms_ratio: Positive = 0.5
    bad_rms_ratio: Positive = 1.0
    alpha: float = Field(default=0.01, gt=0, lt=0.5)  # producer's risk
    beta: float = Field(default=0.05, gt=0, lt=0.5)  # consumer's risk
    block_size: int = Field(default=4, ge=1, le=360)
    min_orientations: int = Field(default=4, ge=1)
    # The confidence of the bounds at the sequential looks; None: max(plan's, 1 - beta).
    confidence: float | None = Field(default=None, gt=0, lt=1)
    # The mean's bound may have its own confidence; None: the one above.
    mean_confidence: float | None = Field(default=None, gt=0, lt=1)
    # The pass boundary at each look before the truncation, as the RMS over the limit (0: no
    # pass there); None: Wald's pass line. Used only where the station reaches the plan's
    # whole list: the ratios were designed for its looks (docs/decision.md).
    pass_rms_ratios: list[Annotated[float, Field(ge=0)]] | None = None
    # How many times an orientation whose result is not VALID is measured again.
    invalid_retries: int = Field(default=1, ge=0, le=10)

    @field_validator("bad_rms_ratio")
    @classmethod
    def _bad_above_good(cls, bad: float, info: ValidationInfo) -> float:
        if bad <= info.data.get("good_rms_ratio", 0.0):
            raise PydanticCustomError("bad_not_above_good", "must be above good_rms_ratio")
        return bad


NOMINAL_UNIT_SPEC = UnitSpec(
    residual_drift_x_dph=0.005,
    residual_drift_y_dph=0.005,
    eta_residual_deg=0.005,
    latitude_error_deg=0.01,
    accel_bias_residual_g=1e-4,
    arw_dpsh=0.001,
)
"""The unit's nominal errors, from which each orientation's error is predicted: what a plan
states where its `[unit_spec]` (or a key of it) is absent. No slow noise (bias instability,
rate random walk) by default: white noise."""

# The `[unit_spec]` section: bench.model.UnitSpec's own fields, each a size (>= 0, finite),
# defaulting to the nominal spec; validated, it becomes that UnitSpec, the one type the
# model, the run and the calibration read.
_UnitSpecSection = create_model(
    "UnitSpec",
    __base__=StrictModel,
    **{
        field.name: (NonNegative, getattr(NOMINAL_UNIT_SPEC, field.name))
        for field in dataclasses.fields(UnitSpec)
    },
)
UnitSpecSection = Annotated[
    _UnitSpecSection, AfterValidator(lambda section: UnitSpec(**dict(section)))
]


class CharacterizationLimits(StrictModel):
    """`northbench characterize`'s limits on the noise read off the Allan deviation (each
    optional: a missing one is a skipped check). docs/characterization.md derives them."""

    arw_dpsh: Positive | None = None
    """Angle random walk of each gyro, deg/sqrt(h)."""
    bias_instability_dph: Positive | None = None
    """Bias instability of each gyro, deg/h."""
    accel_white_noise_g: Positive | None = None
    """White noise of each accelerometer per 1 Hz sample, g."""
    accel_bias_instability_g: Positive | None = None
    """Bias instability of each accelerometer, g."""


class Characterization(StrictModel):
    """The `[characterization]` section: the limits, and the sample time per position of the
    acceptance plan whose azimuth noise floor the measured noise predicts."""

    limits: CharacterizationLimits = CharacterizationLimits()
    acceptance_sample_s: SampleSeconds = UNIT_DEFAULT_SAMPLE_S


class Plan(StrictModel):
    schema_: Literal["northbench.plan/1"] = Field(alias="schema")
    name: str = Field(min_length=1)
    description: str = ""
    sample_s: SampleSeconds = UNIT_DEFAULT_SAMPLE_S
    repeats: int = Field(default=1, ge=1, le=1000)
    settle_s: float = Field(default=1.0, ge=0, le=600)
    # A unit that rebooted during a run measures by itself once READY (ICD A.5, capability
    # b0): "wait" for that result (kept as the interrupted measurement when the table stood
    # still at its orientation all through it), or "abort" it and measure again at once.
    after_reboot: Literal["wait", "abort"] = "wait"
    orientations: list[OrientationEntry] = Field(default_factory=list)
    grid: Grid | None = None
    motion: MotionStep | None = None
    tilt_alarm: TiltAlarmStep | None = None
    latitude_range: LatitudeRangeStep | None = None
    limits: Limits = Limits()
    decision: DecisionSection = DecisionSection()
    unit_spec: UnitSpecSection = NOMINAL_UNIT_SPEC
    characterization: Characterization | None = None
    # Asked after the station's own prompts (optional; see bench.config.prompts).
    prompts: list[Prompt] = Field(default_factory=list)
    # Last, so that its validator sees every section it depends on.
    steps: list[StepName] = Field(min_length=1)

    _sha256: str = PrivateAttr(default="")

    @field_validator("steps")
    @classmethod
    def _steps_have_what_they_need(cls, steps: list[str], info: ValidationInfo) -> list[str]:
        if len(set(steps)) != len(steps):
            raise PydanticCustomError("duplicate_step", "each step may appear only once")
        for step in STEPS_WITH_SECTION:
            if step in steps and info.data.get(step) is None:
                raise PydanticCustomError(
                    "missing_section", "step '{step}' needs a [{step}] section", {"step": step}
                )
        has_orientations = info.data.get("orientations") or info.data.get("grid")
        if "orientations" in steps and not has_orientations:
            raise PydanticCustomError(
                "no_orientations", "step 'orientations' needs `orientations` or a [grid]"
            )
        return steps

    @property
    def sha256(self) -> str:
        """Hex SHA-256 of the plan file's bytes (empty for a plan not read by load_plan)."""
        return self._sha256

    @property
    def sample_ms(self) -> int:
        """`sample_s` as MEASURE's sample_ms."""
        return round(self.sample_s * 1000)

    def orientation_list(self) -> list[Orientation]:
        """The explicit orientations, then the grid's, in file order (`index` 0 on)."""
        entries = [*self.orientations, *(self.grid.expand() if self.grid else [])]
        return [entry.at(index) for index, entry in enumerate(entries)]

    def level_only(self) -> list[Orientation]:
        """The orientations with zero tilt: all a table without tilt axes can reach."""
        return [orientation for orientation in self.orientation_list() if not orientation.tilted]


def load_plan(path: Path) -> Plan:
    """Read and validate a plan file, remembering the SHA-256 of its bytes for the report."""
    plan = load_toml(path, Plan)
    plan._sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
    return plan
