"""`northbench characterize` end to end: the emulated unit's noise parameters are the truth.

A short plan (2 measurements of 600 s per position: 4 records) at twice the e2e time scale
keeps the suite fast (nothing in it moves, so no table timing is at stake); the accuracy of
the read-offs on the shipped plan's 16 records is tests/characterization's.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from e2e_helpers import PLANS, UNITS, check

from bench.cli import main
from bench.emulator.profile import load_profile
from tests.report.test_recording import read_rrd

pytestmark = pytest.mark.e2e
FAST = ("--time-scale", "600")

GOOD = load_profile(UNITS / "good.toml")


def short_plan(tmp_path: Path) -> Path:
    text = (PLANS / "characterization.toml").read_text()
    assert "repeats = 8" in text
    path = tmp_path / "characterization-short.toml"
    path.write_text(text.replace("repeats = 8", "repeats = 2"))
    return path


def twice_the_arw(tmp_path: Path) -> Path:
    text = (UNITS / "good.toml").read_text()
    assert "arw_dpsh = 0.0007\n" in text
    path = tmp_path / "noisy.toml"
    path.write_text(text.replace("arw_dpsh = 0.0007\n", "arw_dpsh = 0.0014\n"))
    return path


def test_good_unit_is_characterized_and_passes(bench_run, tmp_path):
    # An acceptance run (the quick plan stands in for it) first: its scatter is compared.
    bench_run("--profile", str(UNITS / "good.toml"), "--rerun", "off", plan="quick.toml")
    code, report, run_dir = bench_run(
        *FAST,
        "--profile",
        str(UNITS / "good.toml"),
        "--acceptance-plan",
        str(PLANS / "quick.toml"),
        plan=str(short_plan(tmp_path)),
        command="characterize",
    )
    assert code == 0 and report["verdict"] == "pass"
    for gyro in ("gyro_x", "gyro_y"):
        assert check(report, 0, f"{gyro}_arw_dpsh")["outcome"] == "pass"
    document = json.loads((run_dir / "characterization.json").read_text())
    for gyro in ("gyro_x", "gyro_y"):
        channel = document[gyro]
        assert channel["arw_dpsh"] == pytest.approx(GOOD.sensor.arw_dpsh, rel=0.05)
        assert channel["arw_ci_dpsh"][0] < channel["arw_dpsh"] < channel["arw_ci_dpsh"][1]
        assert len(channel["taus_s"]) == len(channel["adev"]) == len(channel["adev_hi"])
        assert all(
            lo <= a <= hi
            for lo, a, hi in zip(
                channel["adev_lo"], channel["adev"], channel["adev_hi"], strict=True
            )
        )
    for accel in ("accel_x", "accel_y"):
        noise = document[accel]["white_noise_g"]
        assert noise == pytest.approx(GOOD.sensor.accel_noise_g, rel=0.05)
    assert document["records"] == 4 and document["record_s"] == 4 * 600
    assert document["temperature"]["mean_c"] == GOOD.sensor.temperature_c
    floor = document["azimuth_floor"]
    assert floor["acceptance_plan"] == "quick" and floor["acceptance_run"]["n"] == 5
    # The database has a row per channel, the run's checks among the unit's.
    with sqlite3.connect(tmp_path / "reports" / "results.sqlite") as db:
        rows = db.execute(
            "SELECT channel, arw_dpsh FROM characterizations WHERE run_id = ?",
            (report["run_id"],),
        ).fetchall()
    assert sorted(name for name, _ in rows) == ["accel_x", "accel_y", "gyro_x", "gyro_y"]
    assert dict(rows)["gyro_x"] == document["gyro_x"]["arw_dpsh"]
    # The page has the four log-log plots, with their fitted lines and limits.
    page = (run_dir / "characterization.html").read_text()
    assert page.count('<svg class="plot"') == 4
    assert page.count('class="slope-minus-half"') == 4 and 'class="limit"' in page
    # Every 1 Hz sample is in samples.jsonl and in the Rerun recording.
    lines = [json.loads(line) for line in (run_dir / "samples.jsonl").read_text().splitlines()]
    assert len(lines) == 4 and all(len(line["samples"]) == 600 for line in lines)
    temporal, _ = read_rrd(run_dir / "run.rrd")
    first = lines[0]
    path = f"/units/0/samples/result_{first['result_id']}/p{first['position']}/gx_dph"
    assert len(temporal[path]) == 600


def test_twice_the_arw_fails_the_arw_check(bench_run, tmp_path):
    code, report, _ = bench_run(
        *FAST,
        "--profile",
        str(twice_the_arw(tmp_path)),
        "--rerun",
        "off",
        plan=str(short_plan(tmp_path)),
        command="characterize",
    )
    assert code == 1 and report["verdict"] == "fail"
    for gyro in ("gyro_x", "gyro_y"):
        arw = check(report, 0, f"{gyro}_arw_dpsh")
        assert arw["outcome"] == "fail" and arw["value"] == pytest.approx(0.0014, rel=0.05)


def test_a_plan_without_the_section_is_bad_input(tmp_path, capsys):
    out = tmp_path / "reports"
    code = main(["characterize", str(PLANS / "quick.toml"), "--emulate", "--out", str(out)])
    message = capsys.readouterr().err
    assert code == 2 and message.count("\n") == 1
    assert "quick.toml" in message and "characterization" in message
    assert not list(out.glob("*/*/report.json"))  # refused before anything ran
