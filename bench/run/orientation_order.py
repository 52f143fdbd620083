"""The order of a plan's orientations that keeps table travel short.

Every axis moves at once at the same slew limit, so the time of a move is set by the axis
that has the farthest to go (azimuth the short way round). Orientations are visited nearest
first from wherever the table stands: with a plan of a few dozen orientations this greedy
tour is within a few percent of the best and costs nothing to compute.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol, TypeVar

from bench.angles import short_way


class Attitude(Protocol):
    azimuth_deg: float
    pitch_deg: float
    roll_deg: float


A = TypeVar("A", bound=Attitude)


def move_travel(here: Mapping[str, float], there: Attitude) -> float:
    """The farthest any axis turns between two attitudes, which sets the time of the move."""
    return max(
        abs(short_way(here["azimuth_deg"], there.azimuth_deg)),
        abs(there.pitch_deg - here["pitch_deg"]),
        abs(there.roll_deg - here["roll_deg"]),
    )


def travel_order(orientations: Sequence[A], start: Mapping[str, float]) -> list[A]:
    """Nearest-first tour of `orientations` from the table's attitude `start`."""
    remaining = list(orientations)
    here = dict(start)
    tour: list[A] = []
    while remaining:
        nearest = min(remaining, key=lambda o: move_travel(here, o))
        remaining.remove(nearest)
        tour.append(nearest)
        here = {
            "azimuth_deg": nearest.azimuth_deg,
            "pitch_deg": nearest.pitch_deg,
            "roll_deg": nearest.roll_deg,
        }
    return tour
