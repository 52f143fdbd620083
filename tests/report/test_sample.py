"""The sample report every other test renders is a valid report.json with a sound model."""

from __future__ import annotations

import json
import math
from datetime import datetime
from importlib import resources

import jsonschema
import pytest

from .sample import (
    DRIFT_SIGMA_DPH,
    EARTH_RATE_DPH,
    HOSTILE_SERIAL,
    LATITUDE_DEG,
    build_sample,
    predicted_sigma_deg,
)


@pytest.fixture(scope="module")
def run():
    return build_sample()


def test_sample_validates_against_the_versioned_schema(run):
    schema = json.loads((resources.files("bench") / "schemas" / "report-1.json").read_text())
    # Through JSON and back: what is checked is what a file would hold.
    jsonschema.Draft202012Validator(schema).validate(json.loads(json.dumps(run.report)))


def test_sample_timestamps_are_iso_8601_utc(run):
    stamps = [run.report["started"], run.report["finished"]]
    stamps += [
        m[k]
        for u in run.report["units"]
        for m in u["measurements"]
        for k in ("started", "finished")
    ]
    for stamp in stamps:
        assert datetime.fromisoformat(stamp).utcoffset().total_seconds() == 0


def test_sample_covers_every_outcome_and_a_hostile_unit(run):
    outcomes = {c["outcome"] for u in run.report["units"] for c in u["checks"]}
    assert outcomes == {"pass", "marginal", "fail", "skipped", "error"}
    assert HOSTILE_SERIAL in {u["serial"] for u in run.report["units"]}


def test_raw_means_are_the_means_of_the_samples(run):
    for unit in run.report["units"]:
        for m in unit["measurements"]:
            for position, raw in enumerate(m["raw"]):
                samples = run.samples[(unit["slot"], m["result_id"], position)]
                assert raw["samples"] == len(samples)
                mean = sum(s["gx_dph"] for s in samples) / len(samples)
                assert raw["gx_dph"] == pytest.approx(mean, rel=1e-12)


def test_level_raw_data_hold_the_earth_rate_and_no_tilt(run):
    """At level, the half-difference of the gyro pair has the horizontal earth rate's size."""
    m = run.report["units"][0]["measurements"][0]
    p0, p1 = m["raw"]
    wx, wy = (p0["gx_dph"] - p1["gx_dph"]) / 2, (p0["gy_dph"] - p1["gy_dph"]) / 2
    horizontal = EARTH_RATE_DPH * math.cos(math.radians(LATITUDE_DEG))
    assert math.hypot(wx, wy) == pytest.approx(horizontal, abs=0.05)
    assert abs(p0["ax_g"] - p1["ax_g"]) / 2 < 1e-3


def test_predicted_sigma_at_level_is_drift_over_horizontal_earth_rate():
    """At level the drift sensitivities reduce to sec(phi)/We whatever the heading."""
    expected = math.degrees(
        DRIFT_SIGMA_DPH / (EARTH_RATE_DPH * math.cos(math.radians(LATITUDE_DEG)))
    )
    for heading in (0.0, 33.0, 90.0, 200.0):
        assert predicted_sigma_deg(heading, 0.0, 0.0) == pytest.approx(expected, rel=1e-12)
