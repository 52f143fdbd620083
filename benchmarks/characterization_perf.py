"""The characterisation's cost and accuracy.

- Wall time of the shipped plan (fixtures/plans/characterization.toml) against the emulator
  at time scale 200, and the least the plan allows there (its instrument time / 200).
- Time to compute the Allan deviations and read-offs of the whole record (16 records of 600
  samples, four channels), median of repeats.
- A seeded Monte Carlo of the read-offs against the good profile's known noise, on the
  emulator's own sensor physics in the shipped plan's layout: mean and standard deviation
  of estimate / truth per term, with their standard errors, and the fraction of seeds
  within the issue's claims (ARW and accelerometer white noise 5 %, bias instability 25 %).

Writes reports/perf/characterization.json.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "characterization"))

from emulated_records import emulated_records  # noqa: E402

from bench import characterization as ch  # noqa: E402
from bench.cli import main  # noqa: E402
from bench.emulator.profile import load_profile  # noqa: E402

PLAN = ROOT / "fixtures" / "plans" / "characterization.toml"
GOOD = load_profile(ROOT / "fixtures" / "units" / "good.toml")
TIME_SCALE = 200
REPEATS = int(os.environ.get("NORTHBENCH_PERF_REPEATS", "3"))
SEEDS = int(os.environ.get("NORTHBENCH_PERF_SEEDS", "40"))


def shipped_plan_run() -> dict:
    with tempfile.TemporaryDirectory() as out:
        started = time.monotonic()
        code = main(
            [
                "characterize",
                str(PLAN),
                "--emulate",
                "--time-scale",
                str(TIME_SCALE),
                "--out",
                out,
                "--no-progress",
            ]
        )
        wall_s = time.monotonic() - started
        report = json.loads(next(Path(out).glob("*/*/report.json")).read_text())
    unit = report["units"][0]
    instrument_s = unit["time_to_first_north_s"] + sum(
        m["measured"]["duration_ms"] / 1000 for m in unit["measurements"]
    )
    return {
        "exit_code": code,
        "process_wall_s": round(wall_s, 3),
        "least_allowed_wall_s": round(instrument_s / TIME_SCALE, 3),
    }


def analysis_time_s(records: list) -> float:
    started = time.perf_counter()
    ch.characterize_channels(records)
    return time.perf_counter() - started


def monte_carlo() -> dict:
    truth = {
        "arw_dpsh": ("gyro", GOOD.sensor.arw_dpsh, 0.05),
        "bias_instability_dph": ("gyro", GOOD.sensor.bias_instability_dph, 0.25),
        "white_noise_g": ("accel", GOOD.sensor.accel_noise_g, 0.05),
        "bias_instability_g": ("accel", GOOD.sensor.accel_bias_instability_g, 0.25),
    }
    ratios: dict[str, list[float]] = {key: [] for key in truth}
    for seed in range(SEEDS):
        channels = ch.characterize_channels(emulated_records(GOOD, 8, 600, seed=1000 + seed))
        for key, (sensor, value, _) in truth.items():
            for name in ch.CHANNELS:
                if name.startswith(sensor):
                    ratios[key].append(channels[name][key] / value)
    summary = {}
    for key, (_, value, claim) in truth.items():
        r = np.asarray(ratios[key])
        sd = float(r.std(ddof=1))
        within = float(np.mean(np.abs(r - 1.0) <= claim))
        summary[key] = {
            "truth": value,
            "estimates": int(r.size),
            "mean_ratio": round(float(r.mean()), 4),
            "mean_ratio_se": round(sd / math.sqrt(r.size), 4),
            "sd_ratio": round(sd, 4),
            "sd_ratio_se": round(sd / math.sqrt(2 * (r.size - 1)), 4),
            "claim": claim,
            "fraction_within_claim": round(within, 4),
            "fraction_within_claim_se": round(math.sqrt(within * (1 - within) / r.size), 4),
        }
    return summary


def run() -> dict:
    runs = [shipped_plan_run() for _ in range(REPEATS)]
    records = emulated_records(GOOD, 8, 600, seed=1)
    times = [analysis_time_s(records) for _ in range(REPEATS + 2)]
    return {
        "benchmark": "characterization",
        "plan": "fixtures/plans/characterization.toml",
        "time_scale": TIME_SCALE,
        "shipped_plan_runs": runs,
        "shipped_plan_wall_s_median": statistics.median(r["process_wall_s"] for r in runs),
        "analysis": {
            "records": len(records),
            "samples_per_record": len(records[0]),
            "channels": len(ch.CHANNELS),
            "times_s": [round(t, 4) for t in times],
            "median_s": round(statistics.median(times), 4),
        },
        "monte_carlo": {
            "profile": "fixtures/units/good.toml",
            "seeds": SEEDS,
            "layout": "8 measurements x 2 positions x 600 s, emulator physics",
            "terms": monte_carlo(),
        },
    }


if __name__ == "__main__":
    result = run()
    out = ROOT / "reports" / "perf" / "characterization.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
