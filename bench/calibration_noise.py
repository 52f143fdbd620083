"""The noise a calibration is computed with, and the stated (type B) uncertainty of mu.

Statistical part (type A): each channel's 1 Hz sample sigma is the pooled one over every
position the unit reported samples for, s_p^2 = sum((n_i - 1) s_i^2) / sum(n_i - 1), and the
sigma of a position mean of n samples is s_p / sqrt(n), n that position's own sample count
(ICD A.6: floor(sample_ms / 1000); both positions of a measurement have the same). The
former median over positions of s_i / sqrt(n_i) is low: s_i is a skewed (chi) variable whose
median lies under sigma, by 1/(3 (n - 1)) to first order (3.7 % at 10 samples, 0.7 % at 50;
tests/calibration/test_calibration_noise.py measures it), and the bound with it.

What the spread cannot see: a position's sample spread is its samples about their own mean,
so noise that changes slowly against the window (bias instability, rate random walk) hardly
shows in it, yet it moves the mean of one window against the other's, which is what the
half-differences (and so alpha and mu) see. For the good profile at 50 s the true sigma of a
position mean, as the half-differences see it, is about twice what the spread says (the
test above). That slow part is therefore carried as a stated term from the plan's
`[unit_spec]` (bias instability and rate random walk of the gyros, bias instability of the
accelerometers): the spec is what the unit type is bought to, the same for every unit, and
known before the run. Each position mean gets Var = W / 2 more, W the variance of the
difference of the two windows' means (`sensor_noise.window_difference_variance`), so that
a half-difference (x0 - x1) / 2 of two such means has exactly the variance it has. The spec
states none by default (white noise, as the calibration's own bad-index unit has); a unit
with a measured floor (`northbench characterize`) should have it stated. The half-sums'
slow part (the drift wandering from one orientation to the next) is larger than this term
and is left to the residuals' chi-square and its Birge scaling.

Type B of mu: the table's truth of each orientation is the table's read-back angle and the
case's seating in its fixture, neither of which the samples can see; both move mu one for
one. The seating is the station's stated standard uncertainty per slot
(`seating_sigma_deg`). The read-back is the table's float32 azimuth register (rounding: a
rectangular distribution one unit in the last place wide, ulp / sqrt(12)) of a table that
holds each axis within 0.001 deg of its target while IN_POSITION (ICD part B: a rectangular
distribution of half-width 0.001 deg, 0.001 / sqrt(3)). They are taken as common to every
orientation (a systematic, not averaged down) and combined in quadrature.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.calibration import ChannelSigmas
from bench.model import UnitSpec
from bench.sensor_noise import INDEXING_S, rrw_per_sqrt_s, window_difference_variance
from protocol.messages import SENSOR_CHANNELS

# ICD part B: IN_POSITION holds every axis within this of its target.
TABLE_IN_POSITION_BAND_DEG = 0.001


def stated_slow_noise(spec: UnitSpec) -> dict[str, float]:
    """The slow noise the spec states, by its plan keys (what calibration.json lists)."""
    return {
        "bias_instability_dph": spec.bias_instability_dph,
        "rrw_dphph": spec.rrw_dphph,
        "accel_bias_instability_g": spec.accel_bias_instability_g,
    }


def slow_mean_variances(spec: UnitSpec, sample_s: float) -> tuple[float, float]:
    """(gyro, accelerometer) variance each position mean carries of the slow noise the unit
    type is specified to, for windows of `sample_s` (W / 2, see the module text)."""
    start_to_start = sample_s + INDEXING_S
    gyro = window_difference_variance(
        sample_s, start_to_start, spec.bias_instability_dph, rrw_per_sqrt_s(spec.rrw_dphph)
    )
    accel = window_difference_variance(sample_s, start_to_start, spec.accel_bias_instability_g)
    return gyro / 2.0, accel / 2.0


def pooled_sample_sigmas(positions: Iterable[Mapping[str, Any]]) -> ChannelSigmas | None:
    """Per channel, the pooled sigma of one 1 Hz sample over every RAW position that carries
    its sample spread (`sample_std`, ddof 1, over `samples` samples); None when none does."""
    squares = dict.fromkeys(SENSOR_CHANNELS, 0.0)
    dof = 0
    for position in positions:
        spread, n = position.get("sample_std"), position["samples"]
        if not spread or n < 2:
            continue
        for channel in SENSOR_CHANNELS:
            squares[channel] += (n - 1) * spread[channel] ** 2
        dof += n - 1
    if dof == 0:
        return None
    return ChannelSigmas(**{c: math.sqrt(s / dof) for c, s in squares.items()})


def position_mean_sigmas(per_sample: ChannelSigmas, samples: int, spec: UnitSpec) -> ChannelSigmas:
    """Sigma of a position mean of `samples` 1 Hz samples: the white part per_sample /
    sqrt(n) and the slow noise's stated part (the spec's), in quadrature."""
    gyro, accel = slow_mean_variances(spec, float(samples))
    return ChannelSigmas(
        gx_dph=math.sqrt(per_sample.gx_dph**2 / samples + gyro),
        gy_dph=math.sqrt(per_sample.gy_dph**2 / samples + gyro),
        ax_g=math.sqrt(per_sample.ax_g**2 / samples + accel),
        ay_g=math.sqrt(per_sample.ay_g**2 / samples + accel),
    )


@dataclass(frozen=True)
class MuTypeB:
    """The stated standard uncertainties of mu (degrees) that no sample shows."""

    seating_deg: float
    read_back_band_deg: float
    read_back_resolution_deg: float

    @classmethod
    def of(cls, seating_sigma_deg: float, table_azimuths_deg: Sequence[float]) -> MuTypeB:
        """For a fixture seated to `seating_sigma_deg` and the table's read-back azimuths
        (the coarsest float32 step among them sets the resolution)."""
        largest = max((abs(a) for a in table_azimuths_deg), default=0.0)
        ulp = float(np.spacing(np.float32(largest)))
        return cls(
            seating_deg=seating_sigma_deg,
            read_back_band_deg=TABLE_IN_POSITION_BAND_DEG / math.sqrt(3.0),
            read_back_resolution_deg=ulp / math.sqrt(12.0),
        )

    @property
    def combined_deg(self) -> float:
        return math.sqrt(
            self.seating_deg**2 + self.read_back_band_deg**2 + self.read_back_resolution_deg**2
        )

    def uncertainty(self, statistical_deg: float | None) -> dict[str, Any]:
        """calibration.json's `mu_uncertainty`: the statistical sigma, the type B terms and
        the two combined in quadrature (None where mu was not estimated)."""
        combined = None
        if statistical_deg is not None:
            combined = math.hypot(statistical_deg, self.combined_deg)
        return {
            "statistical_deg": statistical_deg,
            "type_b_deg": self.combined_deg,
            "type_b_terms_deg": {
                "fixture_seating": self.seating_deg,
                "table_in_position_band": self.read_back_band_deg,
                "table_read_back_resolution": self.read_back_resolution_deg,
            },
            "combined_deg": combined,
        }
