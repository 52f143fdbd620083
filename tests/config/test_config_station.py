"""Station files: the shipped ones load, bad ones say file, key and value, options override."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest
from tomlgen import toml_document

from bench.config.station import (
    MODBUS_TCP_PORT,
    Station,
    TableEndpoint,
    load_station,
    parse_table_url,
    with_overrides,
)
from bench.errors import BadInput

STATIONS = Path(__file__).resolve().parents[2] / "fixtures" / "stations"


@pytest.fixture
def station_dir(tmp_path: Path) -> Path:
    """A copy of the fixtures' layout, with stand-ins for the table maps the stations name."""
    (tmp_path / "tables").mkdir()
    for name in ("default.toml", "azimuth-only.toml"):
        (tmp_path / "tables" / name).write_text("# stand-in\n")
    (tmp_path / "stations").mkdir()
    return tmp_path / "stations"


def fixture_data(name: str) -> dict[str, Any]:
    return tomllib.loads((STATIONS / name).read_text())


def write_station(directory: Path, data: dict[str, Any]) -> Path:
    path = directory / "station.toml"
    path.write_text(toml_document(data))
    return path


def assert_one_line_naming(error: BadInput, path: Path | str, *parts: str) -> None:
    message = str(error)
    assert "\n" not in message and "\r" not in message
    assert message.startswith(f"{path}: ")
    for part in parts:
        assert part in message, (part, message)


# --- the shipped stations ------------------------------------------------------------------


@pytest.mark.parametrize("name", ["emulator.toml", "lab-example.toml", "level-only.toml"])
def test_shipped_station_loads_and_its_map_exists(name: str) -> None:
    station = load_station(STATIONS / name)
    assert station.table.map.is_file()
    # The map is found next to the fixtures, wherever the bench was started from.
    assert station.table.map.parent.samefile(STATIONS.parent / "tables")


def test_emulator_station_runs_faster_and_exercises_the_north_offset() -> None:
    station = load_station(STATIONS / "emulator.toml")
    assert station.time_scale > 1
    assert station.table.north_offset_deg != 0
    assert station.table.endpoint == TableEndpoint("tcp", host="127.0.0.1", port=0)
    assert [unit.slot for unit in station.units] == [0]


def test_lab_example_is_real_hardware_in_wall_time() -> None:
    station = load_station(STATIONS / "lab-example.toml")
    assert station.time_scale == 1
    assert station.table.endpoint.transport == "tcp"
    assert all(unit.port.startswith("/dev/ttyUSB") for unit in station.units)
    assert all(unit.baudrate in (38400, 115200, 921600) for unit in station.units)


def test_level_only_station_uses_the_azimuth_only_map() -> None:
    station = load_station(STATIONS / "level-only.toml")
    assert station.table.map.name == "azimuth-only.toml"


def test_map_resolves_against_the_station_file_not_the_working_directory(
    station_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_station(station_dir, fixture_data("emulator.toml"))
    monkeypatch.chdir(station_dir.parent / "tables")
    station = load_station(path)
    assert station.table.map.samefile(station_dir.parent / "tables" / "default.toml")


# --- bad station files -----------------------------------------------------------------------


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node: Any = data
    for part in parents:
        node = node[int(part)] if isinstance(node, list) else node[part]
    node[last] = value


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("schema", "northbench.station/2"),
        ("name", ""),
        ("latitude_deg", 95.0),
        ("latitude_deg", -80.5),
        ("latitude_deg", float("nan")),
        ("latitude_deg", "north"),
        ("latitude_deg", True),
        ("time_scale", 0.0),
        ("time_scale", float("inf")),
        ("table.url", "http://192.168.1.5:502"),
        ("table.url", "tcp://:502"),
        ("table.url", "tcp://host:70000"),
        ("table.url", "tcp://host:502/path"),
        ("table.url", "rtu:///dev/ttyUSB4"),
        ("table.url", "rtu:///dev/ttyUSB4?baudrate=fast"),
        ("table.url", "rtu://dev/ttyUSB4?baudrate=19200"),
        ("table.device_id", 0),
        ("table.device_id", 248),
        ("table.north_offset_deg", 360.0),
        ("table.north_offset_deg", -1.0),
        ("units.0.port", "ttyUSB0"),
        ("units.0.port", "gopher://unit"),
        ("units.0.port", "/dev/tty USB0"),
        ("units.0.baudrate", 0),
        ("units.0.baudrate", 115200.0),
        ("units.0.slot", -1),
        ("units.0.slot_offset_deg", 400.0),
        ("units.0.colour", "red"),
        ("table.speed", 3),
        ("site", "lab"),
    ],
)
def test_bad_value_names_file_key_and_value(station_dir: Path, key: str, value: Any) -> None:
    data = fixture_data("emulator.toml")
    set_key(data, key, value)
    path = write_station(station_dir, data)
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, f": {key}: ", f"(value: {value!r})")


