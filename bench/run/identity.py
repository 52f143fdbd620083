"""The serials the operator scanned, checked against what the units say they are.

A scanned serial (`--serial`, once per slot, empty for none) must equal the unit's own
GET_INFO serial. The check is made before the table first moves; a unit that does not
answer yet (not powered, or powered off after its idle time) is checked as soon as it
answers at its power-on. A mismatch is not the unit's
verdict (it was never measured): the run stops, the report names both serials, exit code 3.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from bench.config.station import Station
from bench.errors import BadInput, RunAborted
from bench.instruments import UnitLost
from bench.run.observer import RunObserver
from bench.run.sequencer import Sequencer
from bench.safe_names import printable
from protocol.messages import SERIAL_SIZE


def serial_problem(serial: str) -> str | None:
    """Why a scanned serial cannot be a unit's (None: it can): the ICD's 16 printable bytes."""
    if serial != printable(serial) or len(serial.encode("utf-8")) > SERIAL_SIZE:
        return f"at most {SERIAL_SIZE} printable characters"
    return None


def scanned_serials(serials: Sequence[str], station: Station) -> dict[int, str]:
    """`--serial`, once per slot in slot order, as {slot: serial}; "" checks nothing."""
    if not serials:
        return {}
    if len(serials) != len(station.units):
        raise BadInput(
            f"--serial: given {len(serials)} times for {len(station.units)} unit slot(s), "
            f"one per slot (value: {list(serials)!r})"
        )
    for serial in serials:
        problem = serial_problem(serial)
        if problem:
            raise BadInput(f"--serial: {problem} (value: {serial!r})")
    return {unit.slot: serial for unit, serial in zip(station.units, serials, strict=True)}


class SerialMismatch(RunAborted):
    """The unit on a slot is not the one the operator scanned."""


def check_scanned_serials(sequencer: Sequencer, scanned: Mapping[int, str]) -> None:
    """GET_INFO of every powered unit with a scanned serial that the run has not identified."""
    for session in sequencer.sessions:
        expected = scanned.get(session.slot)
        if not expected or sequencer.unit(session.slot).serial:
            continue  # nothing scanned, or identified already (a resumed run)
        if sequencer.power_control and not sequencer.table.unit_power(session.slot):
            continue  # not powered yet: ScannedSerialGuard checks it at its power-on
        try:
            actual = session.driver.identify().serial
        except UnitLost:
            continue  # asleep after its idle time: power-on cycles its power, the guard checks
        compare_serial(sequencer, session.slot, expected, actual)


def compare_serial(sequencer: Sequencer, slot: int, expected: str, actual: str) -> None:
    if actual == expected:
        return
    detail = f"scanned {printable(expected)!r}, the unit answers {printable(actual)!r}"
    sequencer.unit_event(slot, "serial_mismatch", detail, "error")
    raise SerialMismatch(f"slot {slot}: serial mismatch: {detail}; the run stopped there")


class ScannedSerialGuard(RunObserver):
    """At power-on (HELLO, then GET_INFO): the unit must be the one scanned for its slot.
    `sequencer` is set once the run has one."""

    def __init__(self, scanned: Mapping[int, str]):
        self.scanned = dict(scanned)
        self.sequencer: Sequencer | None = None

    def unit_identified(self, t_s: float, slot: int, serial: str, firmware: str) -> None:
        expected = self.scanned.get(slot)
        if expected and self.sequencer is not None:
            compare_serial(self.sequencer, slot, expected, serial)
