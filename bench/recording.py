"""The Rerun recording of a run: what the bench saw, on two timelines, ready for the viewer.

`RerunRecorder` is a `RunObserver`: the run calls its hooks as things happen and it logs them.
Every mode except "off" writes `run.rrd` beside report.json, so a run watched live can still
be opened later; "spawn" and "connect" stream to a viewer as well (one recording, two sinks).

Timelines: `bench_time` (wall seconds since the run started, as the hooks give them) and
`measurement` (the measurement's index, so repeated orientations line up whatever they cost
in time). The 1 Hz samples behind a RAW mean live on a third one, `sample` (the sample's
number within its position), under one entity per result, so traces of different results
can be overlaid.

World frame is NED (x north, y east, z down); attitudes are 3-2-1 Euler angles in degrees.
rerun-sdk is imported only when a recorder is made: it costs about a second at start-up.
"""

from __future__ import annotations

import logging
import math
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, get_args
from urllib.parse import urlsplit

from bench.errors import BadInput
from bench.run.checks import Check
from bench.run.observer import Record, RunObserver
from bench.run.records import MeasurementRecord, UnitRecord
from protocol.messages import SENSOR_CHANNELS

Mode = Literal["file", "spawn", "connect", "off"]
MODES: tuple[str, ...] = get_args(Mode)
APPLICATION_ID = "northbench"
DEFAULT_VIEWER_PORT = 9876
DEFAULT_VIEWER_URL = f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy"
VIEWER_START_TIMEOUT_S = 15.0
# A viewer that went away must not hold the end of a run for long; the file sink is local.
FLUSH_TIMEOUT_S = 10.0

ANGLES = ("azimuth_deg", "pitch_deg", "roll_deg")
RAW_FIELDS = (*SENSOR_CHANNELS, "temperature_c")
AXIS_COLOURS = [(220, 50, 47), (40, 170, 70), (38, 110, 220)]  # x red, y green, z blue
TRUTH_COLOUR = (150, 150, 150)
ERROR_COLOUR = (31, 95, 191)
BAND_COLOUR = (140, 150, 160)
LOG_LEVELS = {"info": "INFO", "warn": "WARN", "warning": "WARN", "error": "ERROR"}
CHECK_LEVELS = {
    "pass": "INFO",
    "skipped": "DEBUG",
    "marginal": "WARN",
    "fail": "ERROR",
    "error": "CRITICAL",
}

logger = logging.getLogger(__name__)


