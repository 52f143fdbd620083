"""A bad serial line's faults on a chunk of bytes: lost bytes and flipped bits.

One model for the emulated unit's own line faults and for the man-in-the-middle's. The draws
are part of a seeded run's output: one uniform per byte to drop, then one per bit (a
(bytes, 8) array, most significant bit first) to flip, and none at all for a rate of 0 or
an empty chunk.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Octets = npt.NDArray[np.uint8]
Flips = npt.NDArray[np.bool_]


def drop_bytes(octets: Octets, rate: float, rng: np.random.Generator) -> Octets:
    """The bytes that survive, each lost with probability `rate`."""
    if not rate or not len(octets):
        return octets
    return octets[rng.random(len(octets)) >= rate]


def flip_bits(octets: Octets, rate: float, rng: np.random.Generator) -> tuple[Octets, Flips]:
    """The bytes with each bit flipped with probability `rate`, and which bits were flipped
    (one row of 8 per byte, most significant bit first)."""
    if not rate or not len(octets):
        return octets, np.zeros((len(octets), 8), dtype=bool)
    flips = rng.random((len(octets), 8)) < rate
    return octets ^ np.packbits(flips, axis=1).ravel(), flips
