"""End-to-end runs: the real `northbench run` against the emulator over ptys and Modbus TCP."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from e2e_helpers import E2E_TIME_SCALE, PLANS, run_reports

from bench.cli import main
from bench.report.schema import validate_report


@pytest.fixture
def bench_run(tmp_path: Path) -> Callable[..., tuple[int, dict, Path]]:
    """Run `northbench run` with the emulator; returns exit code, report and run folder."""

    def run(
        *args: str, plan: str | Path = "acceptance.toml", command: str = "run"
    ) -> tuple[int, dict, Path]:
        out = tmp_path / "reports"
        code = main(
            [
                command,
                str(PLANS / plan),  # an absolute path stays itself
                "--emulate",
                "--time-scale",
                E2E_TIME_SCALE,
                "--out",
                str(out),
                "--no-progress",
                *args,
            ]
        )
        reports = run_reports(out)
        assert reports, "the run wrote no report"
        report = reports[-1]
        validate_report(report)
        run_dir = next(out.glob(f"*/{report['run_id']}"))
        return code, report, run_dir

    return run
