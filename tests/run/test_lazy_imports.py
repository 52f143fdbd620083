"""What each command imports before it does its job: the heavy libraries only where needed.

Each check runs in a fresh interpreter, so modules other tests imported do not count.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("scipy", "rerun", "jinja2", "psycopg", "jsonschema", "numpy", "pydantic", "pymodbus")


def imported_by(code: str) -> set[str]:
    """The top-level packages in sys.modules after `code` has run."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=60
    )
    return {name.partition(".")[0] for name in json.loads(out.stdout.splitlines()[-1])}


def test_help_imports_none_of_the_heavy_libraries() -> None:
    code = (
        "import contextlib, io\nfrom bench.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])"
    )
    assert imported_by(code).isdisjoint(HEAVY)


@pytest.mark.parametrize("module", ["protocol.decode", "bench.db.cli"])
def test_decode_and_results_import_none_of_the_heavy_libraries(module: str) -> None:
    assert imported_by(f"import {module}").isdisjoint(HEAVY)


def test_run_leaves_statistics_reports_and_recording_until_needed() -> None:
    """`northbench run` needs pydantic, pymodbus and numpy before its first command; the
    verdict's scipy, the reports' jinja2 and jsonschema, rerun-sdk and PostgreSQL's driver
    come later (or never)."""
    modules = imported_by("import bench.run.cli, bench.run.outputs")
    assert modules.isdisjoint({"scipy", "rerun", "jinja2", "psycopg", "jsonschema"})
