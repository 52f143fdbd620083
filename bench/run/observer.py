"""What a run tells the outside while it happens.

The sequencer knows nothing about Rerun, the database or the console: it calls these hooks
and each output implements the ones it cares about. Times are wall seconds since the run
started (`bench_time`); angles in degrees; records are those of docs/ARCHITECTURE.md.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from bench.run.records import MeasurementRecord, UnitRecord

# The header and the report are report.json's JSON; a measurement and a unit are records.
Record = Mapping[str, Any]
logger = logging.getLogger(__name__)


class RunObserver:
    """Base class with every hook a no-op, so an output overrides only what it uses."""

    def run_started(self, header: Record) -> None:
        """The report's header: run_id, station, plan, bench version, units' slots."""

    def table_moved(self, t_s: float, table: Record) -> None:
        """The table reached an attitude (read-back azimuth_deg, pitch_deg, roll_deg)."""

    def unit_identified(self, t_s: float, slot: int, serial: str, firmware: str) -> None:
        """A unit answered with its identity (after HELLO / GET_INFO)."""

    def unit_state(self, t_s: float, slot: int, state: str, progress_pct: int) -> None:
        """A STATE event from a unit (BOOT, SPIN_UP, READY, SAMPLING_A, ...)."""

    def protocol_event(self, t_s: float, slot: int, level: str, text: str) -> None:
        """An event, NAK, reboot or link problem worth a line in the log: level info/warn/error."""

    def measurement(self, t_s: float, slot: int, record: MeasurementRecord) -> None:
        """A measurement is complete and evaluated (bench.run.records)."""

    def samples(self, slot: int, result_id: int, position: int, samples: Sequence[Record]) -> None:
        """The 1 Hz samples behind one position's RAW means (GET_SAMPLES)."""

    def unit_finished(self, slot: int, unit: UnitRecord) -> None:
        """A unit's verdict, checks and statistics (its record, the report's unit entry)."""

    def calibrated(self, slot: int, calibration: Record) -> None:
        """A unit's calibration (calibration.json's content), judged by its own checks."""

    def run_finished(self, report: Record) -> None:
        """The whole report, once, at the end (also after an abort)."""


class ObserverGroup(RunObserver):
    """Fans every hook out to several observers, in order, one hook at a time.

    Hooks arrive from the unit threads and the links' reader threads at once; the lock lets
    each output (a database connection, a progress bar) assume a single caller.
    """

    def __init__(self, observers: Sequence[RunObserver]):
        self._observers = list(observers)
        self._lock = threading.RLock()

    def __getattribute__(self, name: str) -> Any:
        if name.startswith("_") or not hasattr(RunObserver, name):
            return object.__getattribute__(self, name)
        observers = object.__getattribute__(self, "_observers")
        lock = object.__getattribute__(self, "_lock")

        def fan_out(*args: Any, **kwargs: Any) -> None:
            with lock:
                for observer in observers:
                    getattr(observer, name)(*args, **kwargs)

        return fan_out


class BackgroundObserver(RunObserver):
    """An output that is slow to start (rerun-sdk takes a second to import), started on a
    thread of its own once the first unit has spoken: by then the run's first command is
    out, and the bench spends the units' power-on waiting, not computing.

    Hooks called before it exists are kept and replayed to it, in order, as soon as it does;
    later ones go straight to it. `run_finished` starts it if nothing did and waits for it,
    so its files are complete when the run ends. An output that cannot start, or fails on
    the replay, costs a warning and that output, never the run (as a Rerun viewer that
    cannot be reached does).
    """

    # The hooks that start it: a unit's (sent after the unit answered) and the run's end.
    STARTED_BY = frozenset(
        {
            "unit_identified",
            "unit_state",
            "protocol_event",
            "measurement",
            "samples",
            "unit_finished",
            "run_finished",
        }
    )

    def __init__(self, make: Callable[[], RunObserver], name: str):
        self._make = make
        self._name = name
        self._lock = threading.Lock()
        self._observer: RunObserver | None = None
        self._pending: list[tuple[str, tuple[Any, ...]]] | None = []
        self._thread: threading.Thread | None = None
        self._started = threading.Event()

    def _start(self) -> None:
        try:
            observer: RunObserver | None = self._make()
        except Exception as exc:
            logger.warning("%s did not start (%s); the run goes on without it", self._name, exc)
            observer = None
        with self._lock:
            pending, self._pending = self._pending or [], None
            try:
                for hook, args in pending:
                    if observer is not None:
                        getattr(observer, hook)(*args)
            except Exception as exc:
                logger.warning("%s failed (%s); the run goes on without it", self._name, exc)
                observer = None
            self._observer = observer
        self._started.set()

    def __getattribute__(self, name: str) -> Any:
        if name.startswith("_") or not hasattr(RunObserver, name):
            return object.__getattribute__(self, name)
        forward = object.__getattribute__(self, "_forward")

        def hook(*args: Any) -> None:
            forward(name, args)

        return hook

    def _forward(self, hook: str, args: tuple[Any, ...]) -> None:
        with self._lock:
            if self._pending is None:  # started (or failed to): straight to it
                if self._observer is not None:
                    getattr(self._observer, hook)(*args)
                return
            self._pending.append((hook, args))
            if self._thread is None and hook in self.STARTED_BY:
                self._thread = threading.Thread(target=self._start, name=self._name, daemon=True)
                self._thread.start()
        if hook == "run_finished":
            self._started.wait()  # it was queued: replayed once this is set
