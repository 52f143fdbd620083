"""Fuzzing the station and plan loaders: a model or a one-line BadInput, never anything else.

Bounded by max_examples and a deadline so the file runs in seconds in CI; a longer session
is `pytest tests/config/test_config_fuzz.py --hypothesis-seed=N` with a larger
HYPOTHESIS_MAX_EXAMPLES.
"""

from __future__ import annotations

import copy
import os
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tomlgen import KEY_TEXT, toml_document, values

from bench.config.loader import read_toml, validate
from bench.config.plan import Plan, load_plan
from bench.config.station import Station, load_station
from bench.errors import BadInput

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
FUZZ = settings(
    max_examples=int(os.environ.get("HYPOTHESIS_MAX_EXAMPLES", "150")),
    deadline=1000,
    suppress_health_check=[HealthCheck.too_slow],
)

# The loaders' own key names, so that random documents reach past the unknown-key check.
STATION_KEYS = ["schema", "name", "latitude_deg", "time_scale", "table", "units", "url"]
STATION_KEYS += ["device_id", "map", "north_offset_deg", "port", "baudrate", "slot"]
STATION_KEYS += ["slot_offset_deg"]
PLAN_KEYS = ["schema", "name", "description", "sample_s", "repeats", "settle_s", "steps"]
PLAN_KEYS += ["orientations", "grid", "headings_deg", "tilts", "azimuth_deg", "pitch_deg"]
PLAN_KEYS += ["roll_deg", "motion", "rate_dps", "tilt_alarm", "latitude_range", "limits"]
PLAN_KEYS += ["unit_spec", "latitude_deg", "azimuth_rms_deg", "rms_confidence", "arw_dpsh"]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """stations/ and plans/ beside a tables/ folder with stand-ins for the maps they name."""
    root = tmp_path_factory.mktemp("fuzz")
    for folder in ("stations", "plans", "tables"):
        (root / folder).mkdir()
    for name in ("default.toml", "azimuth-only.toml"):
        (root / "tables" / name).write_text("# stand-in\n")
    return root


def assert_model_or_one_line_bad_input(
    load: Callable[[Path], Any], path: Path, model: type
) -> None:
    try:
        loaded = load(path)
    except BadInput as error:
        message = str(error)
        assert message.startswith(f"{path}: ")
        assert "\n" not in message and "\r" not in message
    else:
        assert isinstance(loaded, model)
        # What was accepted stays valid: the model survives its own round trip.
        dumped = loaded.model_dump(by_alias=True)
        assert validate("round trip", dumped, model).model_dump(by_alias=True) == dumped


# --- random documents ------------------------------------------------------------------------


def documents(keys: list[str]) -> st.SearchStrategy[dict[str, Any]]:
    key = st.one_of(st.sampled_from(keys), KEY_TEXT)
    return st.dictionaries(key, values(key), max_size=8)


@FUZZ
@given(documents(STATION_KEYS))
def test_random_station_document(workdir: Path, document: dict[str, Any]) -> None:
    path = workdir / "stations" / "random.toml"
    path.write_text(toml_document(document))
    assert_model_or_one_line_bad_input(load_station, path, Station)


@FUZZ
@given(documents(PLAN_KEYS))
def test_random_plan_document(workdir: Path, document: dict[str, Any]) -> None:
    path = workdir / "plans" / "random.toml"
    path.write_text(toml_document(document))
    assert_model_or_one_line_bad_input(load_plan, path, Plan)


# --- mutations of the shipped fixtures -------------------------------------------------------


@st.composite
def mutated(draw: st.DrawFn, original: dict[str, Any], keys: list[str]) -> dict[str, Any]:
    """The fixture with a few random edits: a value replaced, a key dropped or added, an item
    duplicated, each at a random depth."""
    data = copy.deepcopy(original)
    for _ in range(draw(st.integers(1, 3))):
        node: Any = data
        # Walk down a random path; stop early at random or at a leaf.
        while isinstance(node, dict | list) and node and draw(st.booleans()):
            slot = draw(st.sampled_from(list(node) if isinstance(node, dict) else range(len(node))))
            if not isinstance(node[slot], dict | list):
                break
            node = node[slot]
        key = st.one_of(st.sampled_from(keys), KEY_TEXT)
        edit = draw(st.sampled_from(["replace", "drop", "add", "duplicate"]))
        if isinstance(node, dict):
            if edit == "add" or not node:
                node[draw(key)] = draw(values(key))
            elif edit == "drop":
                del node[draw(st.sampled_from(list(node)))]
            else:
                node[draw(st.sampled_from(list(node)))] = draw(values(key))
        elif node:
            index = draw(st.integers(0, len(node) - 1))
            if edit == "drop":
                del node[index]
            elif edit == "duplicate":
                node.append(copy.deepcopy(node[index]))
            else:
                node[index] = draw(values(key))
    return data


def fixture(kind: str, name: str) -> dict[str, Any]:
    return tomllib.loads((FIXTURES / kind / name).read_text())


STATION_FIXTURES = [fixture("stations", name) for name in ("emulator.toml", "lab-example.toml")]
PLAN_FIXTURES = [fixture("plans", name) for name in ("acceptance.toml", "calibration.toml")]


@FUZZ
@given(st.sampled_from(STATION_FIXTURES).flatmap(lambda f: mutated(f, STATION_KEYS)))
def test_mutated_station(workdir: Path, document: dict[str, Any]) -> None:
    path = workdir / "stations" / "mutated.toml"
    path.write_text(toml_document(document))
    assert_model_or_one_line_bad_input(load_station, path, Station)


@FUZZ
@given(st.sampled_from(PLAN_FIXTURES).flatmap(lambda f: mutated(f, PLAN_KEYS)))
def test_mutated_plan(workdir: Path, document: dict[str, Any]) -> None:
    path = workdir / "plans" / "mutated.toml"
    path.write_text(toml_document(document))
    assert_model_or_one_line_bad_input(load_plan, path, Plan)


# --- raw bytes -------------------------------------------------------------------------------

TOML_ISH = st.lists(
    st.sampled_from([b"[", b"]", b"[[", b"{", b"}", b"=", b'"', b"'", b"\n", b"a", b"1", b"."])
    | st.sampled_from([b" ", b"#", b",", b"\\", b"\xff", b"\xc3\xa9", b"\x00", b"1979-05-27"])
    | st.sampled_from([b"inf", b"nan", b"true", b'"""', b"0x", b"\r\n", b"+", b"-", b"_"]),
    max_size=40,
).map(b"".join)


@FUZZ
@given(st.binary(max_size=200) | TOML_ISH)
def test_read_toml_on_random_bytes(workdir: Path, data: bytes) -> None:
    path = workdir / "random.bin"
    path.write_bytes(data)
    try:
        document = read_toml(path)
    except BadInput as error:
        assert str(error).startswith(f"{path}: ")
        assert "\n" not in str(error)
    else:
        assert isinstance(document, dict)


# --- what the fuzzing found in the shared loader (bench/config/loader.py) -------------------


def test_deeply_nested_toml_is_bad_input(workdir: Path) -> None:
    path = workdir / "nested.toml"
    path.write_text("x = " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(BadInput):
        read_toml(path)


def test_unknown_key_with_a_line_break_gives_one_line(workdir: Path) -> None:
    path = workdir / "stations" / "newline-key.toml"
    document = fixture("stations", "emulator.toml")
    document["evil\nkey"] = 1
    path.write_text(toml_document(document))
    with pytest.raises(BadInput) as caught:
        load_station(path)
    assert "\n" not in str(caught.value)
