"""Balanced blocks of the plan's orientations: one tilt, headings evenly round, so that every
first-harmonic heading term (drift, latitude) sums to zero in each block."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.config.plan import load_plan
from bench.decision.blocks import balanced_blocks
from bench.orientation import Orientation

ACCEPTANCE = Path(__file__).resolve().parents[2] / "fixtures" / "plans" / "acceptance.toml"


@pytest.mark.parametrize("size", [2, 4])
def test_the_acceptance_plan_splits_into_balanced_blocks(size: int) -> None:
    orientations = load_plan(ACCEPTANCE).orientation_list()
    blocks = balanced_blocks(orientations, size)
    assert len(blocks) == 20 // size
    assert sorted(o.index for b in blocks for o in b) == [o.index for o in orientations]
    for block in blocks:
        assert len({(o.pitch_deg, o.roll_deg) for o in block}) == 1
        psi = np.deg2rad([o.azimuth_deg for o in block])
        assert abs(np.sum(np.cos(psi))) < 1e-12 and abs(np.sum(np.sin(psi))) < 1e-12
    # Level first, as the plan lists them: the first block is 0, 90, 180, 270.
    assert [o.azimuth_deg for o in balanced_blocks(orientations, 4)[0]] == [0, 90, 180, 270]


def test_a_heading_without_its_partners_is_named() -> None:
    orientations = [Orientation(azimuth_deg=a) for a in (0, 90, 180, 260)]
    with pytest.raises(ValueError, match="heading 0 has no partner at 270"):
        balanced_blocks(orientations, 4)