def quaternion_xyzw(
    azimuth_deg: float, pitch_deg: float, roll_deg: float
) -> tuple[float, float, float, float]:
    """The rotation body -> NED of 3-2-1 Euler angles (yaw, then pitch, then roll), x y z w.

    The product of the half-angle quaternions about z (yaw), y (pitch) and x (roll), in that
    order; w >= 0 so equal rotations give equal quaternions.
    """
    cy, sy = math.cos(math.radians(azimuth_deg) / 2), math.sin(math.radians(azimuth_deg) / 2)
    cp, sp = math.cos(math.radians(pitch_deg) / 2), math.sin(math.radians(pitch_deg) / 2)
    cr, sr = math.cos(math.radians(roll_deg) / 2), math.sin(math.radians(roll_deg) / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    sign = -1.0 if w < 0 else 1.0
    return (sign * x, sign * y, sign * z, sign * w)


def viewer_command(port: int) -> list[str]:
    """The Rerun viewer, serving its gRPC proxy on the loopback interface only."""
    return [sys.executable, "-m", "rerun_cli", "--bind", "127.0.0.1", "--port", str(port)]


class RerunRecorder(RunObserver):
    """Logs a run into one Rerun recording (application `northbench`, id = the run id).

    mode "file" writes `path` only; "spawn" starts a viewer on 127.0.0.1 (port from `url`,
    default 9876) unless one listens there already; "connect" streams to the viewer at `url`
    (default `rerun+http://127.0.0.1:9876/proxy`); both also write `path`. "off" does nothing
    and imports nothing. A viewer that cannot be reached costs a warning, never the run.
    """

    def __init__(
        self,
        run_id: str,
        mode: Mode = "file",
        path: Path | None = None,
        url: str | None = None,
    ):
        if mode not in MODES:
            raise BadInput(f"--rerun {mode!r}: expected one of {', '.join(MODES)}")
        if mode != "off" and path is None:
            raise ValueError("a recording needs the path of its run.rrd")
        self.run_id = run_id
        self.mode = mode
        self.path = Path(path) if path is not None else None
        self.url = url
        self.viewer: subprocess.Popen[bytes] | None = None
        self._now = 0.0
        self._north_offset_deg = 0.0
        self._slots: set[int] = set()
        self._styled: set[str] = set()
        self._rec: Any = None if mode == "off" else self._open()

    # -- sinks ---------------------------------------------------------------------------

    def _open(self) -> Any:
        import rerun as rr

        rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.run_id)
        assert self.path is not None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.mode == "spawn":
            url = self._spawn_viewer()
        else:
            url = (self.url or DEFAULT_VIEWER_URL) if self.mode == "connect" else None
        if url is None:
            rec.save(self.path)
        else:
            rec.set_sinks(rr.GrpcSink(url), rr.FileSink(self.path))
        rec.send_recording_name(f"northbench run {self.run_id}")
        rec.log("world", rr.ViewCoordinates.FRD, static=True)
        rec.log(
            "world/north",
            rr.Arrows3D(vectors=[[1.6, 0, 0]], colors=[(255, 255, 255)], labels=["true north"]),
            static=True,
        )
        self._log_frame_axes(rec, "world/table", 1.2, AXIS_COLOURS, ["x", "y", "z (down)"])
        return rec

    def _spawn_viewer(self) -> str | None:
        """The viewer's URL once it listens, or None (after a warning) if it never does."""
        port = urlsplit(self.url).port if self.url else None
        port = port or DEFAULT_VIEWER_PORT
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        if _listening(port):
            return url
        self.viewer = subprocess.Popen(
            viewer_command(port),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # the viewer outlives the run, and Ctrl-C of the run
        )
        deadline = time.monotonic() + VIEWER_START_TIMEOUT_S
        while not _listening(port):
            if self.viewer.poll() is not None or time.monotonic() > deadline:
                logger.warning("the Rerun viewer did not start; recording to %s only", self.path)
                return None
            time.sleep(0.1)
        return url

    def close(self) -> None:
        """Flush and close the sinks; run.rrd gets its footer. Safe to call twice."""
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:  # a viewer that is gone; the file sink is flushed anyway
            logger.warning("Rerun flush: %s", exc)
        rec.disconnect()

    # -- hooks ---------------------------------------------------------------------------

    def run_started(self, header: Record) -> None:
        if self._rec is None:
            return
        station = header.get("station") or {}
        self._north_offset_deg = float((station.get("table") or {}).get("north_offset_deg", 0.0))
        slots = sorted({int(unit["slot"]) for unit in station.get("units", [])})
        for slot in slots:
            self._ensure_slot(slot)
        self._rec.send_blueprint(blueprint(slots), make_active=True, make_default=True)
        plan = (header.get("plan") or {}).get("name", "?")
        self._text(0.0, None, None, f"run {self.run_id} started, plan {plan}", "INFO")

    def table_moved(self, t_s: float, table: Record) -> None:
        if self._rec is None:
            return
        import rerun as rr

        self._at(t_s)
        azimuth, pitch, roll = (table.get(key) for key in ANGLES)
        if None in (azimuth, pitch, roll):
            return
        true_azimuth = azimuth + self._north_offset_deg
        rotation = rr.Quaternion(xyzw=quaternion_xyzw(true_azimuth, pitch, roll))
        self._rec.log("world/table", rr.Transform3D(rotation=rotation))
        for key, value in zip(ANGLES, (azimuth, pitch, roll), strict=True):
            self._rec.log(f"table/{key}", rr.Scalars(value))

    def unit_identified(self, t_s: float, slot: int, serial: str, firmware: str) -> None:
        self._text(t_s, slot, None, f"identified: serial {serial!r}, firmware {firmware!r}", "INFO")

    def unit_state(self, t_s: float, slot: int, state: str, progress_pct: int) -> None:
        if self._rec is None:
            return
        import rerun as rr

        self._ensure_slot(slot)
        self._text(t_s, slot, None, f"state {state} ({progress_pct} %)", "DEBUG")
        self._rec.log(f"units/{slot}/progress_pct", rr.Scalars(progress_pct))

    def protocol_event(self, t_s: float, slot: int, level: str, text: str) -> None:
        self._text(t_s, slot, None, text, LOG_LEVELS.get(level.lower(), "INFO"))

    def measurement(self, t_s: float, slot: int, record: MeasurementRecord) -> None:
        if self._rec is None:
            return
        import rerun as rr

        self._ensure_slot(slot)
        index = record.index
        self._at(t_s, index)
        rec, base = self._rec, f"units/{slot}"
        for key in ANGLES:
            if record.error[key] is not None:
                rec.log(f"{base}/error/{key}", rr.Scalars(record.error[key]))
        mean, sigma = record.predicted["mean_deg"], record.predicted["sigma_deg"]
        if mean is not None and sigma is not None:
            rec.log(f"{base}/predicted/mean_deg", rr.Scalars(mean))
            rec.log(f"{base}/predicted/upper_deg", rr.Scalars(mean + sigma))
            rec.log(f"{base}/predicted/lower_deg", rr.Scalars(mean - sigma))
        for position, raw in enumerate(record.raw or []):
            for key in RAW_FIELDS:
                rec.log(f"{base}/raw/p{position}/{key}", rr.Scalars(raw[key]))
        for name, attitude in (("truth", record.truth), ("measured", record.measured)):
            angles = [attitude[key] for key in ANGLES]
            if None not in angles:
                rotation = rr.Quaternion(xyzw=quaternion_xyzw(*angles))
                rec.log(f"world/unit_{slot}/{name}", rr.Transform3D(rotation=rotation))
        level = "INFO" if "VALID" in record.measured["flags"] else "WARN"
        self._text(t_s, slot, index, _measurement_line(record), level)

    def samples(self, slot: int, result_id: int, position: int, samples: Sequence[Record]) -> None:
        if self._rec is None or not samples:
            return
        import rerun as rr

        numbers = list(range(len(samples)))
        base = f"units/{slot}/samples/result_{result_id}/p{position}"
        for key in SENSOR_CHANNELS:
            path = f"{base}/{key}"
            if path not in self._styled:  # a series' name is static: logged once
                self._styled.add(path)
                name = f"result {result_id} position {position} {key}"
                self._rec.log(path, rr.SeriesLines(names=name), static=True)
            self._rec.send_columns(
                path,
                indexes=[rr.TimeColumn("sample", sequence=numbers)],
                columns=rr.Scalars.columns(scalars=[float(s[key]) for s in samples]),
            )

    def unit_finished(self, slot: int, unit: UnitRecord) -> None:
        if self._rec is None:
            return
        import rerun as rr

        self._at(self._now)
        for check in unit.checks:
            name = rr.escape_entity_path_part(str(check.name))
            for key, number in (("value", check.value), ("limit", check.limit)):
                if isinstance(number, int | float) and not isinstance(number, bool):
                    self._rec.log(f"units/{slot}/checks/{name}/{key}", rr.Scalars(number))
            level = CHECK_LEVELS.get(check.outcome, "INFO")
            self._text(self._now, slot, None, _check_line(check), level)
        level = CHECK_LEVELS.get(unit.verdict, "INFO")
        self._text(self._now, slot, None, f"unit verdict: {unit.verdict.upper()}", level)

    def run_finished(self, report: Record) -> None:
        if self._rec is None:
            return
        t_s = max(self._now, float(report.get("wall_s") or 0.0))
        verdict = str(report.get("verdict", "?"))
        line = f"run finished: {verdict.upper()}"
        if report.get("error"):
            line += f" ({report['error']})"
        self._text(t_s, None, None, line, CHECK_LEVELS.get(verdict, "INFO"))
        self.close()

    # -- helpers -------------------------------------------------------------------------

    def _at(self, t_s: float, index: int | None = None) -> None:
        """Set the time of what follows; the measurement index only where it means something."""
        self._now = max(self._now, t_s)
        self._rec.reset_time()
        self._rec.set_time("bench_time", duration=t_s)
        if index is not None:
            self._rec.set_time("measurement", sequence=index)

    def _text(self, t_s: float, slot: int | None, index: int | None, text: str, level: str) -> None:
        if self._rec is None:
            return
        import rerun as rr

        self._at(t_s, index)
        path = "run/log" if slot is None else f"units/{slot}/log"
        self._rec.log(path, rr.TextLog(text, level=level))

    def _ensure_slot(self, slot: int) -> None:
        """The static parts of a slot: series names and colours, its place in the 3D view."""
        if slot in self._slots:
            return
        import rerun as rr

        self._slots.add(slot)
        rec, base = self._rec, f"units/{slot}"
        for key, name in zip(ANGLES, ("azimuth", "pitch", "roll"), strict=True):
            points = rr.SeriesPoints(
                names=f"{name} error", colors=[ERROR_COLOUR], markers="circle", marker_sizes=4
            )
            rec.log(f"{base}/error/{key}", points, static=True)
        for key, name in (("upper_deg", "+1σ"), ("lower_deg", "−1σ"), ("mean_deg", "mean")):
            line = rr.SeriesLines(names=f"predicted {name}", colors=[BAND_COLOUR], widths=1.5)
            rec.log(f"{base}/predicted/{key}", line, static=True)
        for position in (0, 1):
            for key in RAW_FIELDS:
                line = rr.SeriesLines(names=f"position {position} {key}")
                rec.log(f"{base}/raw/p{position}/{key}", line, static=True)
        rec.log(f"{base}/progress_pct", rr.SeriesLines(names="progress %"), static=True)
        # Side by side east of the table so the frames do not hide each other.
        placement = rr.Transform3D(translation=[0.0, 2.5 * (slot + 1), 0.0])
        rec.log(f"world/unit_{slot}", placement, static=True)
        self._log_frame_axes(rec, f"world/unit_{slot}/truth", 1.0, [TRUTH_COLOUR] * 3, ["", "", ""])
        labels = [f"slot {slot} measured x", "y", "z"]
        self._log_frame_axes(rec, f"world/unit_{slot}/measured", 0.8, AXIS_COLOURS, labels)

    @staticmethod
    def _log_frame_axes(
        rec: Any, path: str, length: float, colours: Sequence[Any], labels: Sequence[str]
    ) -> None:
        import rerun as rr

        vectors = [[length, 0, 0], [0, length, 0], [0, 0, length]]
        arrows = rr.Arrows3D(vectors=vectors, colors=list(colours), labels=list(labels))
        rec.log(path, arrows, static=True)


