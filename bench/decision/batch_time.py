"""Instrument time of one batch on one table, from the plan, the unit's timing and the
table's slew: what a sequential decision saves against the fixed plan.

Every unit on the table is measured at the same time, so a batch takes as many orientations
as its slowest unit needs (the table goes on while any unit is undecided). The model counts
what the instrument and the table must spend whatever the bench does, as
`benchmarks/run_efficiency_perf.py` does for a run: power-on to first north, each
measurement's sampling of both positions, indexing and computing (ICD A.5), each move at the
slew rate plus the table's in-position dwell and the plan's settle time, the commanded
self-test, the motion and the tilt-alarm measurements. The bench's own overhead (about 2 %,
see reports/perf/run_efficiency.json) and the operator's loading time are not in it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

from bench.run.orientation_order import Attitude, move_travel, travel_order

LEVEL_ZERO = {"azimuth_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}


@dataclass(frozen=True)
class StepTimes:
    """Seconds of instrument time; every field is an assumption the report states."""

    ready_s: float  # power-on to READY (A.5)
    sample_s: float  # per position, the plan's
    indexing_s: float
    computing_s: float
    self_test_s: float  # the commanded self-test
    settle_s: float  # the plan's, after every move
    in_position_dwell_s: float  # the table's, before IN_POSITION
    slew_dps: float
    motion_sample_s: float
    tilt_alarm_sample_s: float
    auto_measure_counts: bool  # the power-on result is the first orientation's

    def measurement_s(self, sample_s: float) -> float:
        """Sampling A, indexing, sampling B, computing (A.5)."""
        return 2.0 * sample_s + self.indexing_s + self.computing_s

    def move_s(self, here: Mapping[str, float], there: Attitude) -> float:
        return move_travel(here, there) / self.slew_dps + self.in_position_dwell_s + self.settle_s

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def _attitude(orientation: Attitude) -> dict[str, float]:
    return {
        "azimuth_deg": orientation.azimuth_deg,
        "pitch_deg": orientation.pitch_deg,
        "roll_deg": orientation.roll_deg,
    }


def block_tour(
    blocks: Sequence[Sequence[Attitude]], start: Mapping[str, float] = LEVEL_ZERO
) -> list[Attitude]:
    """The blocks in order, each visited nearest first from where the table stands."""
    tour: list[Attitude] = []
    here = dict(start)
    for block in blocks:
        ordered = travel_order(block, here)
        tour += ordered
        here = _attitude(ordered[-1])
    return tour


def batch_seconds(
    tour: Sequence[Attitude],
    orientations: int,
    times: StepTimes,
    tilt_alarm: Attitude,
    start: Mapping[str, float] = LEVEL_ZERO,
) -> float:
    """One batch measuring the first `orientations` of `tour`, then motion and tilt alarm."""
    if not 1 <= orientations <= len(tour):
        raise ValueError(f"a batch measures 1..{len(tour)} orientations, not {orientations}")
    here = dict(start)
    total = times.ready_s + times.measurement_s(times.sample_s) + times.self_test_s
    measured = tour[:orientations]
    if times.auto_measure_counts:
        # The table stands at the first orientation before power-on: its move is not
        # instrument time, and the automatic result is that orientation's measurement.
        here, measured = _attitude(measured[0]), measured[1:]
    for orientation in measured:
        total += times.move_s(here, orientation) + times.measurement_s(times.sample_s)
        here = _attitude(orientation)
    total += times.measurement_s(times.motion_sample_s)  # turning where it stands
    total += times.move_s(here, tilt_alarm) + times.measurement_s(times.tilt_alarm_sample_s)
    return total
