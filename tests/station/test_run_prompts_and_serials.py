"""The run engine's side of the station: prompts on the terminal and with --yes, the scanned
serial checked against the emulated unit's own, and the facts in the journal and report."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import pytest

from bench.cli import main
from bench.config.prompts import Prompt
from bench.errors import RunAborted
from bench.report.schema import validate_report
from bench.run.prompts import terminal
from bench.run.state import RunState
from tests.station.station_helpers import FIXTURES, QUICK, ROOT, emulator_station_with_prompts

PROMPTS = """
[[prompts]]
when = "before_first_move"
text = "Mount the units"

[[prompts]]
when = "end"
text = "Label fitted?"
buttons = ["PASS", "FAIL"]
"""


def run(tmp_path, *args: str) -> tuple[int, dict | None]:
    out = tmp_path / "out"
    options = ["--emulate", "--time-scale=300", f"--out={out}", "--no-progress", "--rerun=off"]
    code = main(["run", str(QUICK), *options, *args])
    reports = sorted(out.glob("*/*/report.json"))
    report = json.loads(reports[-1].read_text()) if reports else None
    if report is not None:
        validate_report(report)
    return code, report


def test_yes_answers_every_prompt_with_its_first_button(tmp_path):
    station = emulator_station_with_prompts(tmp_path / "station.toml", PROMPTS)
    code, report = run(tmp_path, f"--station={station}", "--yes", "--operator=Cleo")
    assert code == 0 and report is not None
    assert [(p["id"], p["button"], p["operator"], p["by"]) for p in report["prompts"]] == [
        ("before_first_move-0", "Done", "Cleo", "--yes"),
        ("end-1", "PASS", "Cleo", "--yes"),
    ]
    assert report["operator"] == "Cleo"


def test_the_terminal_asks_and_a_closed_stdin_stops_before_the_table_moves(tmp_path):
    station = emulator_station_with_prompts(tmp_path / "station.toml", PROMPTS)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "bench.cli", "run", str(QUICK), "--emulate"]
    command += [f"--station={station}", f"--out={out}", "--no-progress", "--rerun", "off"]
    done = subprocess.run(command, input="", capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 3
    assert "Mount the units" in done.stderr and "--yes" in done.stderr.splitlines()[-1]
    report = json.loads(next(out.glob("*/*/report.json")).read_text())
    assert report["prompts"][0]["button"] is None
    assert report["units"][0]["measurements"] == []
    assert not any(t["what"].startswith("table at") for t in report["timeline"])


def test_a_terminal_answer_by_number_or_name():
    prompt = Prompt(when="end", text="Label fitted?", buttons=["PASS", "FAIL"])
    lines = io.StringIO("maybe\n2\n")
    assert terminal("Dan", lines.readline)("end-0", prompt).button == "FAIL"
    lines = io.StringIO("pass\n")
    assert terminal(None, lines.readline)("end-0", prompt).button == "PASS"
    with pytest.raises(RunAborted):
        terminal(None, io.StringIO("").readline)("end-0", prompt)


def test_a_scanned_serial_that_matches_runs_and_one_that_does_not_stops(tmp_path):
    code, report = run(tmp_path, "--serial=NF-0001")  # the good profile's serial
    assert code == 0 and report["scanned_serials"] == ["NF-0001"]
    code, report = run(tmp_path, "--serial=NF-0002")
    assert code == 3
    assert "'NF-0002'" in report["error"] and "'NF-0001'" in report["error"]
    assert [e["kind"] for e in report["units"][0]["events"]] == ["serial_mismatch"]
    assert not any(t["what"].startswith("table at") for t in report["timeline"])


def test_serials_must_be_one_per_slot_and_short(tmp_path, capsys):
    assert run(tmp_path, "--serial=A", "--serial=B")[0] == 2
    assert "--serial: given 2 times for 1 unit slot(s)" in capsys.readouterr().err
    assert run(tmp_path, "--serial=" + "X" * 17)[0] == 2


def test_an_open_prompt_then_its_answer_in_the_state():
    state = RunState()
    prompt = {"id": "end-0", "when": "end", "text": "t", "buttons": ["OK"]}
    state.apply({"kind": "prompt", "prompt": prompt, "asked": "2026-01-01T00:00:00.000Z"})
    assert state.prompts[0]["button"] is None
    state.apply({"kind": "prompt", "prompt": prompt, "asked": "2026-01-01T00:00:01.000Z"})
    state.apply(
        {
            "kind": "answer",
            "prompt": "end-0",
            "button": "OK",
            "operator": None,
            "by": "station",
            "answered": "2026-01-01T00:00:02.000Z",
        }
    )
    assert len(state.prompts) == 1 and state.prompts[0]["button"] == "OK"


def test_shipped_stations_and_plans_have_no_prompts_to_block_make_run():
    from bench.config.plan import load_plan
    from bench.config.station import load_station

    for station in (FIXTURES / "stations").glob("*.toml"):
        assert load_station(station).prompts == []
    for plan in (FIXTURES / "plans").glob("*.toml"):
        assert load_plan(plan).prompts == []
