"""The acceptance decision's operating characteristic and what it does to batch time.

A seeded Monte Carlo of simulated units, drawn with the independent model and with the
emulator's heading-dependent error model (bench.decision.error_model) over the acceptance
plan's orientations in balanced blocks, judged by the guarded and the simple rule, each as
the truncated sequential test and as the fixed plan (bench.decision.operating_characteristic).
For every true RMS from 0.3 to 1.5 times the limit: the probability of acceptance and the
average number of orientations, each with its Monte Carlo standard error. Then batches of
four units at 0.5 times the limit: instrument minutes and units per hour on one table,
against today's fixed plan, from the time model of bench.decision.batch_time.

Writes reports/perf/decision.json. Run: python benchmarks/decision_perf.py
"""

from __future__ import annotations

import json
import math
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.config.plan import load_plan  # noqa: E402
from bench.config.table_map import load_table_map  # noqa: E402
from bench.decision.batch_time import StepTimes, batch_seconds, block_tour  # noqa: E402
from bench.decision.blocks import balanced_blocks  # noqa: E402
from bench.decision.error_model import (  # noqa: E402
    HeadingDependentModel,
    UnitSpread,
    independent_errors,
)
from bench.decision.operating_characteristic import (  # noqa: E402
    PROCEDURES,
    average,
    oc_point,
    proportion,
    run_procedure,
)
from bench.decision.rules import AccuracyLimits  # noqa: E402
from bench.decision.sequential import SequentialDesign, wald_boundaries  # noqa: E402
from bench.emulator.profile import load_profile  # noqa: E402
from bench.emulator.runner import DEFAULT_PROFILE, DEFAULT_TABLE_MAP  # noqa: E402
from bench.emulator.table import SETTLE_S  # noqa: E402
from bench.run.orientation_order import travel_order  # noqa: E402
from bench.run.steps.tilt_alarm import TILT_ALARM_SAMPLE_S  # noqa: E402

PLAN = ROOT / "fixtures" / "plans" / "acceptance.toml"
STATION = ROOT / "fixtures" / "stations" / "emulator.toml"
OUTPUT = ROOT / "reports" / "perf" / "decision.json"
RUNS = 20_000
SEED = 20261217
RATIOS = [round(0.3 + 0.1 * i, 1) for i in range(13)]
BIAS_RATIOS = [0.0, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4]
OTHER_RMS_RATIO = 0.35  # a good unit's scatter beside a bias: the good profile's 0.035 deg
UNITS_PER_BATCH = 4
# ICD A.3's shortest MEASURE: what the motion and tilt-alarm checks need to show their flag.
SHORTEST_SAMPLE_S = 1.0
# The motion check's sample in the plan before issue 13 (the shipped plan now samples 1 s):
# "today's steps" are the fixed plan's as it was.
TODAY_MOTION_SAMPLE_S = 20.0


# A design for the slowest of four units (docs/decision.md, "A design for four units"): the
# same good/bad RMS, alpha, beta and blocks of 4; the pass boundary at the looks after 4, 8,
# 12 and 16 orientations as the RMS over the limit (none at 4, tight at 8 where four units
# seldom pass together, loose at 12 and 16 where they can), the RMS bound at 97 % at every
# look so that the truncation gives back the consumer's risk the later looks spend, and the
# mean's bound at today's 95 %. Found by a search on other seeds, measured here; the shipped
# acceptance plan's [decision] declares it, and it is read from there.
_SHIPPED = load_plan(PLAN).decision
FOUR_UNIT_DESIGN = {
    "confidence": _SHIPPED.confidence,
    "mean_confidence": _SHIPPED.mean_confidence,
    "pass_rms_ratios": tuple(_SHIPPED.pass_rms_ratios or ()),
}
# The levers one at a time beside it, for the frontier.
LEVERS = {
    "today: Wald lines, bounds at 95 %": {},
    "Wald lines, RMS bound at 97 %": {"confidence": 0.97, "mean_confidence": 0.95},
    "pass lines for four, bounds at 95 %": {"pass_rms_ratios": (0.0, 0.42, 0.57, 0.645)},
    "pass lines for four, RMS bound at 97 % (adopted)": FOUR_UNIT_DESIGN,
    "same, mean bound at 92.5 %": {**FOUR_UNIT_DESIGN, "mean_confidence": 0.925},
}


