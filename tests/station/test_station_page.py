"""The operator station in a real Chromium against `northbench station --emulate`.

The truth is the emulator's: its profiles (a good unit passes, a drifty one and one with a
wrong index error fail), its serials, and its table's own status word over Modbus (STOP
held, the move counter). Several scenarios share one station, as a shift's runs would.
"""

from __future__ import annotations

import json
import os
import re
import time

import pytest

from tests.reliability.bench_setup import at_high_time_scale
from tests.station.station_helpers import (
    ACCEPTANCE,
    QUICK,
    emulated,
    emulator_station_with_prompts,
    patient_profile,
    running_station,
)

try:
    from playwright.sync_api import expect
except ImportError:  # CI installs it (the test extras): there a missing one fails the run
    if os.environ.get("CI") == "true":
        raise
    pytest.skip("playwright is not installed (pip install '.[test]')", allow_module_level=True)

pytestmark = pytest.mark.e2e
PASSED = re.compile("PASS|NOT PROVEN")


def slot_status(page, slot: int = 0):
    return page.get_by_role("status", name=f"Slot {slot} status")


def progress_of(page, slot: int = 0) -> float:
    return float(slot_status(page, slot).locator("progress").get_attribute("value"))


def test_pass_then_abort_and_resume_then_a_wrong_serial(tmp_path, page, screenshots):
    unit = patient_profile(tmp_path)
    # The whole list, not the sequential decision: the abort must find the run still going.
    fixed = at_high_time_scale(ACCEPTANCE, tmp_path, decision={"sequential": False})
    args = [*emulated(time_scale=300), f"--profile={unit}", f"--plan={fixed}"]
    with running_station(tmp_path / "out", *args) as station:
        page.goto(station.url)
        expect(slot_status(page)).to_contain_text("idle")
        operator = page.get_by_role("textbox", name="Operator")
        operator.fill("Anna")
        operator.press("Tab")
        serial = page.get_by_role("textbox", name="Serial")
        serial.fill("NF-0001")  # the good profile's serial, as a barcode reader types it
        serial.press("Enter")
        page.screenshot(path=screenshots / "station-idle.png")

        # Start: the progress advances and the verdict becomes PASS; the report opens.
        page.get_by_role("button", name="Start").click()
        seen: list[float] = []
        mid_run = screenshots / "station-mid-run.png"
        mid_run.unlink(missing_ok=True)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and "PASS" not in slot_status(page).inner_text():
            seen.append(progress_of(page))
            if 0.2 < seen[-1] < 1 and not mid_run.exists():
                page.screenshot(path=mid_run)
            time.sleep(0.2)
        expect(slot_status(page)).to_contain_text("PASS")
        partial = [value for value in seen if 0 < value < 1]
        assert len(set(partial)) >= 2 and partial == sorted(partial), seen
        assert mid_run.exists()
        expect(page.locator("#banner .report-link")).to_be_visible(timeout=30_000)
        page.screenshot(path=screenshots / "station-pass.png")
        with page.expect_popup() as popup:
            page.get_by_role("link", name="report").first.click()
        expect(popup.value.locator("#verdict")).to_contain_text("PASS")
        popup.value.close()  # a page in a background tab gets no animation frames
        page.bring_to_front()
        report = station.report()
        assert (report["verdict"], report["operator"]) == ("pass", "Anna")
        assert report["scanned_serials"] == ["NF-0001"]

        # Start (the longer plan), then Abort mid-run: the table holds at STOP, the page
        # says interrupted.
        page.get_by_role("combobox", name="Plan").select_option(label="acceptance")
        expect(page.get_by_role("button", name="Start")).to_be_enabled(timeout=30_000)
        page.get_by_role("button", name="Start").click()
        page.wait_for_function(
            "() => document.querySelector('#live-0 .step')?.textContent"
            ".includes('orientation 3 of 20')",
            polling=20,
            timeout=60_000,
        )
        page.get_by_role("button", name="Abort").click()
        expect(slot_status(page)).to_contain_text("interrupted", timeout=30_000)
        status = station.table_status()
        assert not status.moving and not status.fault
        time.sleep(0.5)
        assert station.table_status().move_count == status.move_count
        interrupted = station.report(until=lambda new: new["run_id"] != report["run_id"])
        assert interrupted["run_id"] != report["run_id"]
        assert interrupted["complete"] is False and "interrupted" in interrupted["error"]
        # Resume completes the same run into the same report.
        page.get_by_role("button", name="Resume").click()
        expect(slot_status(page).locator(".verdict")).to_have_text("PASS", timeout=90_000)
        resumed = station.report(until=lambda report: report["complete"])
        assert resumed["run_id"] == interrupted["run_id"]
        assert resumed["complete"] is True and resumed["verdict"] == "pass"

        # A wrong scanned serial: the run stops before the table moves.
        moves = station.table_status().move_count
        serial.fill("NF-9999")
        expect(page.get_by_role("button", name="Start")).to_be_enabled(timeout=30_000)
        page.get_by_role("button", name="Start").click()
        expect(slot_status(page)).to_contain_text("serial mismatch", timeout=60_000)
        expect(slot_status(page)).to_contain_text("NF-9999")
        mismatch = station.report(until=lambda new: new["run_id"] != resumed["run_id"])
        assert "'NF-9999'" in mismatch["error"] and "'NF-0001'" in mismatch["error"]
        assert mismatch["units"][0]["measurements"] == []
        assert station.table_status().move_count == moves


