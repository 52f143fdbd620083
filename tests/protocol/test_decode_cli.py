"""`northbench decode` on raw dumps and on capture files written by hand."""

import json
import struct

import pytest
from icd_part_a import golden_vectors, icd_frame

from protocol.capture import MAGIC, CaptureWriter
from protocol.decode import main

COMMANDS = [v for v in golden_vectors() if v["frame"]["flags"] == 0]


def run(capsys, *argv: str) -> tuple[int, list[dict], str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, [json.loads(line) for line in out.splitlines()], err


def test_a_raw_dump_of_commands_decodes_frame_by_frame(tmp_path, capsys):
    garbage = b"\x00\xa5\x13\xa5\x5a\x07"
    dump = tmp_path / "tx.bin"
    dump.write_bytes(garbage + b"".join(bytes.fromhex(v["hex"]) for v in COMMANDS))
    code, lines, _ = run(capsys, str(dump), "--direction", "tx")
    assert code == 0
    frames, last = lines[:-1], lines[-1]
    assert [(f["msg_id"], f["seq"], f["kind"]) for f in frames] == [
        (name, v["frame"]["seq"], "command")
        for name, v in zip(
            ["GET_INFO", "SET_LATITUDE", "GET_STATUS", "MEASURE", "SET_CAL"], COMMANDS, strict=True
        )
    ]
    assert all(f["direction"] == "tx" and f["t_s"] is None for f in frames)
    assert frames[1]["fields"] == {"latitude_deg": 31.2}
    assert last["counters"]["tx"]["frames"] == len(COMMANDS)
    assert last["counters"]["tx"]["discarded_bytes"] == len(garbage)


def test_undecodable_payloads_are_reported_with_an_error(tmp_path, capsys):
    dump = tmp_path / "rx.bin"
    dump.write_bytes(
        icd_frame(0x01, 0x0004, 3, 2, b"\x01\x02") + icd_frame(0x02, 0x0099, 4, 0, b"")
    )
    code, lines, _ = run(capsys, str(dump))
    assert code == 0
    assert [(f["msg_id"], "error" in f) for f in lines[:-1]] == [
        ("SET_LATITUDE", True),
        ("0x0099", True),
    ]
    assert lines[0]["payload_hex"] == "0102"


def test_a_capture_replays_its_times_so_a_stale_partial_frame_times_out(tmp_path, capsys):
    status = icd_frame(0x00, 0x0007, 5, 0, b"")
    path = tmp_path / "c.nbcap"
    with CaptureWriter(path, {"baudrate": 115200}) as writer:
        writer.write("tx", 10.0, status[:6])
        writer.write("tx", 11.0, status[6:])  # a second later: the first part is stale
        writer.write("tx", 12.0, status)
        writer.write("rx", 12.001, icd_frame(0x01, 0x0007, 1, 5, bytes(30)))
    code, lines, _ = run(capsys, str(path))
    assert code == 0
    frames, last = lines[:-1], lines[-1]
    assert [(f["direction"], f["kind"], f["seq"], f["ref"]) for f in frames] == [
        ("tx", "command", 5, 0),
        ("rx", "reply", 1, 5),
    ]
    assert frames[1]["t_s"] - frames[0]["t_s"] == pytest.approx(0.001)
    assert frames[0]["wall"].endswith("+00:00")
    assert last["counters"]["tx"]["timeouts"] == 1
    assert last["counters"]["rx"]["frames"] == 1
    assert last["truncated"] is False


def test_a_missing_file_is_one_line_and_exit_2(tmp_path, capsys):
    missing = tmp_path / "nope.nbcap"
    code, lines, err = run(capsys, str(missing))
    assert (code, lines) == (2, [])
    assert err.count("\n") == 1 and str(missing) in err and "Traceback" not in err


def test_a_damaged_capture_is_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.nbcap"
    path.write_bytes(MAGIC + struct.pack("<I", 2) + b"{]")
    code, lines, err = run(capsys, str(path))
    assert (code, lines) == (2, [])
    assert err.count("\n") == 1 and str(path) in err
