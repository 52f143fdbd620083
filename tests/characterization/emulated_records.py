"""1 Hz records made by the emulator's own sensor physics, as the emulated unit makes them."""

from __future__ import annotations

import numpy as np

from bench.emulator import physics
from bench.emulator.profile import UnitProfile
from protocol.messages import SENSOR_CHANNELS

LATITUDE = 31.2
INDEXING_S = 6.0


def emulated_records(
    profile: UnitProfile, measurements: int, sample_s: int, seed: int
) -> list[list[dict[str, float]]]:
    """Both positions of each measurement, level at heading 0, each measurement with its own
    generator (as the unit has one per result) and one slow-noise process through both
    windows; returns the records as lists of ICD sample dicts."""
    records = []
    level = (np.zeros(sample_s),) * 3
    for index in range(measurements):
        rng = np.random.default_rng([seed, index])
        slow = physics.slow_noise(profile, rng)
        params = profile.unit_params(float(sample_s))
        for position, start in ((0, 0.0), (1, sample_s + INDEXING_S)):
            instants = physics.sample_instants(start, sample_s)
            data = physics.simulate_position(
                position, level, LATITUDE, params, 25.0, rng, slow.at(instants)
            )
            records.append(
                [dict(zip(SENSOR_CHANNELS, map(float, row), strict=True)) for row in data.samples]
            )
    return records
