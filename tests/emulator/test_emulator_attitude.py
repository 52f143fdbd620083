"""bench.attitude against an independent composition (scipy's rotations, body to NED)."""

from __future__ import annotations

import numpy as np
from emulator_helpers import angle_error, scipy_case_attitude
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bench.attitude import (
    case_attitude,
    dcm_from_euler,
    euler_from_dcm,
    frame_rotation,
    frame_rotation_z,
)

azimuths = st.floats(0.0, 359.999)
tilts = st.floats(-60.0, 60.0)
offsets = st.floats(-360.0, 360.0)


@settings(max_examples=60, deadline=None)
@given(azimuths, tilts, tilts)
def test_dcm_is_scipy_zyx_transposed(azimuth: float, pitch: float, roll: float) -> None:
    body_to_ned = Rotation.from_euler("ZYX", [azimuth, pitch, roll], degrees=True).as_matrix()
    np.testing.assert_allclose(dcm_from_euler(azimuth, pitch, roll), body_to_ned.T, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(azimuths, st.floats(-89.0, 89.0), st.floats(-179.0, 179.0))
def test_euler_round_trip(azimuth: float, pitch: float, roll: float) -> None:
    back = euler_from_dcm(dcm_from_euler(azimuth, pitch, roll))
    assert abs(angle_error(float(back[0]), azimuth)) < 1e-9
    np.testing.assert_allclose([float(back[1]), float(back[2])], [pitch, roll], atol=1e-9)


def test_specific_force_sign_of_icd_a4() -> None:
    """A.4: at rest specific force points up; nose up reads +sin(pitch) on x."""
    up_in_ned = np.array([0.0, 0.0, -1.0])
    force = dcm_from_euler(40.0, 12.0, 0.0) @ up_in_ned
    assert np.isclose(force[0], np.sin(np.radians(12.0)))


def test_frame_rotation_is_a_frame_turn() -> None:
    """A vector along x seen from a frame turned +90 deg about z lies along -y."""
    np.testing.assert_allclose(
        frame_rotation_z(90.0) @ [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], atol=1e-15
    )


@settings(max_examples=80, deadline=None)
@given(azimuths, st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), offsets, offsets)
def test_case_attitude_matches_an_independent_composition(
    azimuth: float, pitch: float, roll: float, north: float, slot: float
) -> None:
    expected = scipy_case_attitude((azimuth, pitch, roll), north, slot)
    got = [float(v) for v in case_attitude(azimuth, pitch, roll, north, slot)]
    assert 0.0 <= got[0] < 360.0
    assert abs(angle_error(got[0], expected[0])) < 1e-9
    np.testing.assert_allclose(got[1:], expected[1:], atol=1e-9)


def test_level_azimuths_add() -> None:
    az, pitch, roll = case_attitude(350.0, 0.0, 0.0, 15.0, 20.0)
    assert np.isclose(float(az), 25.0) and abs(float(pitch)) < 1e-12 and abs(float(roll)) < 1e-12


def test_slot_turn_moves_pitch_into_roll() -> None:
    """Nose up by 10 deg, a unit turned 90 deg right has its right side down: roll +10."""
    _, pitch, roll = case_attitude(0.0, 10.0, 0.0, 0.0, 90.0)
    assert abs(float(pitch)) < 1e-12 and np.isclose(float(roll), 10.0)


def test_vectorised_over_a_window() -> None:
    table_az = np.linspace(0.0, 90.0, 7)
    az, pitch, roll = case_attitude(table_az, 5.0, -3.0, 1.5, 30.0)
    for i, a in enumerate(table_az):
        one = scipy_case_attitude((float(a), 5.0, -3.0), 1.5, 30.0)
        assert abs(angle_error(float(az[i]), one[0])) < 1e-9
        np.testing.assert_allclose([pitch[i], roll[i]], one[1:], atol=1e-9)


# Outer pitch, middle roll, inner azimuth: a table whose azimuth axis rides on the tilts.
INNER_AZIMUTH = (("pitch", 1), ("roll", 1), ("azimuth", 1))
chains = st.permutations(["azimuth", "pitch", "roll"]).flatmap(
    lambda order: st.tuples(*(st.tuples(st.just(a), st.sampled_from([1, -1])) for a in order))
)


@settings(max_examples=80, deadline=None)
@given(azimuths, st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), offsets, offsets, chains)
def test_case_attitude_follows_any_gimbal_order_and_sense(
    azimuth: float, pitch: float, roll: float, north: float, slot: float, gimbals
) -> None:
    expected = scipy_case_attitude((azimuth, pitch, roll), north, slot, gimbals)
    got = [float(v) for v in case_attitude(azimuth, pitch, roll, north, slot, gimbals)]
    assert abs(angle_error(got[0], expected[0])) < 1e-9
    np.testing.assert_allclose(got[1:], expected[1:], atol=1e-9)


def test_inner_azimuth_table_by_hand() -> None:
    """Nose up 10 deg on the outer axis, then a quarter turn on the tilted inner azimuth axis:
    the case's x is the tilted platform's y (east, level) and its y the platform's -x (south,
    10 deg down): azimuth 90, pitch 0, roll +10, where ICD part B's order reads (90, 10, 0)."""
    az, pitch, roll = case_attitude(90.0, 10.0, 0.0, 0.0, 0.0, INNER_AZIMUTH)
    assert np.isclose(float(az), 90.0) and abs(float(pitch)) < 1e-12
    assert np.isclose(float(roll), 10.0)
    # Explicit matrices, NED to case: R3(90) R1(0) R2(10).
    east, south_down = [0.0, 1.0, 0.0], [-np.cos(np.radians(10)), 0.0, np.sin(np.radians(10))]
    explicit = frame_rotation(2, 90.0) @ frame_rotation(0, 0.0) @ frame_rotation(1, 10.0)
    np.testing.assert_allclose(explicit[:2], [east, south_down], atol=1e-15)


def test_negative_sense_turns_the_axis_the_other_way() -> None:
    plus = case_attitude(20.0, 7.0, -4.0, 3.0, 0.0, (("azimuth", -1), ("pitch", 1), ("roll", -1)))
    minus = case_attitude(-20.0, 7.0, 4.0, 3.0, 0.0)
    np.testing.assert_allclose([float(v) for v in plus], [float(v) for v in minus], atol=1e-12)


def test_frame_rotation_about_each_axis_is_a_frame_turn() -> None:
    """A frame turned +90 deg about x sees the old y along its -z; cyclically for y and z."""
    x, y, z = np.eye(3)
    np.testing.assert_allclose(frame_rotation(0, 90.0) @ y, -z, atol=1e-15)
    np.testing.assert_allclose(frame_rotation(1, 90.0) @ z, -x, atol=1e-15)
    np.testing.assert_allclose(frame_rotation(2, 90.0) @ x, -y, atol=1e-15)
