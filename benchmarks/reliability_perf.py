"""How long the bench takes to recover from each fault, or to end cleanly when it cannot.

Each scenario runs the real `northbench run` against the emulator (time scale 1000) with the
fault injected as the reliability tests inject it, and times what an operator waits for:

- usb_replug: the adapter pulled for 1 s after the first measurement; `port_back_s` is the
  replug to the first byte the bench received again (from the capture, on the host clock),
  `recovery_s` the unit re-established after the loss was noticed (the report's event);
- unit_reboot: the unit reboots by itself mid-run; `recovery_s` from the report's event;
- noisy_line: bit errors 1e-4 / byte loss 1e-3, the run's wall time over a clean run's;
- sigint_exit: Ctrl-C after the first measurement to the process's exit, partial report
  written; estop_exit: the emergency stop during a move to the run's end (exit 3).

Writes reports/perf/reliability.json with medians (the machine is shared: quote medians).
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.config.table_map import StatusBit  # noqa: E402
from tests.reliability.bench_setup import (  # noqa: E402
    FAST,
    HEADINGS,
    Background,
    bench_args,
    decoded_capture,
    emulator,
    run_in_process,
    run_with_unplug,
    signal_child,
    staging_dir,
    start_child,
    table_map,
    the_report,
    unit_event,
    wait_for,
    wait_for_measurements,
    write_plan,
    write_profile,
    write_station,
)

REPEATS = int(os.environ.get("NORTHBENCH_PERF_REPEATS", "3"))
UNPLUGGED_S = 1.0


def usb_replug(tmp: Path) -> dict[str, float]:
    _, _, _, replugged = run_with_unplug(tmp, UNPLUGGED_S)
    report, run_dir = the_report(tmp / "out")
    received = [t for t, way, _ in decoded_capture(run_dir / "capture-slot0.nbcap") if way == "rx"]
    return {
        "port_back_s": min(t for t in received if t >= replugged) - replugged,
        "recovery_s": unit_event(report, "recovered")["recovery_wall_s"],
    }


def unit_reboot(tmp: Path) -> dict[str, float]:
    plan = write_plan(tmp / "plan.toml", [{"azimuth_deg": a} for a in range(0, 360, 60)])
    profile = write_profile(tmp / "unit.toml", faults={"reboot_after_commands": 30})
    with emulator([profile], power_on=False) as handle:
        station = write_station(tmp / "station.toml", handle.table_url, handle.unit_ports)
        run_in_process(bench_args(plan, tmp / "out", "--station", str(station)))
    report, _ = the_report(tmp / "out")
    return {"recovery_s": unit_event(report, "recovered")["recovery_wall_s"]}


def noisy_line(tmp: Path) -> dict[str, float]:
    plan = write_plan(tmp / "plan.toml", HEADINGS)
    walls = {}
    for name, faults in (
        ("clean", {}),
        ("noisy", {"tx_bit_error_rate": 1e-4, "rx_drop_rate": 1e-3}),
    ):
        profile = write_profile(tmp / f"{name}.toml", faults=faults)
        args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
        run_in_process(bench_args(plan, tmp / name, *args))
        walls[name] = the_report(tmp / name)[0]["wall_s"]
    return {"wall_ratio": walls["noisy"] / walls["clean"], "noisy_wall_s": walls["noisy"]}


def sigint_exit(tmp: Path) -> dict[str, float]:
    plan = write_plan(tmp / "plan.toml", HEADINGS, sample_s=50)
    profile = write_profile(tmp / "unit.toml")
    args = ("--emulate", "--profile", str(profile), "--time-scale", str(FAST))
    child = start_child(bench_args(plan, tmp / "out", *args), tmp)
    wait_for_measurements(staging_dir(tmp / "out"), 1)
    started = time.monotonic()
    signal_child(child, signal.SIGINT)
    return {"exit_s": time.monotonic() - started}


def estop_exit(tmp: Path) -> dict[str, float]:
    slow = table_map(tmp, "slew_default_dps = 20.0", "slew_default_dps = 2.0")
    plan = write_plan(tmp / "plan.toml", HEADINGS)
    out = tmp / "out"
    pressed: list[float] = []
    with emulator([write_profile(tmp / "unit.toml")], table_map=slow) as handle:

        def press() -> None:
            wait_for_measurements(staging_dir(out), 1)
            wait_for(lambda: StatusBit.MOVING in handle.table.state().status, poll_s=0.0005)
            handle.call(handle.table.inject_estop)
            pressed.append(time.monotonic())

        helper = Background(press)
        station = write_station(
            tmp / "station.toml", handle.table_url, handle.unit_ports, table_map=slow
        )
        run_in_process(bench_args(plan, out, "--station", str(station)))
        ended = time.monotonic()
        helper.join()
    return {"exit_s": ended - pressed[0]}


SCENARIOS: dict[str, Callable[[Path], dict[str, float]]] = {
    "usb_replug": usb_replug,
    "unit_reboot": unit_reboot,
    "noisy_line": noisy_line,
    "sigint_exit": sigint_exit,
    "estop_exit": estop_exit,
}


def main() -> int:
    results: dict[str, dict[str, object]] = {}
    for name, scenario in SCENARIOS.items():
        samples = []
        for _ in range(REPEATS):
            with tempfile.TemporaryDirectory() as folder:
                os.environ["XDG_CONFIG_HOME"] = str(Path(folder) / "config")
                os.environ["XDG_DATA_HOME"] = str(Path(folder) / "data")
                samples.append(scenario(Path(folder)))
        results[name] = {
            key: {
                "median": round(statistics.median(s[key] for s in samples), 4),
                "min": round(min(s[key] for s in samples), 4),
                "max": round(max(s[key] for s in samples), 4),
            }
            for key in samples[0]
        } | {"repeats": REPEATS}
        print(name, json.dumps(results[name]))
    document = {"time_scale": FAST, "unplugged_s": UNPLUGGED_S, "scenarios": results}
    path = ROOT / "reports" / "perf" / "reliability.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
