"""The unit's answers against the reference model and the table's truth.

Truth here is independent of the emulator's code: the case attitude comes from scipy's
rotations (`scipy_case_attitude`), the expected answer from `bench.model` applied to the
profile's parameters, the table's attitude from what the test commanded over Modbus.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from emulator_helpers import (
    NOISE_FREE_SENSOR,
    angle_error,
    emulator,
    is_a,
    make_profile,
    noise_free_profile,
    ready_link,
    scipy_case_attitude,
    table_client,
    wait_event,
    wait_result,
)
from scipy import stats

from bench import model
from protocol.link import Link
from protocol.messages import (
    GetCal,
    GetRaw,
    Measure,
    ResultEvent,
    ResultFlags,
    SetLatitude,
    State,
    StateChange,
)

LATITUDE = 31.2
SCALE = 3000.0


def _measure(link: Link, sample_ms: int = 1000) -> ResultEvent:
    cursor = link.event_cursor()
    ref = link.exchange(Measure(sample_ms)).seq
    return wait_result(link, cursor, ref).message


def _predicted(case: tuple[float, float, float], sample_s: float) -> model.Attitude:
    """The reference model's answer for a noise-free unit at this case attitude."""
    params = model.UnitParams(sample_s=sample_s, **NOISE_FREE_SENSOR)
    raw = model.sensor_means(*case, LATITUDE, params)
    return model.solve(raw, LATITUDE, NOISE_FREE_SENSOR["eta_deg"], NOISE_FREE_SENSOR["mu_deg"])


@pytest.mark.parametrize(
    "table_deg", [(0.0, 0.0, 0.0), (137.5, 12.0, -7.5), (301.0, -9.0, 6.0), (45.0, 0.0, 14.0)]
)
def test_noise_free_answer_equals_the_reference_model(table_deg) -> None:
    north, slots = 12.5, [0.0, 120.0]
    profiles = [noise_free_profile(serial=f"NF-{i}") for i in range(2)]
    with (
        emulator(
            *profiles,
            time_scale=SCALE,
            north_offset_deg=north,
            slot_offsets=slots,
            latitude_deg=LATITUDE,
            dial_latitude_deg=LATITUDE,
        ) as emu,
        table_client(emu) as table,
    ):
        table.move(*table_deg)
        for slot, offset in enumerate(slots):
            with ready_link(emu, slot) as link:
                event = _measure(link, 5000)
            case = scipy_case_attitude(table_deg, north, offset)
            expected = _predicted(case, 5.0)
            assert event.flags & ResultFlags.VALID
            assert abs(angle_error(event.azimuth_deg, float(expected.azimuth_deg))) < 1e-4
            assert abs(angle_error(event.azimuth_deg, case[0])) < 1e-4  # the model is exact
            assert event.pitch_deg == pytest.approx(case[1], abs=1e-4)
            assert event.roll_deg == pytest.approx(case[2], abs=1e-4)


def test_raw_means_are_the_forward_model_at_the_case_attitude() -> None:
    with (
        emulator(noise_free_profile(), time_scale=SCALE, north_offset_deg=-3.0) as emu,
        table_client(emu) as table,
    ):
        table.move(200.0, -6.0, 4.0)
        with ready_link(emu) as link:
            _measure(link, 2000)
            raw = link.request(GetRaw(0))
    case = scipy_case_attitude((200.0, -6.0, 4.0), -3.0, 0.0)
    expected = model.sensor_means(
        *case, LATITUDE, model.UnitParams(sample_s=2.0, **NOISE_FREE_SENSOR)
    )
    got = [getattr(p, f) for p in raw.positions for f in ("gx_dph", "gy_dph", "ax_g", "ay_g")]
    want = [float(v) for pair in expected.positions() for v in pair]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_motion_in_rate_mode_and_during_indexing() -> None:
    with (
        emulator(noise_free_profile(), time_scale=300.0) as emu,
        table_client(emu) as table,
        ready_link(emu) as link,
    ):
        table.spin(2.0)
        event = _measure(link)
        assert event.flags & ResultFlags.MOTION and not event.flags & ResultFlags.VALID
        assert math.isnan(event.azimuth_deg)
        table.stop()
        event = _measure(link)
        assert event.flags & ResultFlags.VALID
        # A move during INDEXING alone: the window runs from SAMPLING_A to SAMPLING_B's end.
        cursor = link.event_cursor()
        ref = link.exchange(Measure(1000)).seq
        wait_event(link, is_a(StateChange, state=State.INDEXING), cursor)
        table.go_to(1.0)  # 0.05 s at 20 deg/s, well inside the 6 s of indexing
        event = wait_result(link, cursor, ref).message
        assert event.flags & ResultFlags.MOTION and not event.flags & ResultFlags.VALID


