"""Everything a run needs around the sequencer: the run folder, the emulator if asked for,
the links, the table, the outputs, and the guarantee that the table is stopped at the end.

`run_session` is shared by `northbench run` and `northbench calibrate`: both connect the
same way, journal the same way and write the same report; only the work in the middle
differs (a `Work` callable).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import os
import secrets
import shutil
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bench import __version__
from bench.config.loader import load_toml
from bench.config.plan import Plan, load_plan
from bench.config.station import Station, load_station, with_overrides
from bench.config.table_map import TableMap, load_table_map
from bench.drivers.northfinder import RECONNECT_WINDOW_S, NorthFinder, open_unit
from bench.drivers.ratetable import RateTable
from bench.errors import BadInput, BenchError, RunAborted
from bench.run import evaluate
from bench.run import steps as registry
from bench.run.checks import run_verdict
from bench.run.emulated import emulator_for
from bench.run.identity import ScannedSerialGuard, check_scanned_serials, scanned_serials
from bench.run.journal import JOURNAL_NAME, Journal, JournaledState, read_journal
from bench.run.observer import ObserverGroup, RunObserver
from bench.run.outputs import build_observers, write_outputs
from bench.run.preflight import check_plan_fits_table
from bench.run.prompts import AnswerMode, OperatorPrompts, answerer_for
from bench.run.sequencer import Sequencer, UnitSession, utc_now
from bench.run.signals import Interrupted, stop_signals_raise
from bench.run.state import RunState
from bench.safe_names import safe_component

if TYPE_CHECKING:
    from bench.emulator.runner import EmulatorHandle

STAGING = ".staging"
TABLE_MAP_COPY = "table-map.toml"


@dataclass
class RunOptions:
    plan_path: Path
    station_path: Path
    out_dir: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    emulate: bool = False
    profiles: list[Path] = field(default_factory=list)
    units: int = 1
    seed: int = 0
    rerun: str = "file"
    rerun_url: str | None = None
    db_url: str | None = None
    resume: Path | None = None
    progress: bool = True
    # Wall seconds a unit's lost port (or a silent unit) gets to come back.
    reconnect_s: float = RECONNECT_WINDOW_S
    # A running in-process emulator to use instead of starting one (calibrate --verify).
    emulator: EmulatorHandle | None = None
    # The serials the operator scanned, one per slot ("" for none); empty: none at all.
    serials: list[str] = field(default_factory=list)
    operator: str | None = None
    # Who answers the operator prompts (bench.run.prompts).
    answers: AnswerMode = "terminal"

    @property
    def results_db(self) -> str | Path:
        """The results database: --db, else the SQLite file in the reports folder."""
        return self.db_url or self.out_dir / "results.sqlite"


def new_run_id() -> str:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return f"{stamp}-{secrets.token_hex(3)}"


def git_commit() -> str | None:
    """The bench's own commit, when it runs from a checkout; None when installed elsewhere."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _report_header(
    run_id: str,
    command: str,
    station: Station,
    table_map: TableMap,
    plan: Plan,
    options: RunOptions,
) -> dict[str, Any]:
    return {
        "run_id": run_id,
        "command": command,
        "started": utc_now(),
        "bench": {"version": __version__, "git_commit": git_commit()},
        "station": {
            "name": station.name,
            "path": str(options.station_path),
            "latitude_deg": station.latitude_deg,
            "time_scale": station.time_scale,
            "table": {
                "url": station.table.url,
                "device_id": station.table.device_id,
                "map": str(station.table.map),
                "north_offset_deg": station.table.north_offset_deg,
                "axes": list(table_map.axes.names),
                # Outer to inner: the chain the truth was composed in.
                "gimbal": [
                    {"axis": axis, "sense": sense}
                    for axis, sense in table_map.axes.gimbal_chain
                    if table_map.has_axis(axis)
                ],
            },
            "units": [unit.model_dump() for unit in station.units],
        },
        "plan": {
            "name": plan.name,
            "path": str(options.plan_path),
            "sha256": plan.sha256,
            "limits": plan.limits.model_dump(),
            "decision": plan.decision.model_dump(),
            "steps": list(plan.steps),
            "sample_s": plan.sample_s,
            "repeats": plan.repeats,
        },
        "emulator": (
            {
                "profiles": [str(p) for p in options.profiles],
                "units": options.units,
                "seed": options.seed,
            }
            if options.emulate
            else None
        ),
        "operator": options.operator,
        "scanned_serials": options.serials or None,
    }


