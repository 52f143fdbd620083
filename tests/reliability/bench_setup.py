"""What the reliability tests share: small plans and profiles, a station pointing at an
emulator the test holds (so it can press the emergency stop, or put a bad line in between),
`northbench run` in-process or as a child process, and readers for what a run left on disk.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from bench.cli import main
from bench.emulator.mitm import SerialMitm
from bench.emulator.runner import EmulatorHandle, start_emulator
from bench.report.schema import validate_report
from protocol.capture import read_capture
from protocol.decode import replay_capture
from protocol.frame import Frame, FrameDecoder

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
GOOD_PROFILE = FIXTURES / "units" / "good.toml"
DEFAULT_TABLE_MAP = FIXTURES / "tables" / "default.toml"
STATION_LATITUDE_DEG = 31.2
# The profiles' panel dial reads another latitude: a result computed with it shows that the
# bench failed to send the station's latitude (again, after a reboot).
DIAL_LATITUDE_DEG = 40.0
# Fast, but slow enough that the host's scheduling stays far below the unit's timings.
FAST = 1000.0
HEADINGS = ({"azimuth_deg": 0}, {"azimuth_deg": 120}, {"azimuth_deg": 240})
# The limits of these plans, so that a good unit passes them. Its azimuth 1-sigma is about
# 0.05 deg at 20 s per position (0.036 at 50 s), and over three to six orientations the RMS's
# 90 % upper bound is 2.3 to 1.6 times the RMS, so the spec's 0.1 deg makes a good unit
# `marginal` (not proven, exit 1 under the guarded rule) in about half the runs. With these
# a good unit is marginal or fails with a probability below 1e-6 even at 0.055 deg and 3
# orientations: the RMS then has to exceed 0.18 deg; the mean's guarded bound is |mean| +
# 1.09 s over 3 results, and |mean| (5 sigma of a mean of 3: 0.16) plus 1.09 times the
# sample deviation's 1e-6 quantile (3.7 sigma: 0.20) stays within 0.4; the largest error's
# 0.4 is 7 sigma. A result given to another orientation, or computed without the unit's
# calibration (mu + eta/2 = -0.29 deg for the good unit: an RMS bound of 0.66), is still not
# accepted.
# The time to first north runs from the bench's switching the coil (or its RESET) to the
# RESULT's arrival, so at time scale 1000 the host's latencies on the way count a thousand
# times: the good unit's 166.5 s leaves 13.5 ms of them under the ICD's 180 s, which a loaded
# machine exceeds; the power-on's timing is not what these runs test.
LIMITS = {
    "azimuth_rms_deg": 0.4,
    "azimuth_mean_deg": 0.4,
    "azimuth_max_abs_deg": 0.4,
    "time_to_first_north_s": 240.0,
}


def toml_value(value: Any) -> str:
    """JSON's escapes are a subset of TOML's: a JSON string or number is a TOML one."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    return json.dumps(value)


def write_toml(path: Path, document: Mapping[str, Any]) -> Path:
    """Top-level scalars first, then one [section] per table (one level deep is enough)."""
    lines = [f"{k} = {toml_value(v)}" for k, v in document.items() if not isinstance(v, dict)]
    for name, section in document.items():
        if isinstance(section, dict):
            lines += ["", f"[{name}]", *(f"{k} = {toml_value(v)}" for k, v in section.items())]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_plan(
    path: Path,
    orientations: Sequence[Mapping[str, float]] = HEADINGS,
    *,
    sample_s: float = 20,
    steps: Sequence[str] = ("power_on", "orientations"),
    limits: Mapping[str, float] = LIMITS,
    **keys: Any,
) -> Path:
    """A plan of these orientations; `keys` are further top-level keys (after_reboot)."""
    return write_toml(
        path,
        {
            "schema": "northbench.plan/1",
            "name": path.stem,
            "description": "reliability test plan",
            "sample_s": sample_s,
            "repeats": 1,
            "settle_s": 1,
            "steps": list(steps),
            "orientations": list(orientations),
            **keys,
            "limits": dict(limits),
        },
    )


