"""The run's records (bench.run.records): report.json's JSON to records and back, the strict
reader's errors, the JSON Schema against the types, and the state rejecting a misspelt field.

The truth for the round trip is a report a run wrote (the golden report of `make run`); for
the schema, the schema file as people wrote it."""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import pytest

from bench.report.schema import report_schema
from bench.run.checks import Check
from bench.run.journal import Journal, JournaledState, read_journal
from bench.run.records import (
    MeasurementRecord,
    RecordError,
    RunRecord,
    UnitRecord,
    field_names,
    measurement_from_json,
    required_names,
    run_from_json,
    to_json,
    unit_from_json,
)
from bench.run.state import RunState

GOLDEN = Path(__file__).resolve().parents[1] / "e2e" / "golden" / "make-run-report.json"
BENCH = {"version": "0.1.0", "git_commit": None}


def golden_report() -> dict:
    """The golden report as report.json has it (the golden leaves out the code's version)."""
    report = json.loads(GOLDEN.read_text())
    keys = list(report)
    report["bench"] = BENCH
    at = keys.index("started") + 1
    order = [*keys[:at], "bench", *keys[at:]]
    return {key: report[key] for key in order}


def header_of(report: dict) -> dict:
    return {key: report[key] for key in field_names(RunRecord)[1:10]}


def test_a_real_report_goes_to_records_and_back_unchanged() -> None:
    report = golden_report()
    record = run_from_json(report)
    assert isinstance(record.units[0], UnitRecord)
    assert all(isinstance(m, MeasurementRecord) for m in record.units[0].measurements)
    assert all(isinstance(c, Check) for c in record.units[0].checks)
    back = to_json(record)
    assert back == report
    assert json.dumps(back) == json.dumps(report)  # the keys in the same order too


def test_optional_keys_absent_in_the_report_stay_absent() -> None:
    measurements = golden_report()["units"][0]["measurements"]
    motion = next(m for m in measurements if m["step"] == "motion")
    assert "retry" not in motion and "table_moved" not in motion  # as the run wrote it
    record = measurement_from_json(motion)
    assert record.retry is None and record.table_moved is None
    assert list(to_json(record)) == list(motion)
    # Set, a mark is written; a False mark is a value, not an absence.
    assert to_json(replace(record, table_moved=False))["table_moved"] is False


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m.update(retyr=0), "unknown key 'retyr'"),
        (lambda m: m.pop("orientation_index"), "missing key 'orientation_index'"),
        (lambda m: m.pop("truth"), "missing key 'truth'"),
    ],
)
def test_the_strict_reader_names_the_key_and_where_it_is(change, message) -> None:
    report = golden_report()
    change(report["units"][0]["measurements"][3])
    with pytest.raises(RecordError, match=rf"report\.units\[0\]\.measurements\[3\]: {message}"):
        run_from_json(report)


def test_the_strict_reader_checks_units_checks_and_the_run_alike() -> None:
    report = golden_report()
    unit = copy.deepcopy(report["units"][0])
    unit["checks"][1]["outcom"] = unit["checks"][1].pop("outcome")
    with pytest.raises(RecordError, match=r"unit\.checks\[1\]: unknown key 'outcom'"):
        unit_from_json(unit)
    del report["prompts"]
    with pytest.raises(RecordError, match="report: missing key 'prompts'"):
        run_from_json(report)
    with pytest.raises(RecordError, match=r"is not 'northbench\.report/1'"):
        run_from_json({**golden_report(), "schema": "northbench.report/2"})
    with pytest.raises(RecordError, match="a JSON object expected, got list"):
        measurement_from_json([])


@pytest.mark.parametrize(
    ("record_type", "where"),
    [
        (RunRecord, ()),
        (UnitRecord, ("$defs", "unit")),
        (MeasurementRecord, ("$defs", "measurement")),
        (Check, ("$defs", "check")),
    ],
)
def test_the_schema_has_each_field_of_each_record_and_no_other(record_type, where) -> None:
    schema = report_schema()
    for key in where:
        schema = schema[key]
    assert set(schema["properties"]) == set(field_names(record_type))
    assert set(schema["required"]) == set(required_names(record_type))


def test_the_optional_measurement_keys_are_the_ones_the_schema_leaves_optional() -> None:
    optional = set(field_names(MeasurementRecord)) - set(required_names(MeasurementRecord))
    assert optional == {"attempts", "retry", "extra", "automatic", "table_after", "table_moved"}


def state_with_one_unit() -> RunState:
    report = golden_report()
    state = RunState()
    state.apply(
        {"kind": "header", "header": header_of(report), "units": [{"slot": 0, "port": "p"}]}
    )
    return state


