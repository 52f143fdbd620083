"""The batch time model against a hand count."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.config.plan import load_plan
from bench.decision.batch_time import StepTimes, batch_seconds, block_tour
from bench.decision.blocks import balanced_blocks
from bench.orientation import Orientation

ROOT = Path(__file__).resolve().parents[2]
TIMES = StepTimes(
    ready_s=60.0,
    sample_s=50.0,
    indexing_s=6.0,
    computing_s=0.5,
    self_test_s=10.0,
    settle_s=1.0,
    in_position_dwell_s=0.5,
    slew_dps=20.0,
    motion_sample_s=20.0,
    tilt_alarm_sample_s=1.0,
    auto_measure_counts=False,
)
ALARM = Orientation(azimuth_deg=0, pitch_deg=20)


def test_four_level_headings_by_hand() -> None:
    tour = [Orientation(azimuth_deg=a) for a in (0, 90, 180, 270)]
    # power-on 60 + 106.5, self-test 10; moves 0, 90, 90, 90 deg at 20 deg/s, each + 1.5 s;
    # four measurements of 106.5; motion 2 * 20 + 6.5; to the alarm tilt: 90 deg of azimuth
    # (20 of pitch) in 4.5 s + 1.5, then 2 * 1 + 6.5.
    by_hand = 166.5 + 10 + (1.5 + 3 * 6.0) + 4 * 106.5 + 46.5 + 6.0 + 8.5
    assert batch_seconds(tour, 4, TIMES, ALARM) == pytest.approx(by_hand)
    # The power-on result counts as the first orientation's: one measurement and move less.
    auto = StepTimes(**{**TIMES.as_dict(), "auto_measure_counts": True})
    assert batch_seconds(tour, 4, auto, ALARM) == pytest.approx(by_hand - 106.5 - 1.5)
    # Two orientations: the last two moves and measurements are not made.
    assert batch_seconds(tour, 2, TIMES, ALARM) == pytest.approx(
        166.5 + 10 + 1.5 + 6.0 + 2 * 106.5 + 46.5 + (4.5 + 1.5) + 8.5
    )
    with pytest.raises(ValueError):
        batch_seconds(tour, 5, TIMES, ALARM)


def test_a_block_tour_keeps_the_blocks_in_order() -> None:
    plan = load_plan(ROOT / "fixtures" / "plans" / "acceptance.toml")
    blocks = balanced_blocks(plan.orientation_list(), 4)
    tour = block_tour(blocks)
    for i, block in enumerate(blocks):
        assert set(tour[4 * i : 4 * i + 4]) == set(block)
