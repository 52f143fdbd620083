"""Calibration data: eta and mu estimated from the orientations' RAW means (ICD part C) of the
one unit on the table, with the noise its own samples showed; `northbench calibrate` runs
it after the plan's steps. Its checks judge the estimate (bench.calibration_checks)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from bench.errors import BadInput, RunAborted
from bench.run import evaluate
from bench.run.steps.base import CheckSpec, Step

if TYPE_CHECKING:
    from bench import calibration as cal
    from bench.model import UnitSpec
    from bench.run.records import MeasurementRecord
    from bench.run.sequencer import Sequencer

# Used only when a unit keeps no 1 Hz samples to measure its own accelerometer noise.
FALLBACK_ACCEL_NOISE_G = 5e-5
# What the step leaves in the sequencer's `products`: calibration.json's content so far.
PRODUCT = "calibration"

# The estimator's checks (their rules: bench.calibration_checks), in the order shown.
CHECKS = (
    CheckSpec(
        "eta_sigma_deg",
        "deg",
        "<=",
        None,
        "the estimate's sigma of eta against 1.5 times its Cramer-Rao bound",
    ),
    CheckSpec(
        "mu_sigma_deg", "deg", "<=", None, "the estimate's sigma of mu against 1.5 times its bound"
    ),
    CheckSpec(
        "residual_chi2", "", "<=", None, "the residuals' chi-square against its 99.9 % quantile"
    ),
    CheckSpec("outlier_orientations", "", "<=", None, "orientations whose residual is an outlier"),
)


def per_sample_sigmas(records: Sequence[MeasurementRecord], plan: Any) -> cal.ChannelSigmas:
    """1-sigma of one 1 Hz sample per channel: pooled over the unit's own samples if it
    reported them (bench.calibration_noise), else the plan's spec."""
    from bench import calibration as cal
    from bench import calibration_noise
    from bench.model import UnitParams

    pooled = calibration_noise.pooled_sample_sigmas(p for record in records for p in record.raw)
    if pooled is not None:
        return pooled
    spec = UnitParams(
        arw_dpsh=plan.unit_spec.arw_dpsh, accel_noise_g=FALLBACK_ACCEL_NOISE_G, sample_s=1.0
    )
    return cal.ChannelSigmas.from_unit_params(spec)


def observations(
    records: Sequence[MeasurementRecord],
    per_sample: cal.ChannelSigmas,
    spec: UnitSpec,
    latitude: float,
) -> list[cal.CalibrationObservation]:
    """One observation per record, its sigmas for its own positions' sample count."""
    from bench import calibration as cal
    from bench import calibration_noise

    return [
        cal.CalibrationObservation(
            raw=evaluate.raw_means(record.raw),
            azimuth_deg=record.truth["azimuth_deg"],
            pitch_deg=record.truth["pitch_deg"],
            roll_deg=record.truth["roll_deg"],
            latitude_deg=latitude,
            sigma=calibration_noise.position_mean_sigmas(
                per_sample, record.raw[0]["samples"], spec
            ),
        )
        for record in records
    ]


def run(seq: Sequencer) -> None:
    """The estimate of the first (only) unit, as calibration.json's content, into
    `seq.products[PRODUCT]`; bad input when the plan's geometry cannot give one."""
    from bench import calibration as cal
    from bench import calibration_noise

    session = seq.sessions[0]
    unit = seq.unit(session.slot)
    records = [m for m in unit.measurements if m.step == "orientation" and m.raw]
    if not records:
        raise RunAborted("calibrate: no RAW data was collected")
    per_sample = per_sample_sigmas(records, seq.plan)
    observed = observations(records, per_sample, seq.plan.unit_spec, seq.latitude_deg)
    try:
        result = cal.estimate_calibration(observed)
    except cal.GeometryError as exc:
        raise BadInput(f"plan {seq.plan.name!r}: orientations: {exc}") from None
    type_b = calibration_noise.MuTypeB.of(
        session.seating_sigma_deg, [record.table["azimuth_deg"] for record in records]
    )
    document: dict[str, Any] = {
        "serial": unit.serial,
        "run_id": seq.state.header["run_id"],
        **result.as_dict(),
        "mu_uncertainty": type_b.uncertainty(result.mu_deg.sigma if result.mu_deg else None),
        # The first orientation's (every orientation of a plan has the same sample count).
        "channel_sigmas": dataclasses.asdict(observed[0].sigma),
        "channel_sample_sigmas": dataclasses.asdict(per_sample),
        "slow_noise_stated": calibration_noise.stated_slow_noise(seq.plan.unit_spec),
        "calibration_before": records[-1].calibration,
        "written": None,
    }
    if not result.eta_separable:
        document["refused"] = result.message
    seq.products[PRODUCT] = CalibrationRun(document, result, type_b)


@dataclasses.dataclass
class CalibrationRun:
    """What the calibration's steps produced: calibration.json's content, the estimate, the
    stated uncertainty of mu and (after calibration_write) what the unit stored."""

    document: dict[str, Any]
    result: Any  # bench.calibration.CalibrationResult
    type_b: Any  # bench.calibration_noise.MuTypeB
    stored: Any = None  # bench.calibration_checks.StoredCalibration once written


STEP = Step("calibration_data", run, checks=CHECKS, in_plan=False)
