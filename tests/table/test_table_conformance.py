"""End to end: the real pymodbus server on 127.0.0.1 (and on a pty), driven by the bench's
RateTable driver and by a raw pymodbus client that knows only ICD part B's addresses.

The raw client decodes float32 itself (struct, high word first), independent of the map code.
"""

from __future__ import annotations

import asyncio
import socket
import struct
import threading
import time

import pytest
from pymodbus.client import ModbusTcpClient

from bench.config.table_map import TableMap
from bench.drivers.ratetable import RateTable
from bench.emulator.clock import InstrumentClock
from bench.emulator.table import TableSimulator
from bench.errors import BadInput
from bench.instruments import TableError

pytestmark = pytest.mark.e2e

SCALE = 200.0  # instrument seconds per wall second
SLEW = 20.0
SETTLE = 0.5


@pytest.fixture
def table(default_map: TableMap) -> TableSimulator:
    return TableSimulator.from_map(InstrumentClock(SCALE), default_map)


@pytest.fixture
def url(table, default_map, serve) -> str:
    return serve(table, default_map).url


@pytest.fixture
def driver(url, default_map):
    with RateTable(url, default_map, time_scale=SCALE) as rate_table:
        yield rate_table


@pytest.fixture
def raw(url):
    host, port = url.removeprefix("tcp://").split(":")
    client = ModbusTcpClient(host, port=int(port), timeout=2)
    assert client.connect()
    yield client
    client.close()


def icd_float(words: list[int]) -> float:
    """ICD part B: IEEE-754 float32, high word first."""
    return struct.unpack(">f", struct.pack(">HH", *words))[0]


def icd_words(value: float) -> list[int]:
    return list(struct.unpack(">HH", struct.pack(">f", value)))


def read_icd_inputs(raw: ModbusTcpClient) -> dict[str, float]:
    r = raw.read_input_registers(0, count=11, device_id=1).registers
    return {
        "azimuth": icd_float(r[0:2]),
        "pitch": icd_float(r[2:4]),
        "roll": icd_float(r[4:6]),
        "rate": icd_float(r[6:8]),
        "status": r[8],
        "fault_code": r[9],
        "move_count": r[10],
    }


def test_driver_move_reads_back_the_icd_registers(driver, raw):
    start = time.monotonic()
    attitude = driver.move_to(90.0, pitch=10.0, roll=-5.0)
    elapsed = (time.monotonic() - start) * SCALE
    assert tuple(attitude) == pytest.approx((90.0, 10.0, -5.0), abs=1e-4)
    # 90 deg at 20 deg/s, then 0.5 s in position; polling and round trips add a little.
    least = 90.0 / SLEW + SETTLE
    assert least <= elapsed < least * 1.5 + 0.05 * SCALE
    icd = read_icd_inputs(raw)
    assert (icd["azimuth"], icd["pitch"], icd["roll"]) == pytest.approx(tuple(attitude), abs=1e-6)
    assert icd["status"] & 0b1001 == 0b1001  # IN_POSITION and HOMED
    assert icd["status"] & 0b0110 == 0  # not MOVING, no FAULT
    assert icd["move_count"] == 1
    targets = raw.read_holding_registers(0, count=12, device_id=1).registers
    assert [icd_float(targets[i : i + 2]) for i in (0, 2, 4)] == pytest.approx([90, 10, -5])
    assert targets[10] == 1 and targets[11] == 0  # mode POSITION; command reads 0 once taken
    status = driver.status()
    assert status.in_position and status.homed and not status.moving and status.move_count == 1


def test_raw_icd_client_moves_the_table(raw):
    assert not raw.write_registers(0, icd_words(170.0), device_id=1).isError()
    assert not raw.write_register(10, 1, device_id=1).isError()  # POSITION
    assert not raw.write_register(11, 1, device_id=1).isError()  # GO
    assert raw.read_holding_registers(11, count=1, device_id=1).registers == [0]
    icd = read_icd_inputs(raw)  # 8.5 s of travel: still on the way
    assert icd["status"] & 0b10 and icd["rate"] == pytest.approx(SLEW)
    assert 0.0 < icd["azimuth"] < 170.0 and icd["move_count"] == 0
    deadline = time.monotonic() + 2.0
    while not read_icd_inputs(raw)["status"] & 1 and time.monotonic() < deadline:
        time.sleep(0.001)
    icd = read_icd_inputs(raw)
    assert icd["azimuth"] == pytest.approx(170.0, abs=1e-5) and icd["move_count"] == 1