def at_high_time_scale(plan: Path, folder: Path, **sections: Mapping[str, Any]) -> Path:
    """A shipped plan as it is, but for its time to first north: LIMITS' 240 s, because at
    the tests' time scales the host's latencies count a hundred- or thousandfold (above);
    `sections` are merged into its sections of those names."""
    document = tomllib.loads(plan.read_text(encoding="utf-8"))
    limit = {"time_to_first_north_s": LIMITS["time_to_first_north_s"]}
    for name, keys in {**sections, "limits": {**sections.get("limits", {}), **limit}}.items():
        document[name] = {**document.get(name, {}), **keys}
    return write_toml(folder / plan.name, document)


def write_profile(path: Path, **sections: Mapping[str, Any] | str | float) -> Path:
    """The good unit, its dial at DIAL_LATITUDE_DEG, with sections or keys replaced."""
    profile: dict[str, Any] = tomllib.loads(GOOD_PROFILE.read_text(encoding="utf-8"))
    profile["dial_latitude_deg"] = DIAL_LATITUDE_DEG
    for key, value in sections.items():
        if isinstance(value, Mapping):
            profile[key] = {**profile.get(key, {}), **value}
        else:
            profile[key] = value
    return write_toml(path, profile)


def table_map(tmp_path: Path, old: str, new: str) -> Path:
    """The default map with one piece of its text replaced."""
    text = DEFAULT_TABLE_MAP.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "table.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def write_station(
    path: Path,
    table_url: str,
    ports: Sequence[str],
    *,
    time_scale: float = FAST,
    table_map: Path = DEFAULT_TABLE_MAP,
) -> Path:
    """A station as for real hardware: the table's URL and each unit's port, given."""
    units = "".join(
        f'\n[[units]]\nport = "{port}"\nbaudrate = 115200\nslot = {slot}\n'
        for slot, port in enumerate(ports)
    )
    path.write_text(
        f'schema = "northbench.station/1"\nname = "reliability"\n'
        f"latitude_deg = {STATION_LATITUDE_DEG}\ntime_scale = {time_scale}\n\n"
        f'[table]\nurl = "{table_url}"\ndevice_id = 1\nmap = "{table_map}"\n'
        f"north_offset_deg = 12.5\n{units}",
        encoding="utf-8",
    )
    return path


@contextlib.contextmanager
def emulator(
    profiles: Sequence[Path], *, time_scale: float = FAST, seed: int = 0, **options: Any
) -> Iterator[EmulatorHandle]:
    """The emulator in this process, standing where the station file says it stands."""
    handle = start_emulator(
        profiles=list(profiles),
        time_scale=time_scale,
        seed=seed,
        north_offset_deg=12.5,
        latitude_deg=STATION_LATITUDE_DEG,
        **options,
    )
    try:
        yield handle
    finally:
        handle.stop()


def bench_args(plan: Path, out: Path, *extra: str) -> list[str]:
    return ["run", str(plan), "--out", str(out), "--no-progress", "--rerun", "off", *extra]


def run_in_process(args: Sequence[str]) -> tuple[int, str]:
    """`northbench ARGS` in this process: its exit code and what it wrote to stderr."""
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        code = main(list(args))
    return code, stderr.getvalue()


def child_env(tmp_path: Path) -> dict[str, str]:
    return {
        **os.environ,
        "XDG_CONFIG_HOME": str(tmp_path / "xdg-config"),
        "XDG_DATA_HOME": str(tmp_path / "xdg-data"),
    }


