"""A plan the table cannot reach is refused before anything moves: one line, exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from e2e_helpers import PLANS, ROOT, STATIONS

from bench.cli import main


def test_a_tilt_beyond_the_tables_travel_is_bad_input_naming_plan_and_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A table whose tilt axes only reach 8 degrees, described by its own map file.
    tables = tmp_path / "tables"
    tables.mkdir()
    default_map = (ROOT / "fixtures" / "tables" / "default.toml").read_text()
    (tables / "short-tilt.toml").write_text(
        default_map.replace("min_deg = -30.0", "min_deg = -8.0").replace(
            "max_deg = 30.0", "max_deg = 8.0"
        )
    )
    stations = tmp_path / "stations"
    stations.mkdir()
    (stations / "short-tilt.toml").write_text(
        (STATIONS / "emulator.toml")
        .read_text()
        .replace("../tables/default.toml", "../tables/short-tilt.toml")
    )
    plan = PLANS / "acceptance.toml"  # tilts up to 10 degrees
    code = main(
        [
            "run",
            str(plan),
            "--emulate",
            "--station",
            str(stations / "short-tilt.toml"),
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
        ]
    )
    error = capsys.readouterr().err.strip()
    assert code == 2
    assert len(error.splitlines()) == 1 and "Traceback" not in error
    assert str(plan) in error and "pitch_deg" in error and "10.0" in error
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("journal.jsonl"))


def test_an_unwritable_out_folder_is_bad_input_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    code = main(["run", "--emulate", "--out", str(blocked / "reports"), "--no-progress"])
    error = capsys.readouterr().err.strip()
    assert code == 2
    assert error.startswith("northbench run: --out:") and len(error.splitlines()) == 1


def test_a_sequential_plan_that_cannot_be_split_into_balanced_blocks_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Blocks of 3 need headings 120 degrees apart: the shipped level 0/45/90/... have none.
    plan = tmp_path / "acceptance.toml"
    plan.write_text(
        (PLANS / "acceptance.toml").read_text().replace("block_size = 4", "block_size = 3")
    )
    code = main(["run", str(plan), "--emulate", "--out", str(tmp_path / "out"), "--no-progress"])
    error = capsys.readouterr().err.strip()
    assert code == 2
    assert len(error.splitlines()) == 1 and "Traceback" not in error
    assert str(plan) in error and "decision.block_size" in error and "heading 0" in error