def test_a_prompt_blocks_the_table_until_answered(tmp_path, page):
    prompts = """
[[prompts]]
when = "before_first_move"
text = "Mount the units and close the cover"

[[prompts]]
when = "end"
text = "Is the cable strain relief fitted?"
buttons = ["PASS", "FAIL"]
"""
    station_file = emulator_station_with_prompts(tmp_path / "station.toml", prompts)
    plan = at_high_time_scale(QUICK, tmp_path)
    args = [*emulated("good", time_scale=1000, plan=plan), f"--station={station_file}"]
    with running_station(tmp_path / "out", *args) as station:
        page.goto(station.url)
        page.get_by_role("textbox", name="Operator").fill("Ben")
        page.get_by_role("textbox", name="Operator").press("Tab")
        moves = station.table_status().move_count
        page.get_by_role("button", name="Start").click()
        dialog = page.get_by_role("dialog")
        expect(dialog).to_contain_text("Mount the units", timeout=60_000)
        expect(slot_status(page)).to_contain_text("waiting")
        time.sleep(1.0)  # 1000 instrument seconds: a whole run, had the table not waited
        assert station.table_status().move_count == moves
        dialog.get_by_role("button", name="Done").click()
        expect(dialog).to_contain_text("strain relief", timeout=60_000)
        assert station.table_status().move_count > moves
        dialog.get_by_role("button", name="FAIL").click()
        expect(slot_status(page).locator(".verdict")).to_have_text("PASS", timeout=30_000)
        report = station.report()
        answers = [(p["id"], p["button"], p["operator"], p["by"]) for p in report["prompts"]]
        assert answers == [
            ("before_first_move-0", "Done", "Ben", "station"),
            ("end-1", "FAIL", "Ben", "station"),
        ]
        journal = station.out / report["units"][0]["serial"] / report["run_id"] / "journal.jsonl"
        kinds = [json.loads(line)["kind"] for line in journal.read_text().splitlines()]
        assert kinds.index("prompt") < kinds.index("answer") < kinds.index("measurement")


def test_four_slots_get_four_verdicts(tmp_path, page, screenshots):
    profiles = ("good", "drifty", "bad-index", "good")
    # At the time scale of the end-to-end tests, whose verdicts these are (seed 0).
    plan = at_high_time_scale(QUICK, tmp_path)
    args = emulated(*profiles, time_scale=300, plan=plan)
    with running_station(tmp_path / "out", *args) as station:
        page.goto(station.url)
        page.get_by_role("button", name="Start").click()
        # A good unit passes; on five orientations its RMS's confidence bound may fall just
        # over the limit (NOT PROVEN): never FAIL, as the drifty and bad-index units do.
        for slot, word in enumerate((PASSED, "FAIL", "FAIL", PASSED)):
            verdict = slot_status(page, slot).locator(".verdict")
            expect(verdict).to_have_text(word, timeout=120_000)
        expect(slot_status(page, 1)).to_contain_text("azimuth")  # the failed checks named
        expect(page.locator("#banner .report-link")).to_be_visible(timeout=30_000)
        page.screenshot(path=screenshots / "station-fail.png")
        verdicts = [unit["verdict"] for unit in station.report()["units"]]
        assert verdicts[1:3] == ["fail", "fail"]
        assert verdicts[0] in ("pass", "marginal") and verdicts[3] in ("pass", "marginal")