def plan_setting(block_size: int = 4) -> tuple:
    plan = load_plan(PLAN)
    station = tomllib.loads(STATION.read_text())
    profile = load_profile(DEFAULT_PROFILE)
    design = SequentialDesign(
        full_orientations=len(plan.orientation_list()),
        block_size=block_size,
        min_orientations=block_size,
    )
    blocks = balanced_blocks(plan.orientation_list(), design.block_size)
    order = [o for block in blocks for o in block]
    # The case heading is the table's plus the surveyed offset of the table's zero.
    offset = station["table"]["north_offset_deg"]
    error_model = HeadingDependentModel.build(
        np.array([o.azimuth_deg + offset for o in order]),
        np.array([o.pitch_deg for o in order]),
        np.array([o.roll_deg for o in order]),
        station["latitude_deg"],
        UnitSpread.from_plan_and_profile(plan.unit_spec, profile.sensor),
        plan.sample_s,
    )
    limits = AccuracyLimits.from_plan(plan.limits)
    return plan, station, profile, design, blocks, error_model, limits


def operating_characteristic(design, error_model, limits, rng) -> dict:
    curves: dict[str, list] = {"independent": [], "heading_dependent": []}
    for ratio in RATIOS:
        rms = ratio * limits.rms_deg
        draws = {
            "independent": independent_errors(rng, RUNS, design.full_orientations, rms),
            "heading_dependent": error_model.draw(rng, RUNS, rms),
        }
        for name, errors in draws.items():
            curves[name].append({"rms_ratio": ratio, **oc_point(errors, design, limits)})
    return curves


def at(curve: list, ratio: float) -> dict:
    return next(point for point in curve if math.isclose(point["rms_ratio"], ratio))


def goals(curve: list, design: SequentialDesign) -> dict:
    """Issue 13's goals for each procedure on this curve."""
    result = {}
    for procedure in PROCEDURES:
        good, bad = at(curve, 0.5)[procedure.name], at(curve, 1.2)[procedure.name]
        producer = 1.0 - good["p_accept"]["value"]
        share = good["average_orientations"]["value"] / design.full_orientations
        result[procedure.name] = {
            "producer_risk_at_0.5": {"value": producer, "se": good["p_accept"]["se"]},
            "producer_risk_goal": 0.01,
            "orientation_share_at_0.5": share,
            "orientation_share_goal": 0.60,
            "p_accept_at_1.2": bad["p_accept"],
            "p_accept_at_1.2_goal": 0.05,
            "met": producer <= 0.01 and share <= 0.60 and bad["p_accept"]["value"] <= 0.05,
        }
    return result


def step_times(plan, profile, auto_counts: bool, motion_sample_s: float) -> StepTimes:
    timing = profile.timing
    return StepTimes(
        ready_s=timing.ready_s,
        sample_s=plan.sample_s,
        indexing_s=timing.indexing_s,
        computing_s=timing.computing_s,
        self_test_s=timing.self_test_s,
        settle_s=plan.settle_s,
        in_position_dwell_s=SETTLE_S,
        slew_dps=load_table_map(DEFAULT_TABLE_MAP).slew_default_dps,
        motion_sample_s=motion_sample_s,
        tilt_alarm_sample_s=TILT_ALARM_SAMPLE_S,
        auto_measure_counts=auto_counts,
    )


def batch_figures(seconds: np.ndarray) -> dict:
    minutes = average(seconds / 60.0)
    per_hour = UNITS_PER_BATCH * 60.0 / minutes["value"]
    return {
        "batch_minutes": minutes,
        # Units per hour is a ratio of the mean: its se by the delta method.
        "units_per_hour": {"value": per_hour, "se": per_hour * minutes["se"] / minutes["value"]},
    }


def emulated_least_allowed_minutes(today: StepTimes) -> dict | None:
    """The same figure measured from an emulated run's report by run_efficiency_perf.py
    (which leaves out the commanded self-test), beside the model, when that report exists."""
    measured = ROOT / "reports" / "perf" / "run_efficiency.json"
    if not measured.exists():
        return None
    result = json.loads(measured.read_text())["results"][0]
    least_s = result["runs"][0]["least_allowed_wall_s"] * result["time_scale"]
    return {
        "source": "reports/perf/run_efficiency.json, least_allowed_wall_s x time_scale",
        "plan": result["plan"],
        "minutes_with_self_test": (least_s + today.self_test_s) / 60.0,
    }


def exact_batch_figures(seconds: float) -> dict:
    """The fixed plan's batch is the same every time: no Monte Carlo error."""
    minutes = seconds / 60.0
    return {
        "batch_minutes": {"value": minutes, "se": 0.0},
        "units_per_hour": {"value": UNITS_PER_BATCH * 60.0 / minutes, "se": 0.0},
    }


