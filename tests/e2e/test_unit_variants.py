"""Units the ICD allows that the shipped profiles do not exercise, run end to end."""

from __future__ import annotations

from pathlib import Path

import pytest
from e2e_helpers import UNITS, check

pytestmark = pytest.mark.e2e


def profile_variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (UNITS / "good.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new))
    return path


def test_a_unit_without_automatic_measurement_passes_without_a_first_north(bench_run, tmp_path):
    # ICD A.3: capability b0 (measures automatically at power-on) is optional.
    profile = profile_variant(tmp_path, "no-auto", "auto_measure = true", "auto_measure = false")
    code, report, _ = bench_run("--profile", str(profile), "--rerun", "off", plan="quick.toml")
    first_north = check(report, 0, "time_to_first_north_s")
    assert first_north["outcome"] == "skipped" and "capability b0" in first_north["detail"]
    assert code == 0 and report["verdict"] == "pass"
