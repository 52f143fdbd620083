"""Calibration write: the estimate stored in the unit (SET_CAL), read back (GET_CAL) and its
crc32 checked; what the unit holds afterwards is journalled as the unit's calibration."""

from __future__ import annotations

from typing import TYPE_CHECKING

from bench.instruments import CalibrationNotStored, NorthFinderInstrument, UnitRefused
from bench.run.steps.base import CheckSpec, Step
from bench.run.steps.calibration_data import PRODUCT, CalibrationRun

if TYPE_CHECKING:
    from bench.calibration_checks import StoredCalibration
    from bench.run.sequencer import Sequencer

CHECKS = (
    CheckSpec("write_read_back", "", "==", None, "GET_CAL's crc32 against that of SET_CAL's bytes"),
)


def store(driver: NorthFinderInstrument, eta_deg: float, mu_deg: float) -> StoredCalibration:
    """SET_CAL and GET_CAL; a refusal or a read-back that differs is for the write check to
    judge (exit 1), not the end of the run: the estimate is kept either way."""
    from bench.calibration_checks import StoredCalibration
    from protocol.messages import calibration_crc

    expected = calibration_crc(eta_deg, mu_deg)
    try:
        read_back = driver.write_calibration(eta_deg, mu_deg)
    except UnitRefused as exc:
        return StoredCalibration(expected, None, str(exc))
    except CalibrationNotStored as exc:
        return StoredCalibration(expected, exc.reply, str(exc))
    return StoredCalibration(
        expected, read_back, f"GET_CAL holds what SET_CAL wrote (crc32 {expected:#010x})"
    )


def run(seq: Sequencer) -> None:
    calibration: CalibrationRun = seq.products[PRODUCT]
    if not calibration.result.eta_separable:
        return  # nothing to write: the write check says so
    session = seq.sessions[0]
    result = calibration.result
    stored = store(session.driver, result.eta_deg.value, result.mu_deg.value)
    calibration.stored = stored
    if stored.verified:
        calibration.document["written"] = {**stored.read_back, "verified": True}
        # What the unit holds now is a fact of the run, like the calibration a RESULT reports.
        held = {k: v for k, v in stored.read_back.items() if k != "verified"}
        seq.record("unit", slot=session.slot, fields={"calibration": held})
    what = "written and verified" if stored.verified else "not stored"
    seq.unit_event(session.slot, "calibration", f"{what}: {stored.detail}")


STEP = Step("calibration_write", run, checks=CHECKS, in_plan=False)
