"""BackgroundObserver: a slow output starts on its own thread and misses nothing."""

from __future__ import annotations

import logging
import threading

import pytest

from bench.run.observer import BackgroundObserver, RunObserver


class Log(RunObserver):
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def run_started(self, header):
        self.calls.append(("run_started", header["run_id"]))

    def unit_state(self, t_s, slot, state, progress_pct):
        self.calls.append(("unit_state", t_s, slot, state, progress_pct))

    def run_finished(self, report):
        self.calls.append(("run_finished", report["verdict"]))


def test_hooks_before_it_starts_are_replayed_in_order_and_the_end_waits_for_it() -> None:
    release = threading.Event()
    log = Log()

    def make() -> RunObserver:
        release.wait(5)
        return log

    observer = BackgroundObserver(make, "a slow output")
    observer.run_started({"run_id": "r1"})
    observer.unit_state(0.5, 0, "BOOT", 0)
    observer.table_moved(0.6, {})  # a hook the output does not implement
    assert log.calls == []
    threading.Timer(0.05, release.set).start()
    observer.unit_state(0.7, 0, "READY", 100)
    observer.run_finished({"verdict": "pass"})
    assert log.calls == [
        ("run_started", "r1"),
        ("unit_state", 0.5, 0, "BOOT", 0),
        ("unit_state", 0.7, 0, "READY", 100),
        ("run_finished", "pass"),
    ]


def test_it_starts_only_once_a_unit_has_spoken() -> None:
    made = threading.Event()

    def make() -> RunObserver:
        made.set()
        return Log()

    observer = BackgroundObserver(make, "a slow output")
    observer.run_started({"run_id": "r1"})
    observer.table_moved(0.1, {})  # the first move comes before the first command to a unit
    assert not made.wait(0.2)
    observer.protocol_event(0.2, 0, "info", "HELLO")
    assert made.wait(5)


def test_an_output_that_cannot_start_costs_a_warning_not_the_run(
    caplog: pytest.LogCaptureFixture,
) -> None:
    def make() -> RunObserver:
        raise OSError("no space left on device")

    observer = BackgroundObserver(make, "the Rerun recording")
    with caplog.at_level(logging.WARNING):
        observer.run_started({"run_id": "r1"})
        observer.run_finished({"verdict": "pass"})  # returns once the start has failed
    assert "the Rerun recording did not start (no space left on device)" in caplog.text
