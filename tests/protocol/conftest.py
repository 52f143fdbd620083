"""Fixtures of the host link's tests: a tiny unit on a pty, and links opened to it."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from pty_unit import BAUD, PtyUnit, answer

from protocol.device import IncomingCommand
from protocol.link import Link


@pytest.fixture
def pty_unit() -> Iterator[Callable[..., PtyUnit]]:
    """A factory: `pty_unit(handler)` starts a unit; all are stopped after the test."""
    units: list[PtyUnit] = []

    def start(handler: Callable[[PtyUnit, IncomingCommand], None] = answer) -> PtyUnit:
        units.append(PtyUnit(handler))
        return units[-1]

    yield start
    for unit in units:
        unit.close()


@pytest.fixture
def open_link() -> Iterator[Callable[..., Link]]:
    """A factory: `open_link(unit, **options)` opens a link to the unit; all closed after."""
    links: list[Link] = []

    def start(unit: PtyUnit, **options) -> Link:
        links.append(Link(unit.path, baudrate=BAUD, **options))
        return links[-1]

    yield start
    for link in links:
        link.close()