def blueprint(slots: Sequence[int]) -> Any:
    """The screen a newcomer sees: per-slot plots in tabs on the left, 3D and the log right."""
    import rerun.blueprint as rrb

    tabs = [
        rrb.Grid(
            rrb.TimeSeriesView(
                origin=f"units/{slot}",
                contents=["$origin/error/azimuth_deg", "$origin/predicted/**"],
                name=f"Slot {slot}: azimuth error [deg] and predicted ±1σ band, per measurement",
            ),
            rrb.TimeSeriesView(
                origin=f"units/{slot}",
                contents=["$origin/error/pitch_deg", "$origin/error/roll_deg"],
                name=f"Slot {slot}: pitch and roll error [deg]",
            ),
            rrb.TimeSeriesView(
                origin=f"units/{slot}/raw",
                contents=[f"$origin/p{p}/{k}" for p in (0, 1) for k in ("gx_dph", "gy_dph")],
                name=f"Slot {slot}: raw gyro means, positions 0 and 1 [deg/h]",
            ),
            rrb.TimeSeriesView(
                origin=f"units/{slot}/raw",
                contents=[f"$origin/p{p}/{k}" for p in (0, 1) for k in ("ax_g", "ay_g")],
                name=f"Slot {slot}: raw accelerometer means, positions 0 and 1 [g]",
            ),
            rrb.TimeSeriesView(
                origin=f"units/{slot}/samples",
                name=f"Slot {slot}: 1 Hz samples of each result (timeline 'sample')",
            ),
            rrb.TimeSeriesView(
                origin=f"units/{slot}/checks",
                name=f"Slot {slot}: check values and limits",
            ),
            name=f"Slot {slot}",
        )
        for slot in slots
    ]
    right = rrb.Vertical(
        rrb.Spatial3DView(
            origin="world",
            name="Attitude, NED (x north, y east, z down): table; each slot's truth grey, "
            "measured coloured",
        ),
        rrb.TextLogView(origin="/", name="Log: states, protocol events, NAKs, checks"),
    )
    left = rrb.Tabs(*tabs, name="Per slot") if tabs else rrb.TextLogView(origin="/")
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline="measurement"),
        collapse_panels=False,
    )


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.2)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def _measurement_line(record: MeasurementRecord) -> str:
    commanded = " / ".join(_number(record.orientation[key], 1) for key in ANGLES)
    error = record.error["azimuth_deg"]
    predicted = record.predicted
    flags = " ".join(record.measured["flags"]) or "no flags"
    return (
        f"measurement {record.index} ({record.step}) at {commanded} deg: "
        f"azimuth error {_number(error, 4)} deg, predicted {_number(predicted['mean_deg'], 4)}"
        f" ± {_number(predicted['sigma_deg'], 4)} deg; {flags}"
    )


def _check_line(check: Check) -> str:
    unit = check.unit or ""
    line = (
        f"check {check.name}: {check.outcome.upper()}, value "
        f"{check.value} {unit}, limit {check.comparison} {check.limit} {unit}"
    )
    return f"{line} ({check.detail})" if check.detail else line


def _number(value: Any, decimals: int) -> str:
    return "n/a" if value is None else f"{value:.{decimals}f}"
