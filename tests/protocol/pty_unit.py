"""A tiny north finder on the master side of a pty, for the host link's tests.

It is the pty arrangement of a USB-RS422 adapter: the unit reads and writes the master fd,
the link opens the slave's path like any /dev/tty*. Commands go to `handler(unit, command)`,
run on the unit's thread; the default one answers with fixed replies.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable

from protocol import messages as m
from protocol.device import DeviceEndpoint, IncomingCommand

BOOT_ID = 0x1111_0001
BAUD = 921600  # a pty ignores it; it keeps the per-attempt wire allowance small (12 ms)

CANNED: dict[type, m.Packed] = {
    m.GetInfo: m.Info("NF-0007", "3.2.1", 1, 0, m.Capabilities.GET_SAMPLES, BOOT_ID),
    m.GetStatus: m.Status(m.State.READY, 0, m.StatusFlags(0), BOOT_ID, 1000, 10, 31.2, 25.0, 0),
    m.Measure: m.Accepted(1, 106000),
    m.Reset: m.Empty(),
    m.Abort: m.Empty(),
}


def answer(unit: PtyUnit, command: IncomingCommand) -> None:
    """The canned reply; SET_LATITUDE echoes the latitude asked for."""
    if isinstance(command.message, m.SetLatitude):
        unit.endpoint.reply(command, m.Latitude(command.message.latitude_deg))
    else:
        unit.endpoint.reply(command, CANNED[type(command.message)])


class PtyUnit:
    def __init__(self, handler: Callable[[PtyUnit, IncomingCommand], None] = answer):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.handler = handler
        self.endpoint = DeviceEndpoint(self.write)
        self.executed: list[IncomingCommand] = []
        self.received = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty unit", daemon=True)
        self._thread.start()

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def input_pending(self, timeout_s: float) -> bool:
        """Wait until the host has sent more bytes (without reading them)."""
        return bool(select.select([self.master], [], [], timeout_s)[0])

    def hang_up(self) -> None:
        """The adapter is unplugged: the host's side of the pty now reads EIO."""
        self._stop.set()
        os.close(self.master)
        self.master = -1

    def _run(self) -> None:
        while not self._stop.is_set():
            if not select.select([self.master], [], [], 0.02)[0]:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            self.received += data
            for command in self.endpoint.feed(data):
                self.executed.append(command)
                self.handler(self, command)
                if self._stop.is_set():
                    return

    def close(self) -> None:
        self._stop.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2)
        if self.master >= 0:
            os.close(self.master)
        os.close(self.slave)


def until(condition: Callable[[], object], timeout_s: float = 2.0) -> bool:
    """Poll `condition` until it holds (True) or `timeout_s` has passed (False)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True
