"""Monte Carlo of the whole calibration over emulated units: eta and mu against the truth.

Each draw is a new emulated unit with a random eta (|eta| <= 0.3 deg) and mu (|mu| <= 0.5
deg), the bad-index profile's noise, drifts and biases otherwise, calibrated by the real
`northbench calibrate` over a pty and Modbus TCP with the shipped calibration plan's
geometry. The plan's sample time is shortened to keep the run short; the bound follows it.

Writes reports/perf/calibration_emulated.json: the mean error of eta and mu with its
standard error, their spread against the mean Cramer-Rao bound, and the time per unit.

Run: python benchmarks/calibration_emulated_perf.py [--units N] [--sample-s S]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import re
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "fixtures" / "units" / "bad-index.toml"
PLAN = ROOT / "fixtures" / "plans" / "calibration.toml"
OUTPUT = ROOT / "reports" / "perf" / "calibration_emulated.json"
TIME_SCALE = "1000"


def unit_profile(folder: Path, index: int, eta: float, mu: float) -> Path:
    """The bad-index profile with this draw's eta and mu (and its own serial)."""
    text = PROFILE.read_text()
    text = re.sub(r'^serial = ".*"$', f'serial = "MC-{index:04d}"', text, flags=re.M)
    sensor, calibration = text.split("[calibration]")
    sensor = re.sub(r"^eta_deg = .*$", f"eta_deg = {eta!r}", sensor, flags=re.M)
    sensor = re.sub(r"^mu_deg = .*$", f"mu_deg = {mu!r}", sensor, flags=re.M)
    path = folder / f"unit-{index}.toml"
    path.write_text(sensor + "[calibration]" + calibration)
    return path


def short_plan(folder: Path, sample_s: float) -> Path:
    path = folder / "calibration-short.toml"
    path.write_text(
        re.sub(r"^sample_s = .*$", f"sample_s = {sample_s}", PLAN.read_text(), flags=re.M)
    )
    return path


def calibrate_one(folder: Path, profile: Path, plan: Path, seed: int) -> dict:
    out = folder / f"out-{seed}"
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(
            [
                "calibrate",
                str(plan),
                "--emulate",
                "--profile",
                str(profile),
                "--seed",
                str(seed),
                "--time-scale",
                TIME_SCALE,
                "--out",
                str(out),
                "--rerun",
                "off",
                "--no-progress",
            ]
        )
    if code not in (0, 1):
        raise RuntimeError(f"calibrate exited {code} for {profile}")
    (path,) = out.glob("*/*/calibration.json")
    return json.loads(path.read_text())


def summary(errors: list[float], bounds: list[float], sigmas: list[float]) -> dict:
    n = len(errors)
    spread = statistics.stdev(errors)
    bound = statistics.fmean(bounds)
    return {
        "mean_error_deg": statistics.fmean(errors),
        "standard_error_deg": spread / math.sqrt(n),
        "mean_within_standard_errors": abs(statistics.fmean(errors)) / (spread / math.sqrt(n)),
        "spread_deg": spread,
        "mean_crlb_deg": bound,
        "spread_over_crlb": spread / bound,
        "mean_reported_sigma_deg": statistics.fmean(sigmas),
        "normalized_error_std": statistics.stdev(
            e / s for e, s in zip(errors, sigmas, strict=True)
        ),
    }


def run(units: int, sample_s: float) -> dict:
    rng = np.random.default_rng(20261213)
    eta_errors, mu_errors, eta_bounds, mu_bounds, eta_sigmas, mu_sigmas = ([] for _ in range(6))
    wall: list[float] = []
    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        os.environ["XDG_CONFIG_HOME"] = str(folder / "config")
        os.environ["XDG_DATA_HOME"] = str(folder / "data")
        plan = short_plan(folder, sample_s)
        for index in range(units):
            eta, mu = rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)
            started = time.monotonic()
            result = calibrate_one(folder, unit_profile(folder, index, eta, mu), plan, index)
            wall.append(time.monotonic() - started)
            eta_errors.append(result["eta_deg"] - eta)
            mu_errors.append(result["mu_deg"] - mu)
            eta_bounds.append(result["eta_crlb_deg"])
            mu_bounds.append(result["mu_crlb_deg"])
            eta_sigmas.append(result["eta_sigma_deg"])
            mu_sigmas.append(result["mu_sigma_deg"])
            if (index + 1) % 20 == 0:
                print(f"{index + 1} units, {statistics.median(wall):.2f} s each", flush=True)
    return {
        "benchmark": "calibration_emulated",
        "units": units,
        "plan": "fixtures/plans/calibration.toml (8 x 10 deg tilt + 4 level)",
        "sample_s": sample_s,
        "time_scale": float(TIME_SCALE),
        "truth": "eta ~ U(-0.3, 0.3) deg, mu ~ U(-0.5, 0.5) deg; bad-index profile otherwise",
        "eta": summary(eta_errors, eta_bounds, eta_sigmas),
        "mu": summary(mu_errors, mu_bounds, mu_sigmas),
        "wall_s_per_unit_median": statistics.median(wall),
    }


def main_benchmark() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--units", type=int, default=200)
    parser.add_argument("--sample-s", type=float, default=10.0)
    args = parser.parse_args()
    result = run(args.units, args.sample_s)
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("eta", "mu")}, indent=2))


if __name__ == "__main__":
    main_benchmark()
