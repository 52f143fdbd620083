"""The table map loader: default.toml is ICD part B, registers encode as the ICD says, and a
bad map file is one BadInput line naming the file, the key and the value."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.config.table_map import (
    Command,
    Fault,
    Mode,
    Register,
    StatusBit,
    load_table_map,
)
from bench.emulator.clock import InstrumentClock
from bench.emulator.table import TableSimulator
from bench.errors import BadInput

# ICD part B, typed from its tables: name -> (address, type).
ICD_HOLDING = {
    "target_azimuth_deg": (0, "f32"),
    "target_pitch_deg": (2, "f32"),
    "target_roll_deg": (4, "f32"),
    "rate_dps": (6, "f32"),
    "slew_dps": (8, "f32"),
    "mode": (10, "u16"),
    "command": (11, "u16"),
}
ICD_INPUT = {
    "azimuth_deg": (0, "f32"),
    "pitch_deg": (2, "f32"),
    "roll_deg": (4, "f32"),
    "azimuth_rate_dps": (6, "f32"),
    "status": (8, "u16"),
    "fault_code": (9, "u16"),
    "move_count": (10, "u16"),
}


def test_default_map_is_icd_part_b(default_map):
    m = default_map
    assert {n: (r.address, r.type) for n, r in m.holding.fields.items()} == ICD_HOLDING
    assert {n: (r.address, r.type) for n, r in m.input.fields.items()} == ICD_INPUT
    every = [*m.holding.fields.values(), *m.input.fields.values()]
    assert {(r.word_order, r.scale) for r in every} == {("big", 1.0)}
    assert m.device_id == 1 and m.coils.addresses == (0,) and not m.coils.per_slot
    assert m.axes.names == ("azimuth", "pitch", "roll")
    travel = {
        axis: (m.axes.travel(axis).min_deg, m.axes.travel(axis).max_deg) for axis in m.axes.names
    }
    assert travel == {"azimuth": (0, 360), "pitch": (-30, 30), "roll": (-30, 30)}
    assert (m.slew_default_dps, m.rate_limit_dps) == (20.0, 100.0)
    # Outer azimuth, middle pitch, inner roll, every axis in its positive sense.
    assert m.axes.gimbal_chain == (("azimuth", 1), ("pitch", 1), ("roll", 1))
    assert dict(m.modes.items()) == {Mode.STOP: 0, Mode.POSITION: 1, Mode.RATE: 2}
    assert dict(m.commands.items()) == {
        Command.GO: 1,
        Command.STOP: 2,
        Command.HOME: 3,
        Command.CLEAR_FAULT: 4,
    }
    assert dict(m.status_bits.items()) == {
        StatusBit.IN_POSITION: 0,
        StatusBit.MOVING: 1,
        StatusBit.FAULT: 2,
        StatusBit.HOMED: 3,
        StatusBit.ESTOP: 4,
    }
    assert dict(m.fault_codes.items()) == {
        Fault.NONE: 0,
        Fault.FOLLOWING_ERROR: 1,
        Fault.TRAVEL_LIMIT: 2,
        Fault.EMERGENCY_STOP: 3,
    }


def test_azimuth_only_map_has_no_tilt(azimuth_only_map):
    m = azimuth_only_map
    assert m.axes.names == ("azimuth",)
    assert not m.has_axis("pitch") and not m.has_axis("roll")
    assert m.coils.per_slot and m.coils.addresses == (16, 17)


def axis_key(text: str, axis: str, key: str, value: str) -> str:
    """`text` with `key` of section [axes.<axis>] set to `value` (the key must be there)."""
    pattern = rf"(\[axes\.{axis}\][^\[]*?\n{key} = )[^\n]*"
    changed, count = re.subn(pattern, lambda m: m.group(1) + value, text, count=1)
    assert count == 1, f"no {key} in [axes.{axis}]"
    return changed


def test_a_map_states_its_gimbal_order_and_senses(tmp_path: Path, tables_dir: Path):
    text = (tables_dir / "default.toml").read_text()
    for axis, place in (("azimuth", "inner"), ("pitch", "outer"), ("roll", "middle")):
        text = axis_key(text, axis, "gimbal", f'"{place}"')
    path = tmp_path / "inner-azimuth.toml"
    path.write_text(axis_key(text, "azimuth", "sense", "-1"))
    table_map = load_table_map(path)
    assert table_map.axes.gimbal_chain == (("pitch", 1), ("roll", 1), ("azimuth", -1))
    simulator = TableSimulator.from_map(InstrumentClock(1.0), table_map)
    assert simulator.gimbal == table_map.axes.gimbal_chain


def test_a_map_without_gimbal_keys_is_icd_part_b_and_a_clash_names_the_implied_place(
    tmp_path: Path, tables_dir: Path
):
    text = re.sub(r"\n(gimbal|sense) = [^\n]*", "", (tables_dir / "default.toml").read_text())
    path = tmp_path / "table.toml"
    path.write_text(text)
    assert load_table_map(path).axes.gimbal_chain == (("azimuth", 1), ("pitch", 1), ("roll", 1))
    path.write_text(text.replace("max_deg = 360.0\n", 'max_deg = 360.0\ngimbal = "inner"\n'))
    with pytest.raises(BadInput) as caught:
        load_table_map(path)
    assert str(caught.value) == (
        f"{path}: axes.roll.gimbal: also the place of axes.azimuth (ICD part B's, not given)"
        " (value: 'inner')"
    )


def test_float32_is_high_word_first():
    reg = Register(address=0, type="f32", word_order="big")
    expected = struct.unpack(">HH", struct.pack(">f", 90.0))  # 0x42B4, 0x0000
    assert reg.encode(90.0) == [0x42B4, 0x0000] == list(expected)
    assert reg.decode([0x42B4, 0x0000]) == 90.0
    low_first = Register(address=0, type="f32", word_order="little")
    assert low_first.encode(90.0) == [0x0000, 0x42B4]


def test_scaled_integers_and_ranges():
    millideg = Register(address=0, type="i32", word_order="big", scale=0.001)
    assert millideg.encode(123.456) == [0x0001, 0xE240]  # 123456
    assert millideg.encode(-0.001) == [0xFFFF, 0xFFFF]
    assert millideg.decode([0x0001, 0xE240]) == pytest.approx(123.456)
    signed = Register(address=0, type="i16", word_order="big")
    assert signed.encode(-2) == [0xFFFE] and signed.decode([0xFFFE]) == -2
    with pytest.raises(ValueError):
        Register(address=0, type="u16", word_order="big").encode(70000)


@settings(max_examples=100, deadline=None)
@given(
    kind=st.sampled_from(["f32", "i32", "u32"]),
    order=st.sampled_from(["big", "little"]),
    value=st.floats(0.0, 1000.0),
)
def test_register_round_trip(kind, order, value):
    reg = Register(address=0, type=kind, word_order=order, scale=0.001)
    words = reg.encode(value)
    assert len(words) == 2 and all(0 <= w <= 0xFFFF for w in words)
    assert reg.decode(words) == pytest.approx(value, abs=0.0005, rel=1e-6)


@pytest.mark.parametrize(
    ("old", "new", "key", "value"),
    [
        (
            'mode = { address = 10, type = "u16" }',
            'mode = { address = 10, type = "f64" }',
            "holding.mode.type",
            "'f64'",
        ),
        ("device_id = 1", "device_id = 0", "device_id", "0"),
        ('word_order = "big"', 'word_order = "middle"', "word_order", "'middle'"),
        ("[axes.pitch]\nmin_deg = -30.0", "[axes.pitch]\nmin_deg = 40.0", "axes.pitch", "40.0"),
        ("go = 1", "go = 0", "commands.go", "0"),
        ("home = 3", "home = 2", "commands", "2"),
        ("slew_default_dps = 20.0", "slew_default_dps = 20.0\nspeed = 3", "speed", "3"),
        (
            'command = { address = 11, type = "u16" }',
            'command = { address = 9, type = "u16" }',
            "holding.command.address",
            "9",
        ),
        (
            '[axes.roll]\nmin_deg = -30.0\nmax_deg = 30.0\ngimbal = "inner"\nsense = 1',
            "",
            "holding.target_roll_deg",
            "4",
        ),
        (
            'status = { address = 8, type = "u16" }',
            'status = { address = 8, type = "i16" }',
            "input.status.type",
            "'i16'",
        ),
        ("estop = 4", "estop = 16", "status_bits.estop", "16"),
        (
            '{ address = 6, type = "f32" }',
            '{ address = 6, type = "f32", scale = 0.0 }',
            "holding.rate_dps.scale",
            "0.0",
        ),
        ('gimbal = "middle"', 'gimbal = "outer"', "axes.pitch.gimbal", "'outer'"),
        ('gimbal = "middle"', 'gimbal = "top"', "axes.pitch.gimbal", "'top'"),
        ('gimbal = "middle"\nsense = 1', 'gimbal = "middle"\nsense = 2', "axes.pitch.sense", "2"),
    ],
)
def test_bad_map_names_file_key_and_value(tmp_path: Path, tables_dir: Path, old, new, key, value):
    default_text = (tables_dir / "default.toml").read_text()
    assert old in default_text
    path = tmp_path / "table.toml"
    path.write_text(default_text.replace(old, new, 1))
    with pytest.raises(BadInput) as caught:
        load_table_map(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: {key}")
    assert value in message and "\n" not in message
    assert caught.value.exit_code == 2


def test_unreadable_map_is_bad_input(tmp_path: Path):
    with pytest.raises(BadInput, match="cannot read"):
        load_table_map(tmp_path / "missing.toml")
