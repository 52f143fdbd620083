"""The bench's efficiency: wall time of a run over the least the plan allows.

The least a plan allows is what the instrument and the table must spend whatever the bench
does: the unit's power-on to first north, every measurement's own duration (sampling A,
indexing, sampling B, computing: the RESULT's duration_ms), the plan's settle time, and the
table's travel at its slew rate plus the 0.5 s in-position dwell, all in instrument time
divided by the time scale. Anything above 1.0 is the bench's own overhead.

Writes reports/perf/run_efficiency.json: per configuration, the median and spread of the
ratio over repeated runs (the machine is shared: quote medians).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.cli import main  # noqa: E402
from bench.config.plan import load_plan  # noqa: E402
from bench.config.table_map import load_table_map  # noqa: E402
from bench.emulator.runner import DEFAULT_TABLE_MAP  # noqa: E402
from bench.emulator.table import SETTLE_S  # noqa: E402
from bench.run.orientation_order import move_travel  # noqa: E402

# The emulated table's slew: the --emulate station's map is the default one (ICD part B).
SLEW_DPS = load_table_map(DEFAULT_TABLE_MAP).slew_default_dps
IN_POSITION_DWELL_S = SETTLE_S
REPEATS = int(os.environ.get("NORTHBENCH_PERF_REPEATS", "3"))


def least_allowed_wall_s(report: dict) -> float:
    """The instrument's and the table's own time for this run, in wall seconds."""
    scale = report["station"]["time_scale"]
    settle_s = load_plan(Path(report["plan"]["path"])).settle_s
    unit = report["units"][0]
    instrument_s = unit["time_to_first_north_s"]
    here = {"azimuth_deg": 0.0, "pitch_deg": 0.0, "roll_deg": 0.0}
    for m in unit["measurements"]:  # the other units measure at the same time
        if m.get("automatic"):  # the power-on result, inside the time to first north
            here = m["table"]
            continue
        instrument_s += m["measured"]["duration_ms"] / 1000.0
        if m["step"] != "motion":  # every other measurement follows a move and a settle
            travel = move_travel(here, SimpleNamespace(**m["table"]))
            instrument_s += travel / SLEW_DPS + IN_POSITION_DWELL_S + settle_s
            here = m["table"]
    return instrument_s / scale


def one_run(plan: str, units: int, time_scale: str) -> dict:
    with tempfile.TemporaryDirectory() as out:
        os.environ.setdefault("XDG_CONFIG_HOME", str(Path(out) / "config"))
        os.environ.setdefault("XDG_DATA_HOME", str(Path(out) / "data"))
        started = time.monotonic()
        code = main(
            [
                "run",
                str(ROOT / "fixtures" / "plans" / plan),
                "--emulate",
                "--units",
                str(units),
                "--time-scale",
                time_scale,
                "--out",
                out,
                "--rerun",
                "off",
                "--no-progress",
            ]
        )
        process_wall_s = time.monotonic() - started
        report = json.loads(next(Path(out).glob("*/*/report.json")).read_text())
    least = least_allowed_wall_s(report)
    return {
        "exit_code": code,
        "run_wall_s": report["wall_s"],
        "process_wall_s": round(process_wall_s, 3),
        "least_allowed_wall_s": round(least, 3),
        "efficiency": round(report["wall_s"] / least, 4),
    }


def main_benchmark() -> None:
    results = []
    for plan, units in (("acceptance.toml", 1), ("acceptance.toml", 4)):
        runs = [one_run(plan, units, "100") for _ in range(REPEATS)]
        ratios = [run["efficiency"] for run in runs]
        results.append(
            {
                "plan": plan,
                "units": units,
                "time_scale": 100,
                "runs": runs,
                "efficiency_median": statistics.median(ratios),
                "efficiency_max": max(ratios),
                "goal": 1.05,
            }
        )
        print(f"{plan} x{units}: efficiency median {statistics.median(ratios):.4f}", flush=True)
    out = ROOT / "reports" / "perf" / "run_efficiency.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"benchmark": "run_efficiency", "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main_benchmark()
