"""A table that cannot switch the unit's power: the run resets the unit instead, and passes."""

from __future__ import annotations

from pathlib import Path

import pytest
from e2e_helpers import ROOT, STATIONS, UNITS

pytestmark = pytest.mark.e2e


def test_a_map_without_power_coils_runs_with_the_unit_on_its_own_supply(
    bench_run, tmp_path: Path
) -> None:
    tables = tmp_path / "tables"
    tables.mkdir()
    default_map = (ROOT / "fixtures" / "tables" / "default.toml").read_text()
    coils_section = "[coils]\ndut_power = 0\n"
    assert coils_section in default_map
    (tables / "no-coils.toml").write_text(default_map.replace(coils_section, ""))
    stations = tmp_path / "stations"
    stations.mkdir()
    station = stations / "no-coils.toml"
    station.write_text(
        (STATIONS / "emulator.toml")
        .read_text()
        .replace("../tables/default.toml", "../tables/no-coils.toml")
    )
    code, report, _ = bench_run(
        "--station", str(station), "--profile", str(UNITS / "good.toml"), plan="quick.toml"
    )
    assert code == 0 and report["verdict"] == "pass"
    assert report["units"][0]["time_to_first_north_s"] is not None
