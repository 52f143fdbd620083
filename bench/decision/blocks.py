"""The plan's orientations in balanced blocks: same tilt, headings evenly spaced round.

An azimuth error has parts that turn with heading (the drift residuals give a cos(psi) and a
sin(psi) term, the latitude error a tan(tilt) sin(psi) one). Over k headings 360/k apart
those sums vanish, so after every complete block the mean error holds no heading term and
the sum of squares holds exactly its share of them: an early look is not biased by which
headings happened to come first.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

from bench.angles import heading_deg, short_way
from bench.run.orientation_order import Attitude

A = TypeVar("A", bound=Attitude)

# Headings closer than this are the same heading.
_SAME_HEADING_DEG = 1e-6


def balanced_blocks(orientations: Sequence[A], block_size: int) -> list[list[A]]:
    """Split `orientations` into blocks of `block_size` with one tilt and headings
    360/block_size apart; tilts in the order they first appear, headings ascending.

    Raises ValueError (naming the tilt and heading) when the list cannot be so split.
    """
    if block_size < 1:
        raise ValueError(f"block size must be at least 1, not {block_size}")
    by_tilt: dict[tuple[float, float], list[A]] = {}
    for orientation in orientations:
        by_tilt.setdefault((orientation.pitch_deg, orientation.roll_deg), []).append(orientation)
    step = 360.0 / block_size
    blocks: list[list[A]] = []
    for (pitch, roll), group in by_tilt.items():
        remaining = sorted(group, key=lambda o: heading_deg(o.azimuth_deg))
        while remaining:
            first = remaining.pop(0)
            block = [first]
            for j in range(1, block_size):
                wanted = first.azimuth_deg + j * step
                match = next(
                    (
                        o
                        for o in remaining
                        if abs(short_way(o.azimuth_deg, wanted)) < _SAME_HEADING_DEG
                    ),
                    None,
                )
                if match is None:
                    raise ValueError(
                        f"orientations at pitch {pitch:g}, roll {roll:g}: heading "
                        f"{first.azimuth_deg:g} has no partner at {heading_deg(wanted):g} deg "
                        f"for a balanced block of {block_size}"
                    )
                remaining.remove(match)
                block.append(match)
            blocks.append(block)
    return blocks