@dataclass
class Bench:
    """What the work of a command gets: the sequencer with its table and units, and the run."""

    sequencer: Sequencer
    station: Station
    plan: Plan
    run_dir: Path


Work = Callable[[Bench], None]


@dataclass
class _Inputs:
    """What a run stands on, read and checked before anything is connected."""

    options: RunOptions
    resume_state: RunState | None
    plan: Plan
    station: Station
    table_map: TableMap
    scanned: list[str]


@dataclass
class _Connected:
    """A run under way: its folder, journal, table, links and, once set up, its sequencer.
    Each part is here as soon as it exists, so that what ends the run closes just those."""

    run_id: str
    staging: Path
    table: RateTable
    journal: Journal
    state: RunState
    facts: JournaledState
    started_wall: float
    drivers: list[NorthFinder] = field(default_factory=list)
    observer: RunObserver = field(default_factory=RunObserver)
    sequencer: Sequencer | None = None


def run_session(command: str, options: RunOptions, work: Work) -> tuple[dict[str, Any], Path]:
    """Connect, identify, journal, do `work`, judge, write every output; the table always stops.

    Returns the report and the run folder. Exceptions that end the run early are recorded
    (verdict error, partial report written) and re-raised for the exit code.
    """
    started_wall = time.monotonic()
    inputs = _read_inputs(options)
    options = inputs.options
    with (
        stop_signals_raise() as signals,
        emulator_for(options, inputs.station, inputs.table_map) as station,
    ):
        inputs = dataclasses.replace(inputs, station=station)
        run = _open_run(inputs, signals, started_wall)
        failure: BaseException | None = None
        try:
            _set_up(command, inputs, run)
            _work_and_judge(inputs, run, work)
        except BaseException as exc:
            failure = exc
        finally:
            signals.defer()
            stopped = _stop_table(run.table)
        _end(run, stopped, failure)
        return _write(options, run, failure)


def _read_inputs(options: RunOptions) -> _Inputs:
    """The resumed run's journal (if any), the plan, the station, the table map, the scanned
    serials: bad input is found here, before anything is connected."""
    resume_state: RunState | None = None
    if options.resume is not None:
        resume_state = RunState()
        for number, entry in enumerate(read_journal(options.resume), start=1):
            try:
                resume_state.apply(entry)
            except (ValueError, KeyError) as exc:  # edited, or written by another version
                what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
                raise BadInput(f"{options.resume / JOURNAL_NAME}: line {number}: {what}") from None
        options = _resume_options(options, resume_state)
    plan = load_plan(options.plan_path)
    station = resolved_station(options)
    if resume_state is not None and resume_state.header["plan"]["sha256"] != plan.sha256:
        raise BadInput(f"{options.plan_path}: plan changed since the run started (sha256)")
    # The emulator, if any, stands on the same map: it is read once, for both.
    table_map = load_table_map(station.table.map)
    check_plan_fits_table(plan, options.plan_path, table_map)
    scanned = scanned_serials(options.serials, station)
    return _Inputs(options, resume_state, plan, station, table_map, scanned)


def _open_run(inputs: _Inputs, signals: Any, started_wall: float) -> _Connected:
    """The run folder, its journal and the table's client (not yet connected)."""
    options, station, resume_state = inputs.options, inputs.station, inputs.resume_state
    run_id = resume_state.header["run_id"] if resume_state else new_run_id()
    staging = options.resume or options.out_dir / STAGING / run_id
    _make_run_dir(staging)
    table = RateTable(
        station.table.url,
        inputs.table_map,
        device_id=station.table.device_id,
        time_scale=station.time_scale,
    )
    journal = Journal(staging)
    state = resume_state or RunState()
    facts = JournaledState(journal, state, hold=signals.held)
    return _Connected(run_id, staging, table, journal, state, facts, started_wall)


