"""The run as JUnit XML, so Jenkins and GitLab show every check of every unit as a test.

One <testsuite> per unit (named by slot and serial), one <testcase> per check. Outcomes map
onto what CI servers understand: fail is a <failure>, error an <error>, skipped <skipped/>;
marginal (within the limits, not proven within them: not accepted under the guarded rule,
exit 1) is a <failure> of type "not proven", so CI never shows green for a unit the bench
did not accept. A run that ended early adds a suite "run" with one errored case, so an aborted
run can never look green. Only elements of the common JUnit schema (the one Jenkins and
GitLab both read) are written; the counts are taken from the elements themselves.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

from bench.report import printable_tree
from bench.run.checks import Check
from bench.run.records import RunRecord, UnitRecord, run_from_json

_TAGS_COUNTED = {"failures": "failure", "errors": "error", "skipped": "skipped"}


def junit_tree(report: Mapping[str, Any]) -> ET.ElementTree:
    """The report (schema northbench.report/1, read strictly into its records) as a
    <testsuites> tree."""
    # Class names keep only [0-9A-Za-z_] of the plan's name: made from the name as written.
    plan_as_written = str(report["plan"]["name"])
    run = run_from_json(printable_tree(dict(report)))
    plan = str(run.plan["name"])
    root = ET.Element("testsuites", {"name": f"northbench {plan} {run.run_id}"})
    for unit in run.units:
        root.append(_unit_suite(run, unit, plan, classname(plan_as_written, unit.slot)))
    if run.error or run.complete is False:
        root.append(_run_suite(run))
    _count(root, root.findall("testsuite/testcase"))
    root.set("time", _seconds(run.wall_s))
    return ET.ElementTree(root)


def write_junit(report: Mapping[str, Any], path: Path) -> Path:
    """Write junit.xml (UTF-8, with an XML declaration) and return its path."""
    path = Path(path)
    tree = junit_tree(report)
    ET.indent(tree)
    tree.write(path, encoding="utf-8", xml_declaration=True)
    return path


def classname(plan: str, slot: int) -> str:
    """`northbench.<plan>.slot<N>`: CI servers split class names on dots into packages."""
    return f"northbench.{re.sub(r'[^0-9A-Za-z_]+', '_', plan).strip('_') or 'plan'}.slot{slot}"


def failure_message(check: Check) -> str:
    value, limit = check.value, check.limit
    unit = f" {check.unit}" if check.unit else ""
    if check.comparison == "==":
        return f"value {value} differs from expected {limit}"
    if check.comparison == "abs<=":
        return f"|value| {_number(value)}{unit} exceeds limit {_number(limit)}{unit}"
    return f"value {_number(value)}{unit} exceeds limit {_number(limit)}{unit}"


def _judged(check: Check) -> str:
    unit = f" {check.unit}" if check.unit else ""
    value, limit = _number(check.value), _number(check.limit)
    return f"value {value}{unit}, limit {check.comparison} {limit}{unit}"


def _unit_suite(run: RunRecord, unit: UnitRecord, plan: str, class_name: str) -> ET.Element:
    slot = unit.slot
    suite = ET.Element("testsuite", {"name": f"slot {slot} {unit.serial}"})
    suite.set("timestamp", _timestamp(run.started))
    suite.set("hostname", run.station["name"])
    properties = ET.SubElement(suite, "properties")
    for name, value in (
        ("run_id", run.run_id),
        ("serial", unit.serial),
        ("firmware", unit.firmware),
        ("slot", slot),
        ("verdict", unit.verdict),
        ("boot_ids", " ".join(f"0x{b:08x}" for b in unit.boot_ids)),
        ("plan", plan),
        ("plan_sha256", run.plan["sha256"]),
        ("bench_version", run.bench["version"]),
        ("git_commit", run.bench["git_commit"] or ""),
    ):
        ET.SubElement(properties, "property", {"name": name, "value": str(value)})
    cases = [_testcase(check, class_name) for check in unit.checks]
    suite.extend(cases)
    _count(suite, cases)
    suite.set("time", _seconds(_unit_seconds(unit)))
    return suite


def _testcase(check: Check, class_name: str) -> ET.Element:
    # Checks are judged after the measurements, in no time of their own.
    case = ET.Element("testcase", {"classname": class_name, "name": str(check.name)})
    case.set("time", "0")
    outcome, detail = check.outcome, check.detail or ""
    if outcome == "fail":
        failure = ET.SubElement(case, "failure", {"message": failure_message(check)})
        failure.set("type", "fail")
        failure.text = detail or None
    elif outcome == "marginal":
        message = f"not proven: {detail}" if detail else "not proven within its limit"
        failure = ET.SubElement(case, "failure", {"message": message, "type": "not proven"})
    elif outcome == "error":
        error = ET.SubElement(case, "error", {"message": detail or "check could not be judged"})
        error.set("type", "error")
    elif outcome == "skipped":
        ET.SubElement(case, "skipped", {"message": detail or "skipped"})
    label = "marginal (not proven within its limit)" if outcome == "marginal" else outcome
    summary = f"{label}: {_judged(check)}" if check.comparison else label
    ET.SubElement(case, "system-out").text = f"{summary}. {detail}" if detail else summary
    return case


def _run_suite(run: RunRecord) -> ET.Element:
    suite = ET.Element("testsuite", {"name": "run", "timestamp": _timestamp(run.started)})
    case = ET.SubElement(suite, "testcase", {"classname": "northbench.run", "name": "completes"})
    case.set("time", _seconds(run.wall_s))
    message = str(run.error or "the run did not complete")
    ET.SubElement(case, "error", {"message": message, "type": "error"})
    _count(suite, [case])
    suite.set("time", _seconds(run.wall_s))
    return suite


def _count(element: ET.Element, cases: list[ET.Element]) -> None:
    element.set("tests", str(len(cases)))
    for attribute, tag in _TAGS_COUNTED.items():
        element.set(attribute, str(sum(case.find(tag) is not None for case in cases)))


def _unit_seconds(unit: UnitRecord) -> float | None:
    """Wall seconds from the first measurement's start to the last one's end."""
    measurements = unit.measurements
    if not measurements:
        return None
    start = min(datetime.fromisoformat(m.started) for m in measurements)
    end = max(datetime.fromisoformat(m.finished) for m in measurements)
    return (end - start).total_seconds()


def _timestamp(iso: str | None) -> str:
    """JUnit's timestamp has no zone designator: UTC, as every report time is."""
    if not iso:
        return ""
    return datetime.fromisoformat(iso).strftime("%Y-%m-%dT%H:%M:%S")


def _seconds(value: float | None) -> str:
    return f"{value:.3f}" if isinstance(value, int | float) else "0"


def _number(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)