def start_child(args: Sequence[str], tmp_path: Path) -> subprocess.Popen[str]:
    """`northbench ARGS` as a child process, as an operator starts it."""
    return subprocess.Popen(
        [sys.executable, "-m", "bench.cli", *args],
        cwd=ROOT,
        env=child_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def run_child(args: Sequence[str], tmp_path: Path, timeout_s: float = 60) -> tuple[int, str]:
    child = start_child(args, tmp_path)
    _, stderr = child.communicate(timeout=timeout_s)
    return child.returncode, stderr


def signal_child(child: subprocess.Popen[str], signum: int, timeout_s: float = 30) -> str:
    """Send `signum`, wait for the end; the child's stderr."""
    child.send_signal(signum)
    _, stderr = child.communicate(timeout=timeout_s)
    return stderr


def one_line(stderr: str) -> str:
    """A bench that fails says so in exactly one line, never with a traceback."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    return lines[0]


# --- what a run left on disk --------------------------------------------------------------


def journal_entries(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / "journal.jsonl"
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    return [json.loads(line) for line in complete.splitlines()]


def journaled_measurements(run_dir: Path) -> list[dict[str, Any]]:
    return [e["record"] for e in journal_entries(run_dir) if e["kind"] == "measurement"]


def staging_dir(out: Path, timeout_s: float = 30) -> Path:
    """The folder of the run under way (reports/.staging/<run-id>), once it exists."""
    return wait_for(
        lambda: next((out / ".staging").glob("*/journal.jsonl"), None), timeout_s
    ).parent


def wait_for(probe: Callable[[], Any], timeout_s: float = 30, poll_s: float = 0.002) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = probe()
        if value:
            return value
        time.sleep(poll_s)
    raise TimeoutError(f"nothing came within {timeout_s} s")


def wait_for_measurements(run_dir: Path, count: int, timeout_s: float = 60) -> None:
    wait_for(lambda: len(journaled_measurements(run_dir)) >= count, timeout_s)


def the_report(out: Path) -> tuple[dict[str, Any], Path]:
    """The one report.json under `out`, checked against the schema, and its folder."""
    paths = list(out.glob("*/*/report.json"))
    assert len(paths) == 1, paths
    report = json.loads(paths[0].read_text(encoding="utf-8"))
    validate_report(report)
    return report, paths[0].parent


def assert_good_unit_passed(code: int, report: Mapping[str, Any]) -> None:
    """A good unit on a plan whose limits it meets: exit 0, verdict pass, no check short of it."""
    short = [
        (c["name"], c["outcome"], c["value"])
        for unit in report["units"]
        for c in unit["checks"]
        if c["outcome"] not in ("pass", "skipped")
    ]
    assert (code, report["verdict"], short) == (0, "pass", [])


def unit_event(report: Mapping[str, Any], kind: str, slot: int = 0) -> dict[str, Any]:
    """The first event of `kind` in the unit's events."""
    return next(e for e in report["units"][slot]["events"] if e["kind"] == kind)


def orientation_indices(report: Mapping[str, Any], slot: int = 0) -> list[int]:
    unit = report["units"][slot]
    return [m["orientation_index"] for m in unit["measurements"] if m["step"] == "orientation"]


def capture_decoders(path: Path) -> tuple[list[tuple[float, str, Frame]], dict[str, FrameDecoder]]:
    """Every frame in a capture, each with its arrival time and direction, in time order; and
    the decoder of each direction, whose counters tell what failed to decode."""
    capture = read_capture(path)
    assert all(record.t is not None for record in capture.records)  # a capture, not a dump
    return replay_capture(capture, flush=False)


def decoded_capture(path: Path) -> list[tuple[float, str, Frame]]:
    return capture_decoders(path)[0]


class Background:
    """`work` on a thread beside the bench; `join()` re-raises what went wrong there."""

    def __init__(self, work: Callable[[], None]):
        self.error: BaseException | None = None
        self._work = work
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._work()
        except BaseException as exc:  # handed to the test's thread by join()
            self.error = exc

    def join(self, timeout_s: float = 30) -> None:
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "the background helper did not finish"
        if self.error is not None:
            raise self.error


def run_with_unplug(
    tmp_path: Path, replug_after_s: float | None, window_s: float | None = None
) -> tuple[int, str, float, float | None]:
    """Run the plan; after the first measurement is journaled, unplug, and replug after
    `replug_after_s` (None: never). `window_s` is --reconnect-s (None: the bench's default).
    Exit code, stderr, and when it unplugged and replugged."""
    plan = write_plan(tmp_path / "plan.toml", HEADINGS)
    profile = write_profile(tmp_path / "unit.toml")
    out = tmp_path / "out"
    times: dict[str, float] = {}
    with (
        emulator([profile], power_on=False) as handle,
        SerialMitm(handle.unit_ports[0], tmp_path / "ttyUSB0") as mitm,
    ):

        def pull_and_replace() -> None:
            wait_for_measurements(staging_dir(out), 1)
            mitm.unplug()
            times["unplugged"] = time.monotonic()
            if replug_after_s is not None:
                time.sleep(replug_after_s)
                mitm.replug()
                times["replugged"] = time.monotonic()

        station = write_station(tmp_path / "station.toml", handle.table_url, [str(mitm.path)])
        helper = Background(pull_and_replace)
        args = ["--station", str(station)]
        if window_s is not None:
            args += ["--reconnect-s", str(window_s)]
        code, stderr = run_in_process(bench_args(plan, out, *args))
        helper.join()
    return code, stderr, times["unplugged"], times.get("replugged")