def test_server_refuses_what_the_map_does_not_have(raw):
    for reply in (
        raw.write_register(12, 1, device_id=1),  # no holding register 12
        raw.read_input_registers(10, count=2, device_id=1),  # input 11 does not exist
        raw.write_coil(1, True, device_id=1),  # only coil 0
        raw.read_discrete_inputs(0, count=1, device_id=1),
    ):
        assert reply.isError() and reply.exception_code == 2  # ILLEGAL DATA ADDRESS
    for address, value in ((10, 7), (11, 9)):  # no mode 7, no command 9
        reply = raw.write_register(address, value, device_id=1)
        assert reply.isError() and reply.exception_code == 3  # ILLEGAL DATA VALUE
    reply = raw.write_registers(8, icd_words(0.0), device_id=1)  # slew 0
    assert reply.isError() and reply.exception_code == 3


def test_targets_and_go_in_one_write(raw):
    words = icd_words(30.0) + icd_words(0.0) * 3 + icd_words(SLEW) + [1, 1]
    assert not raw.write_registers(0, words, device_id=1).isError()
    time.sleep((30.0 / SLEW + SETTLE) / SCALE + 0.02)
    icd = read_icd_inputs(raw)
    assert icd["azimuth"] == pytest.approx(30.0, abs=1e-5) and icd["status"] & 1


def test_travel_limit_is_a_table_error_and_clears(driver, url, table):
    with pytest.raises(TableError) as caught:
        driver.move_to(10.0, pitch=35.0)
    message = str(caught.value)
    assert url in message and "travel limit" in message and "\n" not in message
    assert tuple(driver.read_attitude()) == (0.0, 0.0, 0.0)
    with pytest.raises(TableError, match="in fault before a move"):
        driver.move_to(10.0)
    assert not driver.clear_fault().fault
    assert driver.move_to(10.0).azimuth_deg == pytest.approx(10.0, abs=1e-5)


def test_emergency_stop_during_a_move(driver, table):
    table.set_slew(5.0)  # 36 s for the half turn: the button comes 2 s into it
    threading.Timer(0.01, table.inject_estop).start()
    with pytest.raises(TableError, match="emergency stop"):
        driver.move_to(180.0)
    status = driver.status()
    assert status.estop and status.fault and not status.moving
    before = table.state()
    time.sleep(0.005)
    assert not table.moving_during(before.time, table.state().time)
    with pytest.raises(TableError, match="in fault before a move"):
        driver.move_to(0.0)
    assert not driver.clear_fault().estop


def test_timeout_stops_the_table(default_map, serve):
    slow_scale = 20.0  # so that the 0.1 s wall allowance for round trips stays short of the move
    table = TableSimulator.from_map(InstrumentClock(slow_scale), default_map)
    url = serve(table, default_map).url
    rate_table = RateTable(url, default_map, time_scale=slow_scale)
    with rate_table, pytest.raises(TableError, match=r"not in position after 0\.5 s"):
        rate_table.move_to(170.0, timeout_s=0.5)  # 8.5 s of travel
    before = table.state()
    time.sleep(0.005)
    assert not table.moving_during(before.time, table.state().time)
    assert 0.0 < before.attitude.azimuth_deg < 170.0


def test_rate_mode_and_stop(driver, table):
    driver.start_rate(30.0)
    time.sleep(0.01)
    status = driver.status()
    assert status.moving and not status.in_position
    assert driver.stop() is True
    held = driver.read_attitude()
    time.sleep(0.01)
    assert driver.read_attitude() == held and not driver.status().moving
    with pytest.raises(TableError, match="refused"):
        driver.start_rate(150.0)


def test_unit_power_coil(driver, table):
    heard = []
    table.add_power_listener(lambda coil, on: heard.append((coil, on)))
    assert driver.unit_power() is False
    driver.set_unit_power(True)
    assert driver.unit_power() is True and table.power(0)
    driver.set_unit_power(True, slot=3)  # one coil powers every slot
    driver.set_unit_power(False)
    assert heard == [(0, True), (0, False)]