@pytest.mark.parametrize("key", ["schema", "name", "latitude_deg", "table", "units"])
def test_missing_required_key_is_named(station_dir: Path, key: str) -> None:
    data = fixture_data("emulator.toml")
    del data[key]
    path = write_station(station_dir, data)
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, f": {key}: ", "Field required")


def test_slots_must_be_distinct_and_increasing(station_dir: Path) -> None:
    data = fixture_data("lab-example.toml")
    data["units"][2]["slot"] = 1
    path = write_station(station_dir, data)
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, ": units: ", "[0, 1, 1, 3]")


def test_no_units_is_bad_input(station_dir: Path) -> None:
    data = fixture_data("emulator.toml")
    data["units"] = []
    path = write_station(station_dir, data)
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, ": units: ", "(value: [])")


def test_missing_map_names_the_key_and_value(station_dir: Path) -> None:
    data = fixture_data("emulator.toml")
    data["table"]["map"] = "../tables/no-such-map.toml"
    path = write_station(station_dir, data)
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, ": table.map: ", "'../tables/no-such-map.toml'")


def test_missing_file_is_bad_input(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, "cannot read")


def test_malformed_toml_is_bad_input(station_dir: Path) -> None:
    path = station_dir / "broken.toml"
    path.write_text('schema = "northbench.station/1"\nname = \n')
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert_one_line_naming(caught.value, path, "malformed TOML", "line 2")


# --- table URLs ------------------------------------------------------------------------------


def test_tcp_url_without_port_uses_the_icd_modbus_port() -> None:
    assert MODBUS_TCP_PORT == 502  # ICD part B
    assert parse_table_url("tcp://table.lab") == TableEndpoint("tcp", host="table.lab", port=502)


def test_table_urls_parse_to_their_parts() -> None:
    assert parse_table_url("tcp://[::1]:1502") == TableEndpoint("tcp", host="::1", port=1502)
    assert parse_table_url("rtu:///dev/ttyUSB4?baudrate=19200") == TableEndpoint(
        "rtu", device="/dev/ttyUSB4", baudrate=19200
    )


# --- command-line overrides ------------------------------------------------------------------


@pytest.fixture
def lab() -> Station:
    return load_station(STATIONS / "lab-example.toml")


def test_overrides_replace_values_and_keep_the_rest(lab: Station) -> None:
    ports = ["socket://127.0.0.1:7000", "/dev/pts/4", "loop://", "rfc2217://10.0.0.9:4001"]
    changed = with_overrides(
        lab,
        instruments=ports,
        table="rtu:///dev/ttyS1?baudrate=9600",
        latitude="-33.9",
        north_offset=0.0,
        time_scale="10",
    )
    assert [unit.port for unit in changed.units] == ports
    assert [unit.slot_offset_deg for unit in changed.units] == [
        unit.slot_offset_deg for unit in lab.units
    ]
    assert changed.table.endpoint == TableEndpoint("rtu", device="/dev/ttyS1", baudrate=9600)
    assert (changed.latitude_deg, changed.table.north_offset_deg, changed.time_scale) == (
        -33.9,
        0.0,
        10.0,
    )
    assert changed.table.map == lab.table.map
    assert lab.units[0].port == "/dev/ttyUSB0"  # the original is untouched


def test_no_overrides_give_an_equal_station(lab: Station) -> None:
    assert with_overrides(lab) == lab


@pytest.mark.parametrize(
    ("options", "option", "value"),
    [
        ({"latitude": 95.0}, "--latitude", 95.0),
        ({"latitude": "95"}, "--latitude", 95.0),
        ({"latitude": "nan"}, "--latitude", float("nan")),
        ({"latitude": "north"}, "--latitude", "north"),
        ({"north_offset": 360.0}, "--north-offset", 360.0),
        ({"north_offset": "-0.5"}, "--north-offset", -0.5),
        ({"time_scale": "0"}, "--time-scale", 0.0),
        ({"time_scale": "inf"}, "--time-scale", float("inf")),
        ({"time_scale": "fast"}, "--time-scale", "fast"),
        ({"table": "tcp://"}, "--table", "tcp://"),
        ({"table": "/dev/ttyUSB4"}, "--table", "/dev/ttyUSB4"),
        (
            {"instruments": ["/dev/ttyUSB0", "x", "/dev/ttyUSB2", "/dev/ttyUSB3"]},
            "--instrument",
            "x",
        ),
    ],
)
def test_bad_override_names_option_and_value(
    lab: Station, options: dict[str, Any], option: str, value: Any
) -> None:
    with pytest.raises(BadInput) as caught:
        with_overrides(lab, **options)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(f"{option}: ")
    assert message.endswith(f"(value: {value!r})")


def test_latitude_override_error_reads_like_the_file_error(lab: Station) -> None:
    with pytest.raises(BadInput, match=r"^--latitude: .*80 \(value: 95\.0\)$"):
        with_overrides(lab, latitude=95.0)


def test_instrument_must_be_given_once_per_slot(lab: Station) -> None:
    with pytest.raises(BadInput, match=r"^--instrument: given 1 times for 4 unit slot"):
        with_overrides(lab, instruments=["/dev/ttyUSB0"])
