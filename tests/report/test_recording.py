"""The Rerun recording, read back from run.rrd: it holds what the report holds.

The recorder is driven with the sample run's hooks exactly as a run would call them, then
the file is read with Rerun's own reader and compared with the report (the independent
truth here is the report and scipy's rotations, not the recorder's code).
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bench.errors import BadInput
from bench.recording import RerunRecorder, quaternion_xyzw

from .sample import HOSTILE_NAK, NORTH_OFFSET_DEG, build_sample

HAS_CLI = importlib.util.find_spec("rerun_cli") is not None
ANGLES = ("azimuth_deg", "pitch_deg", "roll_deg")


def read_rrd(path: Path) -> tuple[dict[str, list[dict]], dict[str, list[dict]]]:
    """Rows per entity path, (temporal, static); times as int nanoseconds or sequence numbers."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    temporal: dict[str, list[dict]] = defaultdict(list)
    static: dict[str, list[dict]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        columns = {}
        for field in batch.schema:
            if field.name in ("rerun.controls.RowId", "log_time"):
                continue
            column = batch.column(field.name)
            if pa.types.is_duration(field.type) or pa.types.is_timestamp(field.type):
                column = column.cast(pa.int64())
            columns[field.name] = column.to_pylist()
        target = static if chunk.is_static else temporal
        for i in range(batch.num_rows):
            target[chunk.entity_path].append({name: values[i] for name, values in columns.items()})
    return temporal, static


@settings(max_examples=200, deadline=None)
@given(st.floats(-360, 360), st.floats(-89.9, 89.9), st.floats(-180, 180))
def test_quaternion_is_the_3_2_1_rotation_body_to_ned(azimuth, pitch, roll):
    expected = Rotation.from_euler("ZYX", [azimuth, pitch, roll], degrees=True)
    q = quaternion_xyzw(azimuth, pitch, roll)
    assert sum(c * c for c in q) == pytest.approx(1.0, abs=1e-12)
    assert q[3] >= 0
    assert (Rotation.from_quat(q).inv() * expected).magnitude() < 1e-9


def test_quaternion_turns_the_nose_as_the_ned_convention_says():
    """Yaw 90 points the body x axis east; pitch up points it at -z (up, z is down)."""
    assert Rotation.from_quat(quaternion_xyzw(90, 0, 0)).apply([1, 0, 0]) == pytest.approx(
        [0, 1, 0], abs=1e-12
    )
    assert Rotation.from_quat(quaternion_xyzw(0, 30, 0)).apply([1, 0, 0]) == pytest.approx(
        [0.8660254037844387, 0, -0.5], abs=1e-12
    )


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    run = build_sample()
    path = tmp_path_factory.mktemp("run") / "run.rrd"
    recorder = RerunRecorder(run.report["run_id"], "file", path)
    run.drive(recorder)
    return run, path, *read_rrd(path)


def _series(rows: list[dict], timeline: str = "measurement") -> list[tuple[int, float]]:
    return sorted((row[timeline], row["Scalars:scalars"][0]) for row in rows if timeline in row)


def test_azimuth_error_series_is_the_reports_errors_by_measurement(recorded):
    run, _, temporal, _ = recorded
    for unit in run.report["units"]:
        expected = [
            (m["index"], m["error"]["azimuth_deg"])
            for m in unit["measurements"]
            if m["error"]["azimuth_deg"] is not None
        ]
        logged = _series(temporal[f"/units/{unit['slot']}/error/azimuth_deg"])
        assert [i for i, _ in logged] == [i for i, _ in expected]
        assert [v for _, v in logged] == pytest.approx([v for _, v in expected], rel=1e-12)


def test_predicted_band_is_mean_plus_and_minus_sigma(recorded):
    run, _, temporal, _ = recorded
    unit = run.report["units"][0]
    banded = [m for m in unit["measurements"] if m["predicted"]["sigma_deg"] is not None]
    upper = _series(temporal["/units/0/predicted/upper_deg"])
    lower = _series(temporal["/units/0/predicted/lower_deg"])
    assert [v for _, v in upper] == pytest.approx(
        [m["predicted"]["mean_deg"] + m["predicted"]["sigma_deg"] for m in banded]
    )
    assert [v for _, v in lower] == pytest.approx(
        [m["predicted"]["mean_deg"] - m["predicted"]["sigma_deg"] for m in banded]
    )


def test_measurements_sit_at_the_bench_time_the_run_reported(recorded):
    run, _, temporal, _ = recorded
    hook_times = {
        (args[1], args[2].index): args[0] for name, args in run.calls if name == "measurement"
    }
    for row in temporal["/units/1/error/pitch_deg"]:
        assert row["bench_time"] / 1e9 == pytest.approx(
            hook_times[(1, row["measurement"])], abs=1e-6
        )


def test_raw_means_of_both_positions_are_logged(recorded):
    run, _, temporal, _ = recorded
    for unit in run.report["units"]:
        for position in (0, 1):
            for key in ("gx_dph", "ay_g", "temperature_c"):
                logged = _series(temporal[f"/units/{unit['slot']}/raw/p{position}/{key}"])
                expected = [m["raw"][position][key] for m in unit["measurements"]]
                assert [v for _, v in logged] == pytest.approx(expected, rel=1e-12)


def test_one_hertz_samples_are_logged_per_result_and_position(recorded):
    run, _, temporal, _ = recorded
    (slot, result_id, position), samples = next(iter(run.samples.items()))
    rows = temporal[f"/units/{slot}/samples/result_{result_id}/p{position}/gy_dph"]
    logged = _series(rows, "sample")
    assert [i for i, _ in logged] == list(range(len(samples)))
    assert [v for _, v in logged] == pytest.approx([s["gy_dph"] for s in samples], rel=1e-12)
    assert sum(
        p.startswith(f"/units/{slot}/samples/") and p.endswith("/ax_g") for p in temporal
    ) == sum(key[0] == slot for key in run.samples)


def test_attitudes_are_the_reports_angles_as_rotations(recorded):
    run, _, temporal, static = recorded
    for unit in run.report["units"]:
        for name in ("truth", "measured"):
            rows = sorted(
                temporal[f"/world/unit_{unit['slot']}/{name}"], key=lambda r: r["measurement"]
            )
            records = [m for m in unit["measurements"] if m[name]["azimuth_deg"] is not None]
            assert len(rows) == len(records)
            for row, m in zip(rows, records, strict=True):
                expected = Rotation.from_euler("ZYX", [m[name][k] for k in ANGLES], degrees=True)
                logged = Rotation.from_quat(row["Transform3D:quaternion"][0])
                assert (logged.inv() * expected).magnitude() < 1e-6  # stored as float32
        assert static[f"/world/unit_{unit['slot']}/measured"][0]["Arrows3D:vectors"]
    table_moves = [args[1] for name, args in run.calls if name == "table_moved"]
    rows = sorted(temporal["/world/table"], key=lambda r: r["bench_time"])
    assert len(rows) == len(table_moves)
    for row, table in zip(rows, table_moves, strict=True):
        angles = [table["azimuth_deg"] + NORTH_OFFSET_DEG, table["pitch_deg"], table["roll_deg"]]
        expected = Rotation.from_euler("ZYX", angles, degrees=True)
        assert (
            Rotation.from_quat(row["Transform3D:quaternion"][0]).inv() * expected
        ).magnitude() < 1e-6


def _log(temporal, path) -> list[tuple[str, str]]:
    return [(row["TextLog:level"][0], row["TextLog:text"][0]) for row in temporal[path]]


def test_protocol_events_states_and_checks_are_in_the_text_log(recorded):
    run, _, temporal, _ = recorded
    log = _log(temporal, "/units/1/log")
    assert ("WARN", HOSTILE_NAK) in log
    assert any(level == "ERROR" and "boot id changed" in text for level, text in log)
    states = [name for name, args in run.calls if name == "unit_state" and args[1] == 1]
    assert sum(text.startswith("state ") for _, text in log) == len(states)
    levels = {
        c["name"]: lvl
        for lvl, text in log
        for c in run.report["units"][1]["checks"]
        if text.startswith(f"check {c['name']}:")
    }
    assert levels == {
        "azimuth_rms": "WARN",
        "azimuth_max_abs": "ERROR",
        "motion_flag": "DEBUG",
        "self_test": "CRITICAL",
        "tilt_alarm": "INFO",
    }
    assert any("ERROR" in text for _, text in _log(temporal, "/run/log"))  # the run verdict


def test_check_values_and_limits_are_scalars(recorded):
    run, _, temporal, _ = recorded
    for check in run.report["units"][1]["checks"]:
        path = f"/units/1/checks/{check['name']}"
        if isinstance(check["value"], float):
            assert temporal[f"{path}/value"][0]["Scalars:scalars"] == [check["value"]]
            assert temporal[f"{path}/limit"][0]["Scalars:scalars"] == [check["limit"]]
        else:
            assert f"{path}/value" not in temporal


def test_progress_follows_the_state_events(recorded):
    run, _, temporal, _ = recorded
    expected = [args[3] for name, args in run.calls if name == "unit_state" and args[1] == 0]
    logged = [
        row["Scalars:scalars"][0]
        for row in sorted(temporal["/units/0/progress_pct"], key=lambda r: r["bench_time"])
    ]
    assert sorted(logged) == sorted(expected)


def test_recording_is_identified_and_has_a_named_blueprint(recorded):
    from rerun.chunk import RrdReader

    run, path, _, _ = recorded
    reader = RrdReader(path)
    (recording,) = reader.recordings()
    assert (recording.application_id, recording.recording_id) == (
        "northbench",
        run.report["run_id"],
    )
    names = set()
    for blueprint in reader.blueprints():
        for chunk in reader.stream(store=blueprint):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:display_name" in batch.schema.names:
                names.update(
                    n[0] for n in batch.column("ViewBlueprint:display_name").to_pylist() if n
                )
    for slot in (0, 1):
        assert f"Slot {slot}: azimuth error [deg] and predicted ±1σ band, per measurement" in names
    assert any(name.startswith("Attitude, NED") for name in names)
    assert any(name.startswith("Log:") for name in names)


@pytest.mark.skipif(not HAS_CLI, reason="the rerun CLI (rerun_cli) is not installed")
def test_rerun_verifies_the_file(recorded):
    _, path, _, _ = recorded
    result = subprocess.run(
        [sys.executable, "-m", "rerun_cli", "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr


def test_off_mode_writes_nothing_and_never_imports_rerun(tmp_path):
    code = (
        "import sys; from pathlib import Path; from bench.recording import RerunRecorder\n"
        "r = RerunRecorder('20240501T080000Z-3fa2c1', 'off', Path(sys.argv[1]) / 'run.rrd')\n"
        "r.run_started({}); r.measurement(1.0, 0, {'index': 0}); r.run_finished({})\n"
        "print('rerun' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "False"
    assert list(tmp_path.iterdir()) == []


def test_unknown_mode_is_bad_input(tmp_path):
    with pytest.raises(BadInput, match="expected one of"):
        RerunRecorder("20240501T080000Z-3fa2c1", "stream", tmp_path / "run.rrd")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _saving_server(port: int, path: Path) -> list[str]:
    """A headless Rerun gRPC receiver on loopback that writes what it gets to `path`."""
    return [
        sys.executable,
        "-m",
        "rerun_cli",
        "--bind",
        "127.0.0.1",
        "--port",
        str(port),
        "--save",
        str(path),
    ]


def _wait_listening(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


def _stop(process: subprocess.Popen) -> None:
    os.killpg(process.pid, signal.SIGINT)  # the rerun CLI finishes its file on Ctrl-C
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def _short_run():
    run = build_sample()
    cut = next(
        i
        for i, (name, args) in enumerate(run.calls)
        if name == "measurement" and args[2].index == 2
    )
    run.calls = run.calls[: cut + 1] + [c for c in run.calls if c[0] == "run_finished"]
    return run


def _azimuth_errors(path: Path, slot: int = 0) -> list[float]:
    temporal, _ = read_rrd(path)
    return [v for _, v in _series(temporal[f"/units/{slot}/error/azimuth_deg"])]


@pytest.mark.skipif(not HAS_CLI, reason="the rerun CLI (rerun_cli) is not installed")
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiver's file
def test_connect_mode_streams_to_the_viewer_and_keeps_run_rrd(tmp_path):
    port = _free_port()
    server = subprocess.Popen(
        _saving_server(port, tmp_path / "viewer.rrd"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        _wait_listening(port)
        run = _short_run()
        recorder = RerunRecorder(
            run.report["run_id"],
            "connect",
            tmp_path / "run.rrd",
            f"rerun+http://127.0.0.1:{port}/proxy",
        )
        run.drive(recorder)
        time.sleep(0.5)
    finally:
        _stop(server)
    expected = [m["error"]["azimuth_deg"] for m in run.report["units"][0]["measurements"][:3]]
    assert _azimuth_errors(tmp_path / "run.rrd") == pytest.approx(expected)
    assert _azimuth_errors(tmp_path / "viewer.rrd") == pytest.approx(expected)


@pytest.mark.skipif(not HAS_CLI, reason="the rerun CLI (rerun_cli) is not installed")
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiver's file
def test_spawn_mode_starts_a_loopback_viewer_and_keeps_run_rrd(tmp_path, monkeypatch):
    port = _free_port()
    # A viewer needs a display; the saving receiver stands in for it, on the same port.
    monkeypatch.setattr(
        "bench.recording.viewer_command", lambda p: _saving_server(p, tmp_path / "viewer.rrd")
    )
    run = _short_run()
    recorder = RerunRecorder(
        run.report["run_id"], "spawn", tmp_path / "run.rrd", f"rerun+http://127.0.0.1:{port}/proxy"
    )
    assert recorder.viewer is not None
    try:
        run.drive(recorder)
        time.sleep(0.5)
    finally:
        _stop(recorder.viewer)
    expected = [m["error"]["azimuth_deg"] for m in run.report["units"][0]["measurements"][:3]]
    assert _azimuth_errors(tmp_path / "run.rrd") == pytest.approx(expected)
    assert _azimuth_errors(tmp_path / "viewer.rrd") == pytest.approx(expected)


def test_spawn_mode_without_a_viewer_still_records_the_file(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(
        "bench.recording.viewer_command", lambda port: [sys.executable, "-c", "pass"]
    )
    run = _short_run()
    recorder = RerunRecorder(
        run.report["run_id"],
        "spawn",
        tmp_path / "run.rrd",
        f"rerun+http://127.0.0.1:{_free_port()}/proxy",
    )
    run.drive(recorder)
    assert "viewer did not start" in caplog.text
    assert len(_azimuth_errors(tmp_path / "run.rrd")) == 3