def _set_up(command: str, inputs: _Inputs, run: _Connected) -> None:
    """Table and links connected, the header journalled, the observers, the sequencer."""
    options, station = inputs.options, inputs.station
    run.table.connect()
    for unit in station.units:  # one by one: those opened are closed if one fails
        run.drivers.append(
            open_unit(
                unit.port,
                unit.baudrate,
                slot=unit.slot,
                time_scale=station.time_scale,
                capture_dir=run.staging,
                reconnect_s=options.reconnect_s,
                reconnect_port=unit.reconnect_port,
            )
        )
    if inputs.resume_state is None:
        # The copies first: a journal with a header is a run that can be resumed.
        shutil.copyfile(options.plan_path, run.staging / "plan.toml")
        shutil.copyfile(options.station_path, run.staging / "station.toml")
        shutil.copyfile(station.table.map, run.staging / TABLE_MAP_COPY)
        header = _report_header(
            run.run_id, command, station, inputs.table_map, inputs.plan, options
        )
        run.facts.record(
            "header",
            header=header,
            units=[{"slot": u.slot, "port": u.port} for u in station.units],
        )
    # The operator station follows (and can interrupt) the process running the run.
    run.facts.record("process", pid=os.getpid(), started=utc_now())
    serial_guard = ScannedSerialGuard(inputs.scanned)
    expected = registry.expected_measurements(inputs.plan, inputs.plan.steps, len(station.units))
    run.observer = ObserverGroup(
        [serial_guard, *build_observers(options, run.run_id, run.staging, expected)]
    )
    run.sequencer = _sequencer(inputs, run)
    serial_guard.sequencer = run.sequencer


def _sequencer(inputs: _Inputs, run: _Connected) -> Sequencer:
    """The units' sessions (their drivers telling the observers what they see) and the
    sequencer that drives them."""
    station, table_map, observer = inputs.station, inputs.table_map, run.observer
    sessions = [
        UnitSession(
            unit.slot,
            driver,
            evaluate.Geometry(
                station.table.north_offset_deg, unit.slot_offset_deg, table_map.axes.gimbal_chain
            ),
            unit.seating_sigma_deg,
        )
        for unit, driver in zip(station.units, run.drivers, strict=True)
    ]
    for session in sessions:
        session.driver.notify = lambda level, text, slot=session.slot: observer.protocol_event(
            time.monotonic() - run.started_wall, slot, level, text
        )
        session.driver.on_state = lambda state_name, pct, slot=session.slot: observer.unit_state(
            time.monotonic() - run.started_wall, slot, state_name, pct
        )
    return Sequencer(
        plan=inputs.plan,
        table=run.table,
        sessions=sessions,
        facts=run.facts,
        observer=observer,
        spec=inputs.plan.unit_spec,
        latitude_deg=station.latitude_deg,
        time_scale=station.time_scale,
        power_control=table_map.coils is not None,
        started=run.started_wall,
    )


def _work_and_judge(inputs: _Inputs, run: _Connected, work: Work) -> None:
    """The operator's prompts around the command's `work`, then every unit judged."""
    sequencer = run.sequencer
    assert sequencer is not None
    station, plan = inputs.station, inputs.plan
    prompts = OperatorPrompts(
        [*station.prompts, *plan.prompts],
        run.facts,
        answerer_for(inputs.options.answers, run.staging, inputs.options.operator),
    )
    run.observer.run_started(run.state.report())
    if inputs.resume_state is not None:
        _replay_measurements(run.state, run.observer)
        sequencer.reestablish_all()
    # Nothing has moved yet: the operator's hands first, then the scanned serials.
    prompts.ask("before_first_move")
    check_scanned_serials(sequencer, inputs.scanned)
    work(Bench(sequencer, station, plan, run.staging))
    sequencer.judge()
    prompts.ask("end")


def _end(run: _Connected, stopped: bool, failure: BaseException | None) -> None:
    """Links and threads closed, a run that ended early judged, the end journalled."""
    # The units' links close first, so that a measurement still running on another
    # thread ends now and cannot write to the journal after its end.
    for driver in run.drivers:
        with contextlib.suppress(Exception):
            driver.close()
    if run.sequencer is not None:
        run.sequencer.close()
    complete = failure is None
    error = None if failure is None else describe_failure(failure)
    record = run.facts.record
    if run.state.header:
        what = "table stopped" if stopped else "table could not be told to stop"
        record("timeline", entry={"t_wall_s": _since(run.started_wall), "slot": None, "what": what})
    if run.sequencer is not None and not complete:
        with contextlib.suppress(Exception):
            run.sequencer.judge(ended_early=error)
    unit_verdicts = [u.verdict for u in run.state.units.values()]
    record(
        "end",
        verdict=run_verdict(unit_verdicts) if complete else "error",
        finished=utc_now(),
        wall_s=_since(run.started_wall),
        error=error,
        complete=complete,
    )
    run.journal.close()
    run.table.close()


