"""junit.xml: the counts CI servers show are the report's, and hostile strings stay data."""

from __future__ import annotations

import copy
import re
import xml.etree.ElementTree as ET

import pytest

from bench.report.junit import write_junit

from .sample import HOSTILE_SERIAL, build_sample

# The common JUnit layout Jenkins and GitLab both read (Ant's junit schema plus <testsuites>).
CHILDREN = {
    "testsuites": {"testsuite"},
    "testsuite": {"properties", "testcase", "system-out", "system-err"},
    "properties": {"property"},
    "testcase": {"failure", "error", "skipped", "system-out", "system-err"},
}
REQUIRED = {
    "testsuite": {"name", "tests", "failures", "errors", "skipped", "time"},
    "testcase": {"name", "classname", "time"},
    "property": {"name", "value"},
    "failure": {"message", "type"},
    "error": {"message", "type"},
}


@pytest.fixture(scope="module")
def run():
    return build_sample()


def _write(report, tmp_path) -> tuple[str, ET.Element]:
    path = write_junit(report, tmp_path / "junit.xml")
    text = path.read_text(encoding="utf-8")
    return text, ET.fromstring(path.read_bytes())


def _outcomes(unit) -> dict[str, int]:
    outcomes = [c["outcome"] for c in unit["checks"]]
    return {
        "tests": len(outcomes),
        "failures": outcomes.count("fail") + outcomes.count("marginal"),
        "errors": outcomes.count("error"),
        "skipped": outcomes.count("skipped"),
    }


def test_counts_match_the_reports_checks(run, tmp_path):
    _, root = _write(run.report, tmp_path)
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert len(suites) == len(run.report["units"])
    totals = dict.fromkeys(("tests", "failures", "errors", "skipped"), 0)
    for suite, unit in zip(suites, run.report["units"], strict=True):
        expected = _outcomes(unit)
        assert {k: int(suite.get(k)) for k in expected} == expected
        assert len(suite.findall("testcase")) == expected["tests"]
        totals = {k: totals[k] + expected[k] for k in totals}
    assert {k: int(root.get(k)) for k in totals} == totals


def test_each_check_is_a_testcase_with_its_outcome(run, tmp_path):
    _, root = _write(run.report, tmp_path)
    for suite, unit in zip(root.findall("testsuite"), run.report["units"], strict=True):
        for case, check in zip(suite.findall("testcase"), unit["checks"], strict=True):
            assert case.get("name") == check["name"]
            assert case.get("classname") == f"northbench.acceptance.slot{unit['slot']}"
            assert float(case.get("time")) >= 0
            kinds = {child.tag for child in case} - {"system-out"}
            expected = {"fail": {"failure"}, "error": {"error"}, "skipped": {"skipped"}}
            expected["marginal"] = {"failure"}  # not proven is not accepted
            assert kinds == expected.get(check["outcome"], set())
            if check["outcome"] == "fail":
                message = case.find("failure").get("message")
                assert "exceeds limit" in message and "0.3" in message and "0.4" in message
                assert case.find("failure").get("type") == "fail"
            if check["outcome"] == "marginal":
                assert "marginal" in case.find("system-out").text
                assert case.find("failure").get("type") == "not proven"


def test_layout_is_the_common_junit_schema(run, tmp_path):
    text, root = _write(run.report, tmp_path)
    assert text.startswith("<?xml version='1.0' encoding='utf-8'?>")
    for element in root.iter():
        for child in element:
            assert child.tag in CHILDREN.get(element.tag, set()), (element.tag, child.tag)
        assert REQUIRED.get(element.tag, set()) <= set(element.attrib), element.tag
    for suite in root.findall("testsuite"):
        assert suite[0].tag == "properties"  # the schema wants properties first
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d", suite.get("timestamp"))


def test_hostile_serial_and_firmware_are_escaped_into_valid_xml(run, tmp_path):
    text, root = _write(run.report, tmp_path)
    assert "<script" not in text
    assert not re.search(r"[\x00-\x08\x0b\x0c\x0e-\x1f]", text)
    hostile = root.findall("testsuite")[1]
    assert hostile.get("name") == f"slot 1 {HOSTILE_SERIAL}"
    properties = {p.get("name"): p.get("value") for p in hostile.iter("property")}
    assert properties["serial"] == HOSTILE_SERIAL
    assert properties["firmware"].startswith("fw \"1.2' <b>")


def test_an_aborted_run_adds_an_errored_run_case(run, tmp_path):
    report = copy.deepcopy(run.report)
    report.update(complete=False, verdict="error", error="link lost on slot 1 <EOF>")
    _, root = _write(report, tmp_path)
    run_suite = root.findall("testsuite")[-1]
    assert run_suite.get("name") == "run"
    assert run_suite.find("testcase/error").get("message") == "link lost on slot 1 <EOF>"
    unit_errors = sum(_outcomes(u)["errors"] for u in report["units"])
    assert int(root.get("errors")) == unit_errors + 1


def test_a_plan_name_cannot_add_packages_to_the_classname(run, tmp_path):
    report = copy.deepcopy(run.report)
    report["plan"]["name"] = 'acc.v2 "<night>"'
    _, root = _write(report, tmp_path)
    classnames = {case.get("classname") for case in root.iter("testcase")}
    assert classnames == {"northbench.acc_v2_night.slot0", "northbench.acc_v2_night.slot1"}
