"""The bench's two angle conventions (bench.angles): a heading in [0, 360), a difference in
(-180, 180]. The expected values are worked by hand from those intervals, edges first."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bench.angles import difference_deg, heading_deg, short_way
from bench.model import azimuth_error_deg
from bench.run.evaluate import errors


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (180.0, 180.0),  # half a turn is +180 ...
        (-180.0, 180.0),  # ... from either side
        (540.0, 180.0),
        (-540.0, 180.0),
        (360.0, 0.0),
        (-360.0, 0.0),
        (190.0, -170.0),
        (-190.0, 170.0),
        (0.25, 0.25),
        (-0.25, -0.25),
    ],
)
def test_a_difference_is_in_minus_180_exclusive_to_180_inclusive(angle, expected):
    assert difference_deg(angle) == expected


@pytest.mark.parametrize("angle", [-1e-17, 1e-9, -0.0123456789, 359.9876543])
def test_a_small_difference_comes_back_to_within_two_roundings_at_the_size_of_a_turn(angle):
    # 180 - a rounds at ulp(180) / 2, the sum with 360 at ulp(540) / 2: 7.1e-14 deg at most.
    expected = angle - 360.0 if angle > 180.0 else angle
    bound = (np.spacing(180.0) + np.spacing(540.0)) / 2
    assert abs(difference_deg(angle) - expected) <= bound


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (360.0, 0.0),
        (-90.0, 270.0),
        (720.5, 0.5),
        (-1e-17, 0.0),  # -1e-17 mod 360 rounds to 360.0: folded back to 0
        (359.5, 359.5),
        (0.0, 0.0),
    ],
)
def test_a_heading_is_in_0_inclusive_to_360_exclusive(angle, expected):
    assert heading_deg(angle) == expected


def test_next_to_half_a_turn_rounding_stays_in_the_interval():
    # Just past +180 and just short of -180 are near -180 and +180: never -180 itself.
    for angle in (180.0 + 1e-14, -180.0 - 1e-14, np.nextafter(-180.0, 0.0), 540.0 + 1e-13):
        assert -180.0 < difference_deg(angle) <= 180.0
    assert heading_deg(np.nextafter(360.0, 0.0)) < 360.0


@given(st.floats(-1e6, 1e6))
def test_each_wrap_is_its_angle_less_whole_turns(angle):
    heading, difference = heading_deg(angle), difference_deg(angle)
    assert 0.0 <= heading < 360.0
    assert -180.0 < difference <= 180.0
    for wrapped in (heading, difference):
        turns = (angle - wrapped) / 360.0
        assert abs(turns - round(turns)) < 1e-9


def test_the_short_way_takes_exactly_half_a_turn_positive():
    assert short_way(0.0, 180.0) == 180.0
    assert short_way(180.0, 0.0) == 180.0
    assert short_way(350.0, 10.0) == 20.0
    assert short_way(10.0, 350.0) == -20.0


def test_a_python_float_gives_a_float_and_an_array_keeps_its_shape_and_precision():
    assert type(heading_deg(370.0)) is float and type(difference_deg(370)) is float
    angles = np.array([[-180.0, 540.0], [-1e-17, 725.0]], dtype=np.float32)
    assert heading_deg(angles).dtype == np.float32 and heading_deg(angles).shape == (2, 2)
    assert heading_deg(angles).tolist() == [[180.0, 180.0], [0.0, 5.0]]
    assert difference_deg(angles).dtype == np.float32
    assert difference_deg(angles).tolist() == [[180.0, 180.0], [0.0, 5.0]]
    assert heading_deg(np.float64(-90.0)) == 270.0


def test_an_azimuth_error_of_exactly_half_a_turn_is_plus_180_in_the_report_and_the_model():
    # The report's schema allows (-180, 180] for error.azimuth_deg.
    truth = {"azimuth_deg": 180.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    measured = {"azimuth_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    assert errors(measured, truth, None)["azimuth_deg"] == 180.0
    assert errors(truth, measured, None)["azimuth_deg"] == 180.0
    assert azimuth_error_deg(np.array([0.0, 180.0]), np.array([180.0, 0.0])).tolist() == [
        180.0,
        180.0,
    ]
    assert math.isclose(azimuth_error_deg(359.9, 0.1), -0.2, abs_tol=1e-12)
