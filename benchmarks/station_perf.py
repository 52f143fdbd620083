"""Operator station performance: how fast a journal line reaches the page, and what the
server costs while a four-unit run goes on.

- latency: a run folder's journal gets a line (a new step) every 0.2 s; a real Chromium
  (Playwright, Debian's binary) shows the station's page, and a MutationObserver stamps the
  moment the slot's status region shows the new step. Latency = that stamp minus the time
  the line was written (both the machine's wall clock). Median and 90th percentile.
- CPU: `northbench station --emulate --units 4` runs the quick plan with a browser
  watching; the server process's own user+system CPU time (from /proc, so neither the run's
  process nor the emulator's counts) over the wall time from Start to the report.
Writes reports/perf/station.json.

    .venv/bin/python benchmarks/station_perf.py
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from playwright.sync_api import sync_playwright  # noqa: E402

from tests.station.station_helpers import (  # noqa: E402
    FIXTURES,
    QUICK,
    emulated,
    start_station,
    stop_station,
)

LINES = 60
LINE_EVERY_S = 0.2
RUN_ID = "20260101T000000Z-abcdef"
OBSERVER = """() => {
  window.stamps = [];
  new MutationObserver(() => {
    const text = document.querySelector('#live-0 .step').textContent;
    window.stamps.push([text, performance.timeOrigin + performance.now()]);
  }).observe(document.getElementById('live-0'), {childList: true, subtree: true});
}"""


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fake_run(out: Path) -> Path:
    """A run folder as a run makes it: the plan's copy, a header, the run's process."""
    run_dir = out / ".staging" / RUN_ID
    run_dir.mkdir(parents=True)
    shutil.copyfile(QUICK, run_dir / "plan.toml")
    header = {
        "run_id": RUN_ID,
        "plan": {"name": "quick"},
        "station": {"time_scale": 100.0},
        "started": "2026-01-01T00:00:00.000Z",
    }
    lines = [
        {"kind": "header", "header": header, "units": [{"slot": 0, "port": "/dev/null"}]},
        {"kind": "process", "pid": os.getpid(), "started": header["started"]},
    ]
    (run_dir / "journal.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    return run_dir / "journal.jsonl"


def latency(browser, work: Path) -> dict[str, float]:
    journal = fake_run(work / "latency")
    lab = FIXTURES / "stations" / "emulator.toml"
    station = start_station(work / "latency", f"--station={lab}")
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(station.url)
        page.wait_for_function("() => document.body.dataset.version")
        page.evaluate(OBSERVER)
        written = {}
        with journal.open("a") as out:
            for i in range(LINES):
                step = f"s{i}"
                line = {
                    "kind": "timeline",
                    "entry": {"t_wall_s": i, "slot": None, "what": f"step {step}"},
                }
                written[step] = time.time()
                out.write(json.dumps(line) + "\n")
                out.flush()
                time.sleep(LINE_EVERY_S)
        time.sleep(0.5)
        stamps = page.evaluate("() => window.stamps")
    finally:
        stop_station(station)
    shown: dict[str, float] = {}
    for text, at in stamps:
        step = text.split(" · ")[0].strip()
        if step in written and step not in shown:
            shown[step] = at / 1000.0
    delays = sorted((shown[s] - written[s]) * 1000 for s in shown)
    return {
        "journal_to_page_lines": len(written),
        "journal_to_page_seen": len(delays),
        "journal_to_page_median_ms": round(statistics.median(delays), 1),
        "journal_to_page_p90_ms": round(delays[int(0.9 * (len(delays) - 1))], 1),
    }


def server_cpu(browser, work: Path) -> dict[str, float]:
    profiles = ("good", "good", "good", "good")
    station = start_station(work / "cpu", *emulated(*profiles, time_scale=100))
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(station.url)
        page.wait_for_function("() => document.body.dataset.version")
        pid = station.process.pid
        cpu0, wall0 = cpu_seconds(pid), time.monotonic()
        assert station.post("/start", plan="0")[0] == 200
        report = station.report(timeout_s=300)
        cpu1, wall1 = cpu_seconds(pid), time.monotonic()
    finally:
        stop_station(station)
    return {
        "four_unit_run_units": len(report["units"]),
        "four_unit_run_wall_s": round(wall1 - wall0, 2),
        "server_cpu_s": round(cpu1 - cpu0, 3),
        "server_cpu_pct_of_a_core": round(100 * (cpu1 - cpu0) / (wall1 - wall0), 2),
    }


def main() -> int:
    results: dict[str, object] = {"poll_s": 0.05}
    with tempfile.TemporaryDirectory() as work, sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=shutil.which("chromium"), args=["--no-sandbox"]
        )
        results |= latency(browser, Path(work))
        results |= server_cpu(browser, Path(work))
        browser.close()
    out = ROOT / "reports" / "perf" / "station.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
