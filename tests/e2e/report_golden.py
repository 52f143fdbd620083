"""What a report of `make run` must keep through a restructuring: every key and value, except
those that depend on when, where and how fast the host ran it.

`normalized(report)` blanks those; `python tests/e2e/report_golden.py` writes the golden
report from the code as it is (run it only on a commit whose reports are the reference).
"""

from __future__ import annotations

import json
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden"
PLAN = GOLDEN / "make-run-plan.toml"  # the shipped acceptance plan as it was
REPORT = GOLDEN / "make-run-report.json"
PROFILE = HERE.parents[1] / "fixtures" / "units" / "good.toml"
SEED = "0"  # make run's
TIMED = "<host-timed>"

# Keys whose values are the host's clock, its ports or the files' places, wherever they are.
HOST_KEYS = {
    "run_id",
    "started",
    "finished",
    "wall_s",
    "t_wall_s",
    "path",
    "map",
    "url",
    "port",
    "profiles",
}
HOST_HEADER = {"bench"}  # version and commit of the code that ran
# The time to first north is the host's interval times the time scale (docs/ARCHITECTURE.md).
HOST_TIMED = {"time_to_first_north_s"}
# The unit's progress events come at its own pace, and the driver asks STATUS while it waits:
# how many of either fall in a run depends on the host's speed. Errors and NAKs do not.
LINK_TRAFFIC = {"commands", "events", "bytes_tx", "bytes_rx"}


def _blank(value: Any) -> Any:
    if isinstance(value, dict):
        return {
            key: TIMED if key in HOST_KEYS | HOST_TIMED else _blank(item)
            for key, item in value.items()
        }
    if isinstance(value, list):
        return [_blank(item) for item in value]
    if isinstance(value, str):
        return re.sub(r"first north after [0-9.]+ s", "first north after <host-timed> s", value)
    return value


def normalized(report: dict[str, Any]) -> dict[str, Any]:
    """The report with host-dependent values blanked (keys kept, so a lost key still shows)."""
    out = _blank({key: value for key, value in report.items() if key not in HOST_HEADER})
    for unit in out["units"]:
        for key in LINK_TRAFFIC:
            unit["link"][key] = TIMED
        unit["link"]["decoder"]["frames"] = TIMED
        for check in unit["checks"]:
            if check["name"] in HOST_TIMED:
                check["value"] = TIMED
        for measurement in unit["measurements"]:
            if measurement["step"] == "motion":
                # The table turns while the unit samples: what it saw depends on the instant.
                measurement["raw"] = TIMED
    return out


def make_run_report(out: Path) -> dict[str, Any]:
    """`make run` with the golden plan: the emulator, the good unit, seed 0."""
    from bench.cli import main

    code = main(
        [
            "run",
            str(PLAN),
            "--emulate",
            "--profile",
            str(PROFILE),
            "--seed",
            SEED,
            "--out",
            str(out),
            "--no-progress",
            "--yes",
        ]
    )
    assert code == 0, f"make run exited {code}"
    (path,) = out.glob("*/*/report.json")
    return json.loads(path.read_text())


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as folder:
        golden = normalized(make_run_report(Path(folder)))
    REPORT.write_text(json.dumps(golden, indent=1, sort_keys=False) + "\n")
    sys.exit(0)
