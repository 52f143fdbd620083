"""Where a run's facts go besides the journal: the database and the Rerun recording live,
report.json, report.html and junit.xml at the end, the console all along.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bench.errors import RunAborted
from bench.report.schema import schema_problem
from bench.run.checks import shown_verdict
from bench.run.observer import BackgroundObserver, Record, RunObserver
from bench.run.records import MeasurementRecord, UnitRecord

if TYPE_CHECKING:
    from bench.run.session import RunOptions


class DatabaseWriter(RunObserver):
    """Rows as the run goes: each measurement is committed before the table moves on."""

    def __init__(self, target: str | Path):
        from bench.db.store import open_results_db

        self.db = open_results_db(target)
        self.run_id = ""

    def run_started(self, header: Record) -> None:
        self.run_id = header["run_id"]
        self.db.begin_run(
            {
                "run_id": header["run_id"],
                "started": header["started"],
                "station": header["station"]["name"],
                "plan": header["plan"]["name"],
                "plan_sha256": header["plan"]["sha256"],
                "bench_version": header["bench"]["version"],
                "git_commit": header["bench"]["git_commit"],
            }
        )
        for unit in header["units"]:
            if unit["serial"]:  # a resumed run knows its units already
                self.db.record_unit(self.run_id, {"slot": unit["slot"], "serial": unit["serial"]})

    def unit_identified(self, t_s: float, slot: int, serial: str, firmware: str) -> None:
        self.db.record_unit(self.run_id, {"slot": slot, "serial": serial, "firmware": firmware})

    def measurement(self, t_s: float, slot: int, record: MeasurementRecord) -> None:
        self.db.record_measurement(self.run_id, record.serial, record)

    def unit_finished(self, slot: int, unit: UnitRecord) -> None:
        self_test = [r for r in unit.self_test.values() if r is not None]
        self.db.record_unit(
            self.run_id,
            {
                "slot": slot,
                "serial": unit.serial,
                "firmware": unit.firmware,
                "verdict": unit.verdict,
                "time_to_first_north_s": unit.time_to_first_north_s,
                "self_test": {
                    "passed": all(r["passed"] for r in self_test),
                    "faults": sorted({f for r in self_test for f in r["faults"]}),
                },
            },
        )
        self.db.record_checks(self.run_id, unit.serial, unit.checks, unit.verdict)

    def calibrated(self, slot: int, calibration: Record) -> None:
        """The estimate's row with its checks (the run's row gets the report's verdict,
        which in a calibration run is the calibration's)."""
        self.db.record_calibration(
            self.run_id,
            calibration["serial"],
            {
                **calibration,
                "sigma": {
                    "eta_deg": calibration["eta_sigma_deg"],
                    "mu_deg": calibration["mu_sigma_deg"],
                },
                "crlb": {
                    "eta_deg": calibration["eta_crlb_deg"],
                    "mu_deg": calibration["mu_crlb_deg"],
                },
                "crc32": (calibration["written"] or {}).get("crc32"),
            },
            written=bool(calibration["written"]),
            checks=calibration["checks"],
        )

    def run_finished(self, report: Record) -> None:
        self.db.finish_run(self.run_id, report["verdict"], report["finished"])
        self.db.close()


class ConsoleProgress(RunObserver):
    """A progress bar with the time left, one tick per measurement of every unit.

    Its total is the plan's whole list: a sequential plan may decide sooner, so until then the
    time left is an upper bound, and a run that ended complete ends the bar at 100 %."""

    def __init__(self, total: int):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="meas", desc="northbench", dynamic_ncols=True)

    def measurement(self, t_s: float, slot: int, record: MeasurementRecord) -> None:
        error = record.error["azimuth_deg"]
        shown = "n/a" if error is None else f"{error:+.4f}"
        self.bar.set_postfix_str(f"slot {slot} {record.step} az err {shown} deg")
        self.bar.update(1)

    def run_finished(self, report: Record) -> None:
        if report.get("complete") and self.bar.n < (self.bar.total or 0):
            self.bar.total = self.bar.n  # decided early: every measurement it needed is done
            self.bar.refresh()
        self.bar.close()


def build_observers(
    options: RunOptions, run_id: str, run_dir: Path, total: int
) -> list[RunObserver]:
    database = DatabaseWriter(options.results_db)
    observers: list[RunObserver] = [database]
    if options.rerun != "off":
        # rerun-sdk takes a second to import: only a run that records pays for it, and on
        # a thread of its own once a unit has answered.
        def recorder() -> RunObserver:
            from bench.recording import RerunRecorder

            return RerunRecorder(
                run_id, options.rerun, path=run_dir / "run.rrd", url=options.rerun_url
            )

        observers.append(BackgroundObserver(recorder, "the Rerun recording"))
    if options.progress:
        observers.append(ConsoleProgress(total))
    return observers


def write_json_atomically(path: Path, document: Mapping[str, Any]) -> None:
    """A reader never sees half a report: write beside it, then rename over it."""
    temporary = path.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(temporary, path)


def write_outputs(report: Mapping[str, Any], run_dir: Path, observer: RunObserver) -> None:
    """report.json, report.html and junit.xml, then every observer closes, whatever failed.

    A report that breaks its own schema is a bench bug: it is still written (nothing is
    lost) and the run ends with one line saying where the report departs from the schema.
    """
    from bench.report.html import write_html
    from bench.report.junit import write_junit

    try:
        write_json_atomically(run_dir / "report.json", report)
        problem = schema_problem(report)
        write_html(report, run_dir / "report.html")
        write_junit(report, run_dir / "junit.xml")
    finally:
        observer.run_finished(report)
    if problem is not None:
        raise RunAborted(f"{run_dir / 'report.json'}: does not follow its schema: {problem}")


def check_lines(checks: Sequence[Mapping[str, Any]], *, detail: bool = False) -> list[str]:
    """One console line per check record; with `detail`, each check's detail too."""

    def shown(value: Any) -> str:
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    lines = []
    for check in checks:
        value, limit = shown(check["value"]), shown(check["limit"])
        line = f"  {check['outcome']:<8} {check['name']:<26} {value:>12}  limit {limit}"
        lines.append(f"{line}  {check['detail']}" if detail and check["detail"] else line)
    return lines


def decision_line(unit: Mapping[str, Any]) -> str:
    """The rule, how the unit's accuracy was decided and, under the simple rule, its risk."""
    decision = unit["decision"]
    stopped = decision.get("stopped") or {}
    how = "sequential" if decision["sequential"] else "fixed sample"
    line = f"{decision['rule']} rule, {how}"
    if stopped:
        line += f", decided after {stopped['after']} orientations: {stopped['reason']}"
    if decision["rule"] == "simple":
        rms = next((c for c in unit["checks"] if c["name"] == "azimuth_rms_deg"), None)
        if rms is not None:
            line += f"; {rms['detail'].split(', ', 1)[-1]}"
    return line


def checks_table(report: Mapping[str, Any]) -> str:
    """The console's last words: every unit's checks, then its verdict."""
    lines: list[str] = []
    for unit in report["units"]:
        shown = shown_verdict(unit["verdict"])
        lines.append(f"slot {unit['slot']}  {unit['serial']!r}  verdict {shown}")
        lines += check_lines(unit["checks"])
        if unit.get("decision"):
            lines.append(f"  decision: {decision_line(unit)}")
    return "\n".join(lines)