def batches(plan, profile, design, blocks, error_model, limits, rng) -> dict:
    """Four units at 0.5 x limit per batch, measured until the last of them is decided."""
    alarm = plan.tilt_alarm
    fixed_tour = travel_order(
        plan.orientation_list(), {"azimuth_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    )
    tour = block_tour(blocks)
    today = step_times(plan, profile, auto_counts=False, motion_sample_s=TODAY_MOTION_SAMPLE_S)
    shortest = step_times(plan, profile, auto_counts=True, motion_sample_s=SHORTEST_SAMPLE_S)
    errors = error_model.draw(rng, RUNS * UNITS_PER_BATCH, 0.5 * limits.rms_deg)
    result = {
        "units_per_batch": UNITS_PER_BATCH,
        "true_rms_ratio": 0.5,
        "error_model": "heading_dependent",
        "batches": RUNS,
        "time_model": "bench.decision.batch_time: power-on to READY, each measurement's "
        "2 x sample + indexing + computing, each move at the slew plus the in-position dwell "
        "and the plan's settle, the commanded self-test, motion and tilt alarm; a batch "
        "measures as many orientations as its slowest unit needs",
        "not_counted": "the bench's own overhead (about 2 %, run_efficiency.json) and the "
        "time to load and unload units",
        "shortest_steps": "the power-on result is the first orientation's measurement (the "
        "table stands there before power-on) and the motion check samples 1 s (ICD A.3's "
        "shortest MEASURE), as issue 13 asks; today_steps: as the sequencer does now",
        "fixed_plan_today": {
            "orientations": design.full_orientations,
            "assumptions": today.as_dict(),
            **exact_batch_figures(batch_seconds(fixed_tour, len(fixed_tour), today, alarm)),
            "emulated_run": emulated_least_allowed_minutes(today),
        },
    }
    for rule in ("guarded", "simple"):
        procedure = next(p for p in PROCEDURES if p.kind == "sequential" and p.rule == rule)
        _, used = run_procedure(errors, procedure, design, limits)
        batch_n = used.reshape(RUNS, UNITS_PER_BATCH).max(axis=1)
        for label, times in (("today_steps", today), ("shortest_steps", shortest)):
            table = {n: batch_seconds(tour, int(n), times, alarm) for n in design.looks()}
            seconds = np.vectorize(table.__getitem__)(batch_n).astype(float)
            result[f"sequential_{rule}_{label}"] = {
                "block_size": design.block_size,
                "batch_orientations": average(batch_n),
                "assumptions": times.as_dict(),
                "batch_minutes_by_orientations": {n: s / 60.0 for n, s in table.items()},
                **batch_figures(seconds),
            }
    result["units_per_hour_goal"] = 8.0
    return result


def wald_summary(design: SequentialDesign, limits: AccuracyLimits) -> dict:
    """The boundaries and Wald's average sample numbers of the untruncated, continuous test."""
    bounds = wald_boundaries(design, limits.rms_deg)

    def asn(ratio: float, p_accept_h0: float) -> float:
        sigma = ratio * limits.rms_deg
        drift = sigma**2 * bounds.k / 2.0 - bounds.log_ratio
        return (p_accept_h0 * bounds.log_b + (1 - p_accept_h0) * bounds.log_a) / drift

    return {
        "log_a": bounds.log_a,
        "log_b": bounds.log_b,
        "slope_deg2_per_orientation": bounds.slope,
        "pass_intercept_deg2": bounds.pass_intercept,
        "fail_intercept_deg2": bounds.fail_intercept,
        "boundaries_at_looks": [
            {
                "orientations": n,
                "pass_below_deg2": bounds.pass_below(n),
                "fail_above_deg2": bounds.fail_above(n),
            }
            for n in design.looks()
        ],
        "wald_asn_untruncated_at_good": asn(design.good_rms_ratio, 1.0 - design.alpha),
        "wald_asn_untruncated_at_bad": asn(design.bad_rms_ratio, design.beta),
    }


def confidence_sensitivity(design, error_model, limits, rng) -> dict:
    """The shipped design with its looks' bounds at the plan's confidence (90 %) instead of
    1 - beta (95 %): RMS points, and a bias at 0.6 and 1.0 x the mean limit."""
    at_plan = replace(design, confidence=limits.confidence)
    points = []
    for ratio in (0.5, 1.0, 1.2):
        errors = error_model.draw(rng, RUNS, ratio * limits.rms_deg)
        point = oc_point(errors, at_plan, limits)
        points.append({"rms_ratio": ratio, "sequential_guarded": point["sequential_guarded"]})
    for ratio in (0.6, 1.0):
        errors = error_model.draw(rng, RUNS, OTHER_RMS_RATIO * limits.rms_deg)
        point = oc_point(errors + ratio * limits.mean_deg, at_plan, limits)
        points.append({"bias_ratio": ratio, "sequential_guarded": point["sequential_guarded"]})
    return {"design_confidence": at_plan.confidence, "points": points}


def alternative_blocks(block_size: int, rng: np.random.Generator) -> dict:
    """The same plan and defaults in smaller balanced blocks (pairs of opposite headings
    cancel the first-harmonic heading terms too): finer looks, less overshoot."""
    plan, _, profile, design, blocks, error_model, limits = plan_setting(block_size)
    points = []
    for ratio in (0.5, 1.0, 1.2):
        errors = error_model.draw(rng, RUNS, ratio * limits.rms_deg)
        point = oc_point(errors, design, limits)
        points.append(
            {"rms_ratio": ratio, **{k: v for k, v in point.items() if k.startswith("sequential")}}
        )
    return {
        "design": {**design.__dict__, "looks": design.looks()},
        "operating_characteristic": points,
        "batch": batches(plan, profile, design, blocks, error_model, limits, rng),
    }


def lever_figures(design, blocks, plan, profile, error_model, limits, rng) -> dict:
    """One design's declared risks, its mean risk and its batch time, on fresh draws."""
    points = {}
    for ratio in (0.5, 1.0, 1.2):
        rms = ratio * limits.rms_deg
        for model, errors in (
            ("heading_dependent", error_model.draw(rng, RUNS, rms)),
            ("independent", independent_errors(rng, RUNS, design.full_orientations, rms)),
        ):
            accepted, used = run_procedure(errors, PROCEDURES[0], design, limits)
            points[f"{model}_at_{ratio}"] = {
                "p_accept": proportion(accepted),
                "average_orientations": average(used),
            }
    biased = error_model.draw(rng, RUNS, OTHER_RMS_RATIO * limits.rms_deg) + limits.mean_deg
    accepted, _ = run_procedure(biased, PROCEDURES[0], design, limits)
    batch = batches(plan, profile, design, blocks, error_model, limits, rng)
    return {
        **points,
        "bias_at_mean_limit_accepted": proportion(accepted),
        "units_per_hour": batch["sequential_guarded_shortest_steps"]["units_per_hour"],
        "batch_orientations": batch["sequential_guarded_shortest_steps"]["batch_orientations"],
    }


def declared_goals_met(figures: dict, full: int) -> bool:
    """The declared risks and issue 13's goals, on the heading-dependent model."""
    good = figures["heading_dependent_at_0.5"]
    return (
        1.0 - good["p_accept"]["value"] <= 0.01
        and good["average_orientations"]["value"] <= 0.60 * full
        and figures["heading_dependent_at_1.0"]["p_accept"]["value"] <= 0.05
        and figures["heading_dependent_at_1.2"]["p_accept"]["value"] <= 0.05
    )


def four_units(plan, profile, design, blocks, error_model, limits, rng) -> dict:
    """The design for four units: its curve, its mean check and batch time, and the
    frontier of the levers (units per hour against the risks each costs)."""
    adopted = replace(design, **FOUR_UNIT_DESIGN)
    curve = []
    for ratio in RATIOS:
        errors = error_model.draw(rng, RUNS, ratio * limits.rms_deg)
        point = oc_point(errors, adopted, limits)
        curve.append({"rms_ratio": ratio, "sequential_guarded": point["sequential_guarded"]})
    frontier = []
    for name, lever in LEVERS.items():
        figures = lever_figures(
            replace(design, **lever), blocks, plan, profile, error_model, limits, rng
        )
        frontier.append(
            {
                "design": name,
                **{k: list(v) if isinstance(v, tuple) else v for k, v in lever.items()},
                **figures,
                "declared_goals_met": declared_goals_met(figures, design.full_orientations),
                "units_per_hour_goal_met": figures["units_per_hour"]["value"] >= 8.0,
            }
        )
    return {
        "design": {**adopted.__dict__, "looks": adopted.looks()},
        "pass_below_deg2": {
            n: adopted.pass_below(wald_boundaries(adopted, limits.rms_deg), limits.rms_deg, n)
            for n in adopted.looks()[:-1]
        },
        "operating_characteristic_heading_dependent": curve,
        "batch": batches(plan, profile, adopted, blocks, error_model, limits, rng),
        "frontier": frontier,
    }


def mean_check(design, error_model, limits, rng) -> dict:
    """A constant bias (north offset, mounting) on top of a good unit's other errors: what
    the mean check with its t-based bound accepts, against the bias over the mean limit."""
    other_rms = OTHER_RMS_RATIO * limits.rms_deg
    points = []
    for ratio in BIAS_RATIOS:
        errors = error_model.draw(rng, RUNS, other_rms) + ratio * limits.mean_deg
        points.append({"bias_ratio": ratio, **oc_point(errors, design, limits)})
    return {"other_errors_rms_deg": other_rms, "error_model": "heading_dependent", "points": points}


def main() -> None:
    started = time.monotonic()
    plan, station, profile, design, blocks, error_model, limits = plan_setting()
    rng = np.random.default_rng(SEED)
    curves = operating_characteristic(design, error_model, limits, rng)
    report = {
        "benchmark": "decision",
        "seed": SEED,
        "runs_per_point": RUNS,
        "plan": PLAN.name,
        "limits": {
            "rms_deg": limits.rms_deg,
            "mean_deg": limits.mean_deg,
            "max_abs_deg": limits.max_abs_deg,
            "confidence": limits.confidence,
            "mean_limit_note": "the shipped plan's limits.azimuth_mean_deg",
        },
        "design": {
            **design.__dict__,
            "looks": design.looks(),
            "looks_confidence": design.rule_limits(limits).confidence,
        },
        "blocks": [[[o.azimuth_deg, o.pitch_deg, o.roll_deg] for o in block] for block in blocks],
        "error_model": {
            "heading_dependent": {
                "latitude_deg": station["latitude_deg"],
                "north_offset_deg": station["table"]["north_offset_deg"],
                "residual_sigmas": dict(
                    zip(
                        ("eps_x_dph", "eps_y_dph", "eta_deg", "latitude_deg", "fx_g", "fy_g"),
                        error_model.residual_sigmas.tolist(),
                        strict=True,
                    )
                ),
                "noise_sigma_deg": error_model.noise_sigma_deg.tolist(),
                "systematic_share_of_mean_square": error_model.systematic_share(),
                "true_rms": "each unit scaled so that its expected mean square over the "
                "plan's orientations is (ratio x limit)^2",
            },
            "independent": "n independent N(0, (ratio x limit)^2) errors",
        },
        "wald": wald_summary(design, limits),
        "operating_characteristic": curves,
        "goals": {name: goals(curve, design) for name, curve in curves.items()},
        "mean_check": mean_check(design, error_model, limits, rng),
        "looks_at_plan_confidence": confidence_sensitivity(design, error_model, limits, rng),
        "batch": batches(plan, profile, design, blocks, error_model, limits, rng),
        "alternative_block_size_2": alternative_blocks(2, rng),
        "four_unit_design": four_units(plan, profile, design, blocks, error_model, limits, rng),
    }
    report["wall_s"] = round(time.monotonic() - started, 2)
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(json.dumps(report, indent=2) + "\n")
    heading = curves["heading_dependent"]
    for ratio in RATIOS:
        point = at(heading, ratio)
        shown = "  ".join(
            f"{p.name} {point[p.name]['p_accept']['value']:.4f}"
            f"/{point[p.name]['average_orientations']['value']:.1f}"
            for p in PROCEDURES
        )
        print(f"rms {ratio:.1f} x limit: {shown}")
    for label, batch in (
        ("", report["batch"]),
        ("blocks of 2, ", report["alternative_block_size_2"]["batch"]),
    ):
        for name, figures in batch.items():
            if isinstance(figures, dict) and "units_per_hour" in figures:
                print(
                    f"{label}{name}: {figures['batch_minutes']['value']:.1f} min, "
                    f"{figures['units_per_hour']['value']:.2f} units/h"
                )
    for lever in report["four_unit_design"]["frontier"]:
        print(
            f"{lever['design']}: {lever['units_per_hour']['value']:.2f} units/h, producer "
            f"{1 - lever['heading_dependent_at_0.5']['p_accept']['value']:.4f}, accept at 1.0 "
            f"{lever['heading_dependent_at_1.0']['p_accept']['value']:.4f}, at 1.2 "
            f"{lever['heading_dependent_at_1.2']['p_accept']['value']:.4f}, bias at limit "
            f"{lever['bias_at_mean_limit_accepted']['value']:.4f}"
        )
    print(f"wrote {OUTPUT.relative_to(ROOT)} in {report['wall_s']} s")


if __name__ == "__main__":
    main()