@pytest.mark.parametrize(
    ("pitch", "roll", "valid"),
    [
        (15.0, 0.0, True),
        (0.0, -15.0, True),
        (16.0, 0.0, False),
        (0.0, 16.0, False),
        (-16.0, 3.0, False),
    ],
)
def test_tilt_limit_is_15_degrees_inclusive(pitch: float, roll: float, valid: bool) -> None:
    with emulator(noise_free_profile(), time_scale=SCALE) as emu, table_client(emu) as table:
        table.move(10.0, pitch, roll)
        with ready_link(emu) as link:
            event = _measure(link)
    assert bool(event.flags & ResultFlags.VALID) is valid
    assert bool(event.flags & ResultFlags.TILT_EXCEEDED) is not valid
    assert math.isnan(event.azimuth_deg) is not valid


def test_noise_matches_the_predicted_sigma() -> None:
    arw, sample_s, count = 0.01, 10, 20
    profile = make_profile(sensor={"arw_dpsh": arw, "drift_x_dph": 0.4})
    with (
        emulator(profile, time_scale=SCALE, latitude_deg=LATITUDE, north_offset_deg=70.0) as emu,
        ready_link(emu) as link,
    ):
        link.request(SetLatitude(LATITUDE))
        events = [_measure(link, sample_s * 1000) for _ in range(count)]
    sigma = float(model.noise_floor_deg(LATITUDE, arw, 2 * sample_s))
    errors = np.array([angle_error(e.azimuth_deg, 70.0) for e in events])
    assert all(e.flags & ResultFlags.VALID for e in events)
    # Mean within 4 standard errors; sum of squares inside the chi-square 99.9 % interval.
    assert abs(errors.mean()) < 4 * sigma / math.sqrt(count)
    chi2 = float(np.sum((errors / sigma) ** 2))
    assert stats.chi2.ppf(0.0005, count) < chi2 < stats.chi2.ppf(0.9995, count)
    assert [e.sigma_deg for e in events] == pytest.approx([sigma] * count, rel=0.02)


def _session(seed: int) -> list[tuple]:
    profile = make_profile(
        capabilities={"auto_measure": True},
        sensor={"arw_dpsh": 0.005, "drift_change_sigma_dph": 0.05, "accel_noise_g": 1e-4},
    )
    with emulator(profile, time_scale=SCALE, seed=seed) as emu, Link(emu.unit_ports[0]) as link:
        first = wait_result(link, 0).message  # the automatic one
        results = [first] + [_measure(link, 2000) for _ in range(2)]
        raw = link.request(GetRaw(0))
    return [dataclasses.astuple(r) for r in results] + [dataclasses.astuple(raw)]


def test_same_seed_same_results() -> None:
    first, again, other = _session(7), _session(7), _session(8)
    assert first == again
    assert first != other


def test_firmware_arithmetic_agrees_with_part_c_on_its_own_raw_data() -> None:
    """The bench's check: part C in float64 on the unit's RAW and calibration reproduces its
    float32 answer far inside the plan's 0.001 deg (the ICD expects about 1e-5)."""
    profile = make_profile(
        sensor={"arw_dpsh": 0.003, "accel_noise_g": 5e-5, "eta_deg": 0.1, "mu_deg": 0.3},
        calibration={"eta_deg": 0.1, "mu_deg": 0.3},
    )
    with emulator(profile, time_scale=SCALE) as emu, table_client(emu) as table:
        for table_deg in ((33.0, 8.0, -4.0), (250.0, -12.0, 10.0)):
            table.move(*table_deg)
            with ready_link(emu) as link:
                event = _measure(link, 4000)
                raw = link.request(GetRaw(event.result_id))
                cal = link.request(GetCal())
            means = model.RawMeans.from_positions(*raw.positions)
            bench = model.solve(means, event.latitude_deg, cal.eta_deg, cal.mu_deg)
            assert abs(angle_error(event.azimuth_deg, float(bench.azimuth_deg))) < 1e-4
            assert abs(event.pitch_deg - float(bench.pitch_deg)) < 1e-4
            assert abs(event.roll_deg - float(bench.roll_deg)) < 1e-4
