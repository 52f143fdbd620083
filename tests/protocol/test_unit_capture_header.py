"""The capture a run keeps of a unit's port says at which baud rate the line ran, so that
`northbench decode` replays the A.2 stale-frame timeouts at that rate, not at the default."""

from __future__ import annotations

from pathlib import Path

from pty_unit import PtyUnit

from bench.drivers.northfinder import open_unit
from protocol.capture import read_capture
from protocol.decode import replay_capture

STATION_BAUD = 9600  # not the default 115200, so a header without it would show


def test_the_capture_header_holds_the_port_and_its_baud_rate(tmp_path: Path) -> None:
    unit = PtyUnit()
    try:
        driver = open_unit(unit.path, STATION_BAUD, slot=0, time_scale=1.0, capture_dir=tmp_path)
        driver.identify()
        driver.close()
    finally:
        unit.close()
    [path] = tmp_path.glob("*.nbcap")
    capture = read_capture(path)
    assert (capture.header["url"], capture.header["baudrate"]) == (unit.path, STATION_BAUD)
    _, decoders = replay_capture(capture, flush=True)
    assert all(d.baudrate == STATION_BAUD for d in decoders.values())