def _write(
    options: RunOptions, run: _Connected, failure: BaseException | None
) -> tuple[dict[str, Any], Path]:
    """The final folder and every output; the failure that ended the run raised after."""
    if not run.state.header:
        # Nothing was started (the table or a port could not be opened): no report.
        shutil.rmtree(run.staging, ignore_errors=True)
        raise failure if failure is not None else RunAborted("run did not start")
    run_dir = run.staging
    if options.resume is None:
        run_dir = _final_run_dir(options.out_dir, run.staging, run.state)
    report = run.state.report()
    write_outputs(report, run_dir, run.observer)
    if failure is not None:
        if isinstance(failure, KeyboardInterrupt):
            raise Interrupted("interrupted") from None
        raise failure
    return report, run_dir


def _stop_table(table: RateTable) -> bool:
    """STOP, whatever happened before; False if the table could not be told."""
    try:
        return table.stop()
    except Exception:  # stop() itself never raises; a broken client must not either
        return False


def _since(started_wall: float) -> float:
    return round(time.monotonic() - started_wall, 3)


def resolved_station(options: RunOptions) -> Station:
    """The station file (a resumed run's copy) with the command-line overrides applied."""
    station = (
        _station_of_run(options.resume)
        if options.resume is not None
        else load_station(options.station_path)
    )
    return with_overrides(station, **options.overrides) if options.overrides else station


def _station_of_run(run_dir: Path) -> Station:
    """The station copied into a run folder, with the table map copied beside it: the copy's
    own map path may be relative to where the station file was."""
    station = load_toml(run_dir / "station.toml", Station)
    return station.with_map(run_dir / TABLE_MAP_COPY)


def _resume_options(options: RunOptions, state: RunState) -> RunOptions:
    """A resumed run uses the plan and station copied into its folder, with the values the run
    stood on (the command line's overrides of the time are not in the copy; today's command
    line still wins), its emulator and its results database."""
    run_dir = options.resume
    assert run_dir is not None
    emulator = state.header.get("emulator")
    station = state.header["station"]
    recorded: dict[str, Any] = {
        "latitude": station["latitude_deg"],
        "north_offset": station["table"]["north_offset_deg"],
        "time_scale": station["time_scale"],
    }
    if emulator is None:  # an emulator gets new endpoints: they are filled in at its start
        recorded["instruments"] = [unit["port"] for unit in station["units"]]
        recorded["table"] = station["table"]["url"]
    return dataclasses.replace(
        options,
        plan_path=run_dir / "plan.toml",
        station_path=run_dir / "station.toml",
        overrides={**recorded, **options.overrides},
        # reports/<serial>/<run-id>: the database beside it is the run's own.
        out_dir=run_dir.resolve().parents[1],
        emulate=options.emulate or emulator is not None,
        profiles=options.profiles or [Path(p) for p in (emulator or {}).get("profiles", [])],
        units=(emulator or {}).get("units", options.units),
        serials=options.serials or state.header.get("scanned_serials") or [],
        operator=options.operator or state.header.get("operator"),
    )


def _final_run_dir(out_dir: Path, staging: Path, state: RunState) -> Path:
    """reports/<serial of the first unit>/<run-id>; the serial is made safe as a path part."""
    first = state.units[min(state.units)] if state.units else None
    serial = first.serial if first is not None and first.serial else "unidentified"
    final = out_dir / safe_component(serial) / state.header["run_id"]
    final.parent.mkdir(parents=True, exist_ok=True)
    staging.replace(final)
    return final


def describe_failure(failure: BaseException) -> str:
    """The bench's own errors are already sentences; anything else is named by its type."""
    if isinstance(failure, BenchError):
        return str(failure)
    return f"{type(failure).__name__}: {failure}"


def _replay_measurements(state: RunState, observer: RunObserver) -> None:
    """A resumed run's outputs start from what was measured before: the recording, the
    database (rows are idempotent) and the progress bar see every stored measurement."""
    for unit in state.units.values():
        for record in unit.measurements:
            observer.measurement(0.0, unit.slot, record)


def _make_run_dir(run_dir: Path) -> None:
    """The run folder, and proof that it takes files: an unwritable --out is bad input."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".writable"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise BadInput(f"--out: cannot write {run_dir}: {exc.strerror or exc}") from None
