"""A unit's serial port as the bench holds it: locked against other programs, captured,
and opened again on demand when a USB adapter comes back."""

from __future__ import annotations

import fcntl
import os
import threading
from pathlib import Path

from protocol.capture import CaptureWriter
from protocol.link import Link, LinkError


class PortOpener:
    """Opens one unit's port with an exclusive lock and the run's capture, again on demand.

    The lock is the one pyserial's `exclusive=True` takes (flock): a second bench, or a
    terminal program that locks, on the same port would steal replies; it gets "busy" instead.
    """

    def __init__(
        self,
        port: str,
        baudrate: int,
        *,
        capture: CaptureWriter,
        alternate: str | None = None,
    ):
        self.port = port
        # Where the adapter may come back instead (a udev name, another hub port): tried
        # whenever the port itself cannot be opened.
        self.alternate = alternate
        self.baudrate = baudrate
        self.capture = capture
        self._lock_fd: int | None = None
        # close() may come from the run's thread while a unit thread is reopening the port.
        self._guard = threading.Lock()
        self._closed = False

    def __call__(self) -> Link:
        with self._guard:
            if self._closed:
                raise LinkError(f"{self.port}: closed by the bench")
            try:
                return self._open(self.port)
            except LinkError:
                if self.alternate is None:
                    raise
                return self._open(self.alternate)

    def _open(self, port: str) -> Link:
        self._release()
        self._lock_fd = self._lock(port)
        try:
            return Link(port, self.baudrate, capture=self.capture)
        except LinkError:
            self._release()
            raise

    @staticmethod
    def _lock(port: str) -> int | None:
        if "://" in port:
            return None  # a network URL: nothing local to lock
        try:
            fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise LinkError(f"cannot open {port}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise LinkError(f"{port} is busy: another program holds it (exclusive lock)") from None
        return fd

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def close(self) -> None:
        """Release the lock and the capture for good: a later call opens nothing."""
        with self._guard:
            self._closed = True
            self._release()
            self.capture.close()


def fresh_capture_path(capture_dir: Path, slot: int) -> Path:
    """capture-slotN.nbcap, or -2, -3... when a resumed run finds the earlier ones."""
    path = capture_dir / f"capture-slot{slot}.nbcap"
    number = 1
    while path.exists():
        number += 1
        path = capture_dir / f"capture-slot{slot}-{number}.nbcap"
    return path
