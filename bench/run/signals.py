"""SIGINT and SIGTERM during a run: the table is stopped and the partial report written.

The handler turns a signal into an exception in the main thread, so every `finally` of the
run executes, except where that would split a fact between the journal and the state.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

from bench.errors import RunAborted


class Interrupted(RunAborted):
    """SIGINT or SIGTERM: the partial report is written and the run can be resumed."""


class StopSignals:
    """SIGINT and SIGTERM become Interrupted in the main thread, so `finally` blocks run.

    Inside `held()` (a fact going to the journal and to the state, which must not be split)
    a signal waits for the block's end. Once the run is ending (`defer()`: the table told to
    stop, the journal closed, the report written) a signal only notes itself: a second Ctrl-C
    must not cut the partial report short.
    """

    def __init__(self) -> None:
        self.deferred = False
        self.pending: str | None = None
        self._held = 0

    def handler(self, signum: int, _frame: object) -> None:
        self.pending = signal.Signals(signum).name
        if not self.deferred and not self._held:
            self._raise_pending()

    def _raise_pending(self) -> None:
        name, self.pending = self.pending, None
        raise Interrupted(f"interrupted by {name}")

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield  # signals interrupt the main thread only
            return
        self._held += 1
        try:
            yield
        finally:
            self._held -= 1
        if self.pending and not self._held and not self.deferred:
            self._raise_pending()

    def defer(self) -> None:
        self.deferred = True


@contextlib.contextmanager
def stop_signals_raise() -> Iterator[StopSignals]:
    """Install StopSignals' handler for SIGINT and SIGTERM (main thread only) while inside."""
    signals = StopSignals()
    if threading.current_thread() is not threading.main_thread():
        yield signals
        return
    previous = {sig: signal.signal(sig, signals.handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield signals
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
