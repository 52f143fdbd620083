"""Calibration geometries compared: Monte Carlo scatter of eta and mu against their bounds.

For each plan (n orientations tilted by `tilt` deg, tilt directions round the circle, plus 4
level headings, latitude 31) simulate many units with the reference forward model
(bench.model.forward_raw: random eta and mu, drifts, biases, realistic noise), estimate each
with bench.calibration, and record the scatter of the errors, the Cramer-Rao bounds and the
median time of one estimate. Writes reports/perf/calibration.json.

Run: python benchmarks/calibration_perf.py [--units N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from bench.calibration import (
    CalibrationObservation,
    ChannelSigmas,
    estimate_calibration,
    tilted_plan,
)
from bench.model import RawMeans, UnitParams, forward_raw

LATITUDE_DEG = 31.0
NOISE = {"arw_dpsh": 0.002, "accel_noise_g": 5e-5, "sample_s": 50.0}
GEOMETRIES = [(n, tilt) for tilt in (5.0, 10.0, 15.0) for n in (4, 8, 12)] + [(0, 0.0)]
OUTPUT = Path(__file__).resolve().parents[1] / "reports" / "perf" / "calibration.json"


def simulate(plan: list[tuple[float, float, float]], units: int, rng: np.random.Generator):
    """RAW means of `units` random units at every orientation of the plan, and their truth."""
    eta = rng.uniform(-0.3, 0.3, (units, 1))
    mu = rng.uniform(-0.5, 0.5, (units, 1))
    params = UnitParams(
        eta_deg=eta,
        mu_deg=mu,
        drift_x_dph=rng.normal(0, 0.05, (units, 1)),
        drift_y_dph=rng.normal(0, 0.05, (units, 1)),
        accel_bias_x_g=rng.normal(0, 1e-4, (units, 1)),
        accel_bias_y_g=rng.normal(0, 1e-4, (units, 1)),
        **NOISE,
    )
    az, pitch, roll = np.array(plan).T
    raw = forward_raw(az, pitch, roll, LATITUDE_DEG, params, rng)
    return raw, eta[:, 0], mu[:, 0]


def run_geometry(n_tilted: int, tilt_deg: float, units: int, rng: np.random.Generator) -> dict:
    plan = tilted_plan(n_tilted, tilt_deg)
    raw, eta, mu = simulate(plan, units, rng)
    sigma = ChannelSigmas.from_unit_params(UnitParams(**NOISE))
    fields = [np.asarray(f) for f in raw.positions()[0] + raw.positions()[1]]
    errors, bounds, alpha_sigma, seconds, separable = [], [], [], [], 0
    for i in range(units):
        observations = [
            CalibrationObservation(RawMeans(*(f[i, k] for f in fields)), *o, LATITUDE_DEG, sigma)
            for k, o in enumerate(plan)
        ]
        start = time.perf_counter()
        result = estimate_calibration(observations)
        seconds.append(time.perf_counter() - start)
        alpha_sigma.append(result.alpha_deg.sigma)
        bounds.append([result.eta_crlb_deg, result.mu_crlb_deg])
        if result.eta_separable:
            separable += 1
            errors.append([result.eta_deg.value - eta[i], result.mu_deg.value - mu[i]])
    row = {
        "n_tilted": n_tilted,
        "n_level": 4,
        "tilt_deg": tilt_deg,
        "units": units,
        "eta_separable_fraction": separable / units,
        "eta_crlb_deg": float(np.median([b[0] for b in bounds])),
        "mu_crlb_deg": float(np.median([b[1] for b in bounds])),
        "alpha_sigma_median_deg": float(np.median(alpha_sigma)),
        "estimate_median_ms": 1e3 * float(np.median(seconds)),
    }
    if errors:
        err = np.array(errors)
        row |= {
            "eta_mc_sigma_deg": float(err[:, 0].std(ddof=1)),
            "eta_mc_mean_deg": float(err[:, 0].mean()),
            "mu_mc_sigma_deg": float(err[:, 1].std(ddof=1)),
            "mu_mc_mean_deg": float(err[:, 1].mean()),
        }
        row["eta_sigma_over_crlb"] = row["eta_mc_sigma_deg"] / row["eta_crlb_deg"]
        row["mu_sigma_over_crlb"] = row["mu_mc_sigma_deg"] / row["mu_crlb_deg"]
        # Relative standard error of a sample standard deviation (Gaussian errors).
        row["mc_sigma_relative_se"] = 1.0 / np.sqrt(2.0 * (len(err) - 1))
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=2000, help="simulated units per geometry")
    parser.add_argument("--seed", type=int, default=31)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    rows = [run_geometry(n, tilt, args.units, rng) for n, tilt in GEOMETRIES]
    report = {
        "benchmark": "calibration",
        "latitude_deg": LATITUDE_DEG,
        "noise": NOISE,
        "truth": "eta ~ U(-0.3, 0.3) deg, mu ~ U(-0.5, 0.5) deg, drift ~ N(0, 0.05) deg/h, "
        "bias ~ N(0, 1e-4) g",
        "geometries": rows,
        "total_wall_s": time.perf_counter() - start,
    }
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(json.dumps(report, indent=2) + "\n")
    print(f"{'n':>3} {'tilt':>5} {'eta MC':>9} {'eta CRLB':>9} {'mu MC':>9} {'mu CRLB':>9} ms")
    nan = float("nan")
    for row in rows:
        columns = (
            row.get("eta_mc_sigma_deg", nan),
            row["eta_crlb_deg"],
            row.get("mu_mc_sigma_deg", nan),
            row["mu_crlb_deg"],
        )
        sigmas = " ".join(f"{value:>9.5f}" for value in columns)
        print(
            f"{row['n_tilted']:>3} {row['tilt_deg']:>5g} {sigmas} {row['estimate_median_ms']:.2f}"
        )
    print(
        f"wrote {OUTPUT.relative_to(Path.cwd()) if OUTPUT.is_relative_to(Path.cwd()) else OUTPUT}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
