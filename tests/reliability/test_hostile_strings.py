"""A unit whose serial number and firmware string hold path separators, "..", control
characters and HTML: data everywhere, never a path outside the reports, markup or a command.
"""

from __future__ import annotations

import sqlite3
import string
import xml.etree.ElementTree as ET

import pytest

from tests.reliability.bench_setup import (
    FAST,
    bench_args,
    run_in_process,
    the_report,
    write_plan,
    write_profile,
)

pytestmark = pytest.mark.e2e

SERIAL = "../<b>x</b>\u0007"  # 12 ASCII characters: fits GET_INFO's 16
FIRMWARE = '<i>"f"</i>\u001b[2J'  # a terminal's clear-screen escape
PORTABLE = set(string.ascii_letters + string.digits + "._-~")


def test_a_hostile_serial_stays_data_in_paths_html_and_the_database(tmp_path):
    plan = write_plan(tmp_path / "plan.toml", [{"azimuth_deg": 0}], sample_s=5)
    profile = write_profile(tmp_path / "hostile.toml", serial=SERIAL, firmware=FIRMWARE)
    out = tmp_path / "out"
    args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
    code, stderr = run_in_process(bench_args(plan, out, *args))
    assert code in (0, 1), stderr
    report, run_dir = the_report(out)

    # The report keeps the strings exactly as the unit sent them.
    unit = report["units"][0]
    assert (unit["serial"], unit["firmware"]) == (SERIAL, FIRMWARE)
    # The run folder is reports/<one portable name>/<run id>, inside --out.
    assert run_dir.resolve().parent.parent == out.resolve()
    assert set(run_dir.parent.name) <= PORTABLE and run_dir.parent.name not in (".", "..")

    html = (run_dir / "report.html").read_text(encoding="utf-8")
    for markup in ("<b>x</b>", "<i>"):
        assert markup not in html
    assert "&lt;b&gt;x&lt;/b&gt;" in html and "&lt;i&gt;" in html

    # The JUnit file is still well-formed XML (it may not carry raw control characters).
    ET.parse(run_dir / "junit.xml")

    with sqlite3.connect(out / "results.sqlite") as db:
        stored = db.execute("SELECT serial, firmware FROM run_units").fetchall()
    assert stored == [(SERIAL, FIRMWARE)]