def test_a_misspelt_unit_field_is_an_error_at_once() -> None:
    state = state_with_one_unit()
    with pytest.raises(RecordError, match="slot 0: unknown unit field 'verdcit'"):
        state.apply({"kind": "unit", "slot": 0, "fields": {"verdcit": "pass"}})
    assert state.units[0].verdict == "incomplete"
    with pytest.raises(RecordError, match="slot 0: unknown unit field 'port'"):
        state.apply({"kind": "unit", "slot": 0, "fields": {"port": "/dev/other"}})


def test_a_header_with_a_key_that_is_not_the_runs_is_an_error() -> None:
    header = {**header_of(golden_report()), "operater": "ann"}
    with pytest.raises(RecordError, match="journal header: unknown key 'operater'"):
        RunState().apply({"kind": "header", "header": header, "units": []})


def test_journal_entries_become_typed_records() -> None:
    unit = golden_report()["units"][0]
    state = state_with_one_unit()
    state.apply({"kind": "measurement", "slot": 0, "record": unit["measurements"][0]})
    state.apply({"kind": "unit", "slot": 0, "fields": {"checks": unit["checks"]}})
    (measurement,) = state.units[0].measurements
    assert measurement == measurement_from_json(unit["measurements"][0])
    assert state.units[0].checks[0] == Check(
        "self_test", True, True, "==", "", "pass", unit["checks"][0]["detail"]
    )
    with pytest.raises(RecordError, match=r"slot 0 measurement: unknown key 'retyr'"):
        bad = {**unit["measurements"][1], "retyr": 1}
        state.apply({"kind": "measurement", "slot": 0, "record": bad})


def test_a_live_run_and_its_journal_rebuild_the_same_report(tmp_path: Path) -> None:
    """Live entries carry records; the journal their JSON: both give one report."""
    report = golden_report()
    unit = report["units"][0]
    live = JournaledState(Journal(tmp_path), RunState())
    live.record("header", header=header_of(report), units=[{"slot": 0, "port": unit["port"]}])
    fields = {k: unit[k] for k in ("serial", "firmware", "capabilities", "first_north")}
    live.record("unit", slot=0, fields=fields)
    for boot_id in unit["boot_ids"]:
        live.record("boot", slot=0, boot_id=boot_id)
    for measurement in unit["measurements"]:
        live.record("measurement", slot=0, record=measurement_from_json(measurement))
    rest = set(field_names(UnitRecord)) - {"slot", "port", "measurements", "boot_ids", *fields}
    live.record("unit", slot=0, fields={k: unit[k] for k in rest})
    live.journal.close()
    resumed = RunState()
    for entry in read_journal(tmp_path):
        resumed.apply(entry)
    assert resumed.report() == live.state.report()
    assert resumed.report()["units"][0] == unit


def test_a_record_is_read_by_attribute_only_and_cannot_change() -> None:
    record = measurement_from_json(golden_report()["units"][0]["measurements"][0])
    assert record.step == "orientation"
    with pytest.raises(TypeError):
        record["step"]  # type: ignore[index]
    with pytest.raises(AttributeError):
        record.stepp  # type: ignore[attr-defined]  # noqa: B018
    with pytest.raises(AttributeError):
        record.step = "motion"  # type: ignore[misc]


def test_the_html_page_and_the_junit_file_read_the_report_strictly() -> None:
    from bench.report.html import render_html
    from bench.report.junit import junit_tree
    from tests.report.sample import build_sample

    report = build_sample().report
    assert "<html" in render_html(report) and junit_tree(report).getroot().tag == "testsuites"
    report["units"][1]["measurements"][2]["tabel"] = report["units"][1]["measurements"][2]["table"]
    for write in (render_html, junit_tree):
        with pytest.raises(
            RecordError, match=r"units\[1\]\.measurements\[2\]: unknown key 'tabel'"
        ):
            write(report)


@pytest.mark.parametrize(
    ("entry", "said"),
    [
        ({"kind": "header", "header": {"run_id": "r"}, "units": []}, "missing key 'command'"),
        ({"kind": "spelt-wrong"}, "unknown journal entry kind 'spelt-wrong'"),
    ],
)
def test_a_journal_that_is_not_the_records_is_bad_input_on_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], entry: dict, said: str
) -> None:
    """`run --resume` on a journal the strict reader refuses: exit 2, one line naming the
    journal, the line and the key, no traceback."""
    from bench.cli import main

    (tmp_path / "journal.jsonl").write_text(json.dumps(entry) + "\n")
    assert main(["run", "--resume", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{tmp_path / 'journal.jsonl'}: line 1: " in err and said in err