def free_port() -> int:
    with socket.socket() as probe:  # bound, never listening, then released
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.mark.parametrize("kind", ["tcp", "rtu"])
def test_unreachable_table(default_map, tmp_path, kind):
    if kind == "tcp":
        url = f"tcp://127.0.0.1:{free_port()}"
    else:
        url = f"rtu://{tmp_path}/no-such-tty?baudrate=115200"
    table = RateTable(url, default_map, timeout_s=0.2)
    with pytest.raises(TableError) as caught:
        table.connect()
    assert url in str(caught.value) and caught.value.exit_code == 3
    assert table.stop() is False  # safe even now


def test_modbus_exception_reply_is_a_table_error(url, azimuth_only_map):
    wrong = RateTable(url, azimuth_only_map, device_id=1, timeout_s=0.5)
    with pytest.raises(TableError, match="Modbus exception 2"):
        wrong.connect()
    wrong.close()


@pytest.mark.parametrize("bad", ["http://x", "tcp://", "rtu://", "rtu:///dev/x?parity=E"])
def test_bad_url_is_bad_input(default_map, bad):
    with pytest.raises(BadInput):
        RateTable(bad, default_map)


def test_level_only_table(azimuth_only_map, serve):
    sim = TableSimulator.from_map(InstrumentClock(SCALE), azimuth_only_map)
    server = serve(sim, azimuth_only_map)
    with RateTable(server.url, azimuth_only_map, time_scale=SCALE) as rate_table:
        assert not rate_table.has_axis("pitch")
        assert tuple(rate_table.move_to(-90.0)) == pytest.approx((270.0, 0.0, 0.0), abs=1e-3)
        with pytest.raises(BadInput, match="no pitch axis"):
            rate_table.move_to(10.0, pitch=5.0)
        rate_table.set_unit_power(True, slot=1)
        assert [sim.power(0), sim.power(1)] == [False, True]
        assert rate_table.unit_power(slot=1) and not rate_table.unit_power()
    host, port = server.url.removeprefix("tcp://").split(":")
    raw = ModbusTcpClient(host, port=int(port), timeout=2)
    raw.connect()
    words = raw.read_input_registers(200, count=2, device_id=7).registers
    raw.close()
    low, high = words  # this map: low word first, signed millidegrees
    assert struct.unpack(">i", struct.pack(">HH", high, low))[0] == 270000


def test_rtu_over_a_pty(table, default_map, serve):
    server = serve(table, default_map, rtu=True)
    assert server.url.startswith("rtu:///dev/") and "baudrate=115200" in server.url
    with RateTable(server.url, default_map, time_scale=SCALE) as rate_table:
        attitude = rate_table.move_to(20.0, roll=3.0)
        assert tuple(attitude) == pytest.approx((20.0, 0.0, 3.0), abs=1e-5)
        assert rate_table.status().move_count == 1
    assert tuple(table.state().attitude) == pytest.approx((20.0, 0.0, 3.0), abs=1e-9)


def test_table_lost_mid_run(table, default_map, serve, loop):
    server = serve(table, default_map)
    rate_table = RateTable(server.url, default_map, time_scale=SCALE, timeout_s=0.2)
    rate_table.connect()
    asyncio.run_coroutine_threadsafe(server.stop(), loop).result(timeout=5)
    with pytest.raises(TableError) as caught:
        rate_table.move_to(30.0)
    assert str(caught.value).startswith(server.url) and "\n" not in str(caught.value)
    assert rate_table.stop() is False
    rate_table.close()


def test_move_reads_the_angles_after_in_position(azimuth_only_map, serve, manual_clock, wall):
    """The azimuth-only map reads its angles (200..203) and its status (210..213) in two
    requests. Here the instrument clock jumps past the end of the move between them, as a
    loaded machine may: the angles of that poll are mid-move, the status says in position.
    The driver must return angles read after the in-position status, not those."""
    sim = TableSimulator.from_map(manual_clock, azimuth_only_map)
    server = serve(sim, azimuth_only_map)
    with RateTable(server.url, azimuth_only_map, time_scale=1.0) as rate_table:
        client = rate_table._client
        read = client.read_input_registers

        def lagging(address: int, **kwargs: object):
            reply = read(address, **kwargs)
            if address == 200:  # the angle run: the next request comes 10 s later
                wall.t += 10.0
            return reply

        client.read_input_registers = lagging  # type: ignore[method-assign]
        # The first poll's angles are those at GO (0 deg), its status that of 10 s later.
        assert tuple(rate_table.move_to(90.0)) == pytest.approx((90.0, 0.0, 0.0), abs=1e-3)
