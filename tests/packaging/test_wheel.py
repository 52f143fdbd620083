"""The bench as a user who has only the wheel: built from this checkout, installed into a new
virtual environment, `northbench run --emulate` from an empty folder must find its shipped
defaults (plan, table map, station, unit profile) and PASS.

The wheel is installed without its dependencies, which come from the test environment (on
PYTHONPATH, ahead of nothing that holds `bench`): what is checked is the wheel's own files.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.e2e


def test_the_installed_wheel_runs_the_acceptance_plan_from_an_empty_folder(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
        check=True,
        cwd=tmp_path,
        capture_output=True,
    )
    (wheel,) = wheels.glob("northbench-*.whl")
    target = tmp_path / "venv"
    venv.create(target, with_pip=True)
    python = target / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
        check=True,
        capture_output=True,
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {
        **os.environ,
        "PYTHONPATH": sysconfig.get_paths()["purelib"],
        "XDG_CONFIG_HOME": str(tmp_path / "xdg-config"),
        "XDG_DATA_HOME": str(tmp_path / "xdg-data"),
    }
    run = subprocess.run(
        [str(target / "bin" / "northbench"), "run", "--emulate", "--out", "out", "--no-progress"],
        cwd=empty,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, run.stderr
    (report_path,) = (empty / "out").glob("*/*/report.json")
    report = json.loads(report_path.read_text(encoding="utf-8"))
    assert report["verdict"] == "pass" and report["plan"]["name"] == "acceptance"
    # The bench ran from the wheel, not from this checkout.
    located = subprocess.run(
        [str(python), "-c", "import bench; print(bench.__file__)"],
        cwd=empty,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert str(target) in located.stdout and str(ROOT) not in located.stdout
