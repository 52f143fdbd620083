"""The console's progress bar: the plan's whole list as its total, and what a sequential run
that decided early shows at its end."""

from __future__ import annotations

from bench.run.outputs import ConsoleProgress
from tests.db.sample_records import measurement

RECORD = measurement(0, "NF-0001", truth_azimuth=10.0, measured_azimuth=10.01)


def progress_after(measured: int, total: int, *, complete: bool) -> ConsoleProgress:
    progress = ConsoleProgress(total)
    for _ in range(measured):
        progress.measurement(0.0, 0, RECORD)
    progress.run_finished({"complete": complete})
    return progress


def test_a_run_decided_early_ends_its_bar_full():
    progress = progress_after(10, 22, complete=True)
    assert (progress.bar.n, progress.bar.total) == (10, 10)


def test_an_interrupted_run_keeps_the_plans_total():
    progress = progress_after(10, 22, complete=False)
    assert (progress.bar.n, progress.bar.total) == (10, 22)


def test_a_run_that_measured_its_whole_list_is_untouched():
    progress = progress_after(22, 22, complete=True)
    assert (progress.bar.n, progress.bar.total) == (22, 22)
