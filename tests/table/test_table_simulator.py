"""TableSimulator against the statements of ICD part B, on a hand-driven clock.

Expected times and angles are derived here from the ICD's numbers (slew 20 deg/s, 0.5 s
settle, 0.001 deg window, travel -30..30), not taken from the simulator.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.config.table_map import Command, Fault, Mode, StatusBit
from bench.emulator.clock import InstrumentClock
from bench.emulator.table import TableSimulator

SLEW = 20.0  # ICD part B's default slew_dps
SETTLE = 0.5


@pytest.fixture
def sim(manual_clock: InstrumentClock) -> TableSimulator:
    return TableSimulator(manual_clock)


def go(sim: TableSimulator, azimuth: float, pitch: float = 0.0, roll: float = 0.0) -> None:
    for axis, angle in (("azimuth", azimuth), ("pitch", pitch), ("roll", roll)):
        sim.set_target(axis, angle)
    sim.set_mode(Mode.POSITION)
    sim.execute(Command.GO)


def circular_distance(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def test_power_up_is_homed_at_zero_and_still(sim, wall):
    state = sim.state()
    assert state.status == {StatusBit.HOMED}
    assert tuple(state.attitude) == (0.0, 0.0, 0.0)
    assert state.fault is Fault.NONE and state.move_count == 0


def test_azimuth_moves_at_slew_and_settles_half_a_second(sim, wall):
    go(sim, 90.0)  # 90 deg at 20 deg/s: 4.5 s, then in position 0.5 s later
    wall.t = 2.25
    state = sim.state()
    assert state.attitude.azimuth_deg == pytest.approx(45.0, abs=1e-9)
    assert state.azimuth_rate_dps == SLEW
    assert StatusBit.MOVING in state.status and StatusBit.IN_POSITION not in state.status
    wall.t = 4.5
    assert sim.state().attitude.azimuth_deg == pytest.approx(90.0, abs=1e-9)
    assert StatusBit.MOVING not in sim.state().status
    wall.t = 4.5 + 0.49  # within the window, but not yet for 0.5 s
    assert StatusBit.IN_POSITION not in sim.state().status
    assert sim.state().move_count == 0
    wall.t = 4.5 + SETTLE
    state = sim.state()
    assert StatusBit.IN_POSITION in state.status and state.move_count == 1


def test_each_axis_moves_at_its_own_speed_never_above_slew(sim, wall):
    go(sim, 30.0, pitch=10.0, roll=-20.0)  # arrivals 1.5 s, 0.5 s, 1.0 s
    at = sim.attitude_at
    assert tuple(at(0.75)) == pytest.approx((15.0, 10.0, -15.0), abs=1e-9)
    assert tuple(at(1.5)) == pytest.approx((30.0, 10.0, -20.0), abs=1e-9)
    step = 0.01  # finite differences: no axis ever faster than slew
    for i in range(200):
        a, b = at(i * step), at((i + 1) * step)
        for before, after in zip(a, b, strict=True):
            assert abs(after - before) / step <= SLEW * (1 + 1e-9)
    wall.t = 1.5 + SETTLE
    assert StatusBit.IN_POSITION in sim.state().status


def test_azimuth_goes_the_short_way_round(sim, wall):
    go(sim, 350.0)  # 10 deg back through north, not 350 forward
    assert sim.attitude_at(0.25).azimuth_deg == pytest.approx(355.0, abs=1e-9)
    wall.t = 0.5 + SETTLE
    go(sim, 10.0)  # 20 deg forward through 0
    start = wall.t
    assert sim.attitude_at(start + 0.5).azimuth_deg == pytest.approx(0.0, abs=1e-9)
    for i in range(101):
        azimuth = sim.attitude_at(start + i * 0.01).azimuth_deg
        assert 0.0 <= azimuth < 360.0
        assert circular_distance(azimuth, 0.0) <= 10.0 + 1e-9
    wall.t = start + 1.0 + SETTLE
    assert sim.state().attitude.azimuth_deg == pytest.approx(10.0, abs=1e-9)
    assert sim.state().move_count == 2


def test_exactly_half_a_turn_goes_the_positive_way(sim, wall):
    # Both ways are 180 deg (ICD part B leaves the choice); the bench's convention for a
    # difference, (-180, 180], makes it +180: through 90, not through 270.
    go(sim, 180.0)  # 180 deg at 20 deg/s: 9 s
    assert sim.attitude_at(4.5).azimuth_deg == pytest.approx(90.0, abs=1e-9)
    wall.t = 9.0 + SETTLE
    go(sim, 0.0)  # and back the same positive way, through 270
    assert sim.attitude_at(wall.t + 4.5).azimuth_deg == pytest.approx(270.0, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    start=st.tuples(st.floats(0, 359.9), st.floats(-30, 30), st.floats(-30, 30)),
    end=st.tuples(st.floats(0, 359.9), st.floats(-30, 30), st.floats(-30, 30)),
)
def test_move_duration_is_the_longest_travel_over_slew(start, end):
    wall = [0.0]
    sim = TableSimulator(InstrumentClock(1.0, wall=lambda: wall[0]))
    go(sim, *start)
    wall[0] = 100.0  # long after any move of at most 180 deg
    go(sim, *end)
    travel = max(
        circular_distance(start[0], end[0]), abs(end[1] - start[1]), abs(end[2] - start[2])
    )
    arrival = 100.0 + travel / SLEW
    reached = sim.attitude_at(arrival)
    assert circular_distance(reached.azimuth_deg, end[0]) < 1e-9
    assert reached.pitch_deg == pytest.approx(end[1], abs=1e-9)
    assert reached.roll_deg == pytest.approx(end[2], abs=1e-9)
    if travel > 0.01:
        assert sim.moving_during(arrival - 0.001, arrival - 0.001)
    assert not sim.moving_during(arrival + 1e-9, arrival + 10.0)  # 1e-9: float rounding
    wall[0] = arrival + SETTLE
    assert sim.state().move_count == 2


def test_go_to_the_position_held_completes_after_settle(sim, wall):
    go(sim, 0.0)
    wall.t = 0.4
    state = sim.state()
    assert StatusBit.MOVING not in state.status and StatusBit.IN_POSITION not in state.status
    wall.t = 0.5
    state = sim.state()
    assert StatusBit.IN_POSITION in state.status and state.move_count == 1
    assert not sim.moving_during(0.0, 0.5)


def test_a_move_replaced_before_settling_is_not_counted(sim, wall):
    go(sim, 10.0)
    wall.t = 0.7  # arrived at 0.5 s, settle not over
    go(sim, 20.0)
    wall.t = 0.7 + 0.5 + SETTLE
    assert sim.state().move_count == 1


def test_stop_holds_where_the_table_is(sim, wall):
    go(sim, 90.0)
    wall.t = 1.0
    sim.execute(Command.STOP)
    wall.t = 10.0
    state = sim.state()
    assert state.attitude.azimuth_deg == pytest.approx(20.0, abs=1e-9)
    assert StatusBit.MOVING not in state.status and StatusBit.IN_POSITION not in state.status
    assert state.move_count == 0
    assert sim.moving_during(0.5, 0.9) and not sim.moving_during(1.0, 10.0)


def test_rate_mode_spins_azimuth_until_stop(sim, wall):
    sim.set_rate(10.0)
    sim.set_mode(Mode.RATE)
    sim.execute(Command.GO)
    wall.t = 5.0
    state = sim.state()
    assert state.attitude.azimuth_deg == pytest.approx(50.0, abs=1e-9)
    assert state.azimuth_rate_dps == 10.0 and StatusBit.MOVING in state.status
    assert sim.attitude_at(40.0).azimuth_deg == pytest.approx(40.0, abs=1e-9)  # wrapped
    wall.t = 40.0
    sim.execute(Command.STOP)
    wall.t = 50.0
    state = sim.state()
    assert state.attitude.azimuth_deg == pytest.approx(40.0, abs=1e-9)
    assert state.azimuth_rate_dps == 0.0 and StatusBit.MOVING not in state.status


@pytest.mark.parametrize(
    ("mode", "target", "rate"),
    [
        (Mode.POSITION, (10.0, 31.0, 0.0), 0.0),
        (Mode.POSITION, (10.0, 0.0, -30.5), 0.0),
        (Mode.POSITION, (360.5, 0.0, 0.0), 0.0),
        (Mode.POSITION, (math.nan, 0.0, 0.0), 0.0),
        (Mode.RATE, (0.0, 0.0, 0.0), 100.5),
        (Mode.RATE, (0.0, 0.0, 0.0), -101.0),
    ],
)
def test_outside_travel_faults_at_go_and_nothing_moves(sim, wall, mode, target, rate):
    for axis, angle in zip(("azimuth", "pitch", "roll"), target, strict=True):
        sim.set_target(axis, angle)
    sim.set_rate(rate)
    sim.set_mode(mode)
    sim.execute(Command.GO)
    wall.t = 5.0
    state = sim.state()
    assert state.fault is Fault.TRAVEL_LIMIT and StatusBit.FAULT in state.status
    assert tuple(state.attitude) == (0.0, 0.0, 0.0)
    assert not sim.moving_during(0.0, 5.0)


def test_fault_blocks_go_and_home_until_clear_fault(sim, wall):
    go(sim, 10.0, pitch=45.0)
    go(sim, 10.0)  # a valid target now, but the fault is latched
    sim.execute(Command.HOME)
    wall.t = 5.0
    assert sim.state().fault is Fault.TRAVEL_LIMIT
    assert not sim.moving_during(0.0, 5.0)
    sim.execute(Command.CLEAR_FAULT)
    assert StatusBit.FAULT not in sim.state().status
    go(sim, 10.0)
    wall.t = 5.0 + 0.5 + SETTLE
    state = sim.state()
    assert state.attitude.azimuth_deg == pytest.approx(10.0) and state.move_count == 1


def test_emergency_stop_halts_and_latches(sim, wall):
    go(sim, 90.0)
    wall.t = 2.0
    sim.inject_estop()
    wall.t = 3.0
    state = sim.state()
    assert {StatusBit.ESTOP, StatusBit.FAULT} <= state.status
    assert state.fault is Fault.EMERGENCY_STOP
    assert state.attitude.azimuth_deg == pytest.approx(40.0, abs=1e-9)
    assert not sim.moving_during(2.0, 3.0)
    go(sim, 0.0)
    assert not sim.moving_during(3.0, 4.0)
    sim.execute(Command.CLEAR_FAULT)
    assert not {StatusBit.ESTOP, StatusBit.FAULT} & sim.state().status


def test_home_returns_to_zero_and_counts_as_a_move(sim, wall):
    go(sim, 90.0, pitch=10.0, roll=-5.0)
    wall.t = 10.0
    sim.execute(Command.HOME)  # 90 deg the short way back: 4.5 s
    wall.t = 10.0 + 4.5 + SETTLE
    state = sim.state()
    assert tuple(state.attitude) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert state.move_count == 2 and StatusBit.HOMED in state.status


def test_moving_during_is_exact_at_the_segment_edges(sim, wall):
    wall.t = 1.0
    go(sim, 20.0)  # moving over [1, 2)
    assert not sim.moving_during(0.0, 0.999)
    assert sim.moving_during(0.0, 1.0)
    assert sim.moving_during(1.5, 1.5)
    assert sim.moving_during(1.999, 5.0)
    assert not sim.moving_during(2.0, 5.0)
    with pytest.raises(ValueError):
        sim.moving_during(2.0, 1.0)


def test_history_is_bounded_and_says_so(wall, manual_clock):
    sim = TableSimulator(manual_clock, history=3)
    for i in range(5):
        wall.t = float(10 * i)
        go(sim, float(i))
    assert sim.attitude_at(41.0).azimuth_deg == pytest.approx(4.0)
    with pytest.raises(LookupError):
        sim.attitude_at(5.0)


def test_level_only_table_has_no_tilt(manual_clock, wall):
    sim = TableSimulator(manual_clock, limits={"azimuth": (0.0, 360.0)}, axes=("azimuth",))
    sim.set_target("azimuth", 45.0)
    sim.set_mode(Mode.POSITION)
    sim.execute(Command.GO)
    wall.t = 45.0 / SLEW + SETTLE
    state = sim.state()
    assert tuple(state.attitude) == pytest.approx((45.0, 0.0, 0.0))
    assert state.move_count == 1


def test_power_listeners_hear_changes_only(manual_clock):
    sim = TableSimulator(manual_clock, power_coils=3)
    heard = []
    sim.add_power_listener(lambda coil, on: heard.append((coil, on)))
    assert [sim.power(i) for i in range(3)] == [False, False, False]
    sim.set_power(1, True)
    sim.set_power(1, True)
    sim.set_power(2, False)
    sim.set_power(1, False)
    assert heard == [(1, True), (1, False)]


def test_slew_must_be_positive(sim):
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            sim.set_slew(bad)
    sim.set_slew(40.0)
    go(sim, 40.0)
    assert sim.attitude_at(0.5).azimuth_deg == pytest.approx(20.0)
