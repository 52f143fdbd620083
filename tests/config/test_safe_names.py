"""Device strings never escape their folder, and logs show them without side effects."""

from __future__ import annotations

import ast
import os
import unicodedata
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.safe_names import MAX_COMPONENT_LENGTH, printable, safe_component

# Everything a 16-byte NUL-padded field could decode to, and much more: any code point,
# surrogates (from a surrogateescape decode) included.
ANY_TEXT = st.text(st.characters(), max_size=100)
HOSTILE = st.lists(
    st.sampled_from(["/", "\\", ".", "..", "\x00", "\n", "\x1b", "é", "a", "~"]), max_size=20
).map("".join)
BOUNDED = settings(max_examples=300, deadline=1000)


@BOUNDED
@given(st.one_of(ANY_TEXT, HOSTILE))
def test_component_is_one_portable_name(text: str) -> None:
    name = safe_component(text)
    assert name not in ("", ".", "..")
    assert not name.startswith(".")
    assert 0 < len(name) <= MAX_COMPONENT_LENGTH
    for forbidden in ("/", "\\", "\x00"):
        assert forbidden not in name
    assert all(char.isascii() and unicodedata.category(char)[0] != "C" for char in name)
    assert name == safe_component(text)  # deterministic


@BOUNDED
@given(st.one_of(ANY_TEXT, HOSTILE))
def test_component_stays_directly_under_its_base(text: str) -> None:
    base = Path("/srv/reports/run-1")
    joined = base / safe_component(text)
    assert joined.parent == base
    # The operating system's own reading of the path, ".." and all, agrees.
    assert Path(os.path.normpath(joined)).parent == base


@BOUNDED
@given(st.one_of(ANY_TEXT, HOSTILE), st.one_of(ANY_TEXT, HOSTILE))
def test_different_inputs_give_different_names(first: str, second: str) -> None:
    if first != second:
        assert safe_component(first) != safe_component(second)


@pytest.mark.parametrize(
    ("first", "second"),
    [("SN/0042", "SN\\0042"), ("SN 0042", "SN_0042"), ("..", "__"), ("x" * 70, "x" * 71)],
)
def test_inputs_that_differ_only_where_replaced_stay_apart(first: str, second: str) -> None:
    assert safe_component(first) != safe_component(second)


@pytest.mark.parametrize("name", ["SN-0042", "fw_1.2.3", "A", "NB-2024-001"])
def test_safe_name_is_kept_as_it_is(name: str) -> None:
    assert safe_component(name) == name


@pytest.mark.parametrize("name", ["CON", "nul", "com1.log", "LPT9.txt"])
def test_windows_device_names_are_renamed(name: str) -> None:
    stem = safe_component(name).split(".")[0].upper()
    assert stem not in {"CON", "PRN", "AUX", "NUL"} | {
        f"{d}{n}" for d in ("COM", "LPT") for n in range(10)
    }


def test_each_hostile_name_makes_its_own_file_in_the_folder(tmp_path: Path) -> None:
    base = tmp_path / "unit"
    base.mkdir()
    hostile = ["../escape", "..", ".", "", "a/b/c", "\x00", ".hidden", "x" * 300, "\n", "CON"]
    for text in hostile:
        (base / safe_component(text)).write_text(text)
    assert sorted(os.listdir(tmp_path)) == ["unit"]
    assert sorted(os.listdir(base)) == sorted(safe_component(text) for text in hostile)
    assert len(os.listdir(base)) == len(hostile)


@BOUNDED
@given(ANY_TEXT)
def test_printable_reads_back_as_a_python_literal(text: str) -> None:
    shown = printable(text)
    assert all(char.isprintable() for char in shown)
    # Python's own string-literal parser is the independent reader of the escapes.
    assert ast.literal_eval('"' + shown.replace('"', '\\"') + '"') == text


def test_printable_escapes_terminal_control_and_keeps_text() -> None:
    assert printable("SN\x1b[2J\r\n") == "SN\\x1b[2J\\r\\n"
    assert printable("Grüße 北") == "Grüße 北"
    assert printable("a\\nb") == "a\\\\nb"
