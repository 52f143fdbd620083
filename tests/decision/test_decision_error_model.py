"""The Monte Carlo's error model against the emulator's stated physics: the good profile's
level 1-sigma, the drift term's sin(heading) shape, and the true RMS it is scaled to."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.config.plan import load_plan
from bench.decision.error_model import HeadingDependentModel, UnitSpread, independent_errors
from bench.emulator.profile import load_profile

ROOT = Path(__file__).resolve().parents[2]
PLAN = load_plan(ROOT / "fixtures" / "plans" / "acceptance.toml")
GOOD = load_profile(ROOT / "fixtures" / "units" / "good.toml")
SPREAD = UnitSpread.from_plan_and_profile(PLAN.unit_spec, GOOD.sensor)
HEADINGS = np.arange(0.0, 360.0, 45.0)
LATITUDE = 31.2


def level_model(spread: UnitSpread) -> HeadingDependentModel:
    zeros = np.zeros_like(HEADINGS)
    return HeadingDependentModel.build(HEADINGS, zeros, zeros, LATITUDE, spread, 50.0)


def test_noise_at_level_is_the_good_profiles_stated_sigma() -> None:
    # good.toml: "azimuth 1-sigma about 0.040 deg at level: 0.019 from the gyro's angle
    # random walk, 0.035 from its bias instability (the flicker's change between the two
    # positions)".
    sigma = level_model(SPREAD).noise_sigma_deg
    assert np.allclose(sigma, 0.040, rtol=0.03)
    assert np.allclose(sigma, math.hypot(0.019, 0.035), rtol=0.03)


def test_a_drift_residual_gives_an_error_that_turns_with_heading() -> None:
    # Only eps_x: at level the error is -sin(psi) eps_x / (We cos(phi)) (eq. (11)).
    only_x = UnitSpread(0.005, 0, 0, 0, 0, 0, 0, 0)
    errors = level_model(only_x).draw(np.random.default_rng(41), 50, 0.05)
    shape = -np.sin(np.deg2rad(HEADINGS))
    amplitude = errors[:, 2:3] / shape[2]  # at 90 deg
    assert np.allclose(errors, amplitude * shape, atol=1e-12)
    # Scaled to the true RMS: the RMS over the headings is the one asked for.
    assert np.allclose(np.sqrt(np.mean(errors**2, axis=1)), 0.05)


def test_units_are_scaled_to_the_true_rms_over_the_orientations() -> None:
    model = level_model(SPREAD)
    runs = 20_000
    mean_square = np.mean(model.draw(np.random.default_rng(42), runs, 0.05) ** 2, axis=1)
    se = mean_square.std(ddof=1) / math.sqrt(runs)
    assert abs(mean_square.mean() - 0.05**2) < 3 * se
    assert 0.1 < model.systematic_share() < 0.6  # both parts matter in the shipped setting


def test_independent_errors_have_the_rms_asked_for() -> None:
    errors = independent_errors(np.random.default_rng(43), 20_000, 20, 0.1)
    mean_square = np.mean(errors**2, axis=1)
    assert abs(mean_square.mean() - 0.01) < 3 * mean_square.std(ddof=1) / math.sqrt(20_000)


def test_a_model_with_nothing_in_it_is_refused() -> None:
    nothing = replace(SPREAD, **{f: 0.0 for f in SPREAD.__dataclass_fields__})
    with pytest.raises(ValueError, match="neither"):
        level_model(nothing).draw(np.random.default_rng(44), 2, 0.05)
