"""A small seeded Monte Carlo of the operating characteristic against the risks the design
states (the benchmark runs the full one: benchmarks/decision_perf.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from bench.decision.error_model import independent_errors
from bench.decision.operating_characteristic import PROCEDURES, oc_point
from bench.decision.rules import AccuracyLimits, simple_consumer_risk
from bench.decision.sequential import SequentialDesign

LIMITS = AccuracyLimits(rms_deg=0.1, mean_deg=0.05, max_abs_deg=0.3, confidence=0.9)
DESIGN = SequentialDesign(full_orientations=20)
RUNS = 4_000


def within(p: dict, expected: float) -> bool:
    se = math.sqrt(expected * (1 - expected) / RUNS)
    return abs(p["value"] - expected) < 3 * se


def test_fixed_rules_accept_a_unit_at_the_limit_as_often_as_they_state() -> None:
    # RMS checks alone (mean and max limits out of the way): the guarded rule accepts a unit
    # at the limit with probability 1 - confidence, the simple one with chi2(20) at 20.
    limits = replace(LIMITS, mean_deg=10.0, max_abs_deg=10.0)
    point = oc_point(independent_errors(np.random.default_rng(51), RUNS, 20, 0.1), DESIGN, limits)
    assert within(point["fixed_guarded"]["p_accept"], 0.10)
    assert within(point["fixed_simple"]["p_accept"], simple_consumer_risk(20, 0.1, 0.1))
    assert point["fixed_guarded"]["average_orientations"]["value"] == 20


def test_sequential_guarded_meets_the_stated_risks_and_saves_orientations() -> None:
    rng = np.random.default_rng(52)
    good = oc_point(independent_errors(rng, RUNS, 20, 0.05), DESIGN, LIMITS)["sequential_guarded"]
    producer = 1 - good["p_accept"]["value"]
    assert producer <= 0.01 + 3 * math.sqrt(0.01 * 0.99 / RUNS)
    assert good["average_orientations"]["value"] < 0.7 * 20
    bad = oc_point(independent_errors(rng, RUNS, 20, 0.12), DESIGN, LIMITS)["sequential_guarded"]
    assert bad["p_accept"]["value"] <= 0.05 + 3 * math.sqrt(0.05 * 0.95 / RUNS)


def test_every_procedure_is_reported() -> None:
    errors = independent_errors(np.random.default_rng(53), 100, 20, 0.05)
    assert set(oc_point(errors, DESIGN, LIMITS)) == {p.name for p in PROCEDURES}
