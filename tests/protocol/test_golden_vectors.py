"""The ICD A.7 example frames byte for byte, and the golden file both sides are tested with."""

import pytest
from icd_part_a import build_message, golden_vectors, icd_frame, icd_payload, same_values

from protocol.frame import Frame, FrameDecoder, encode_frame
from protocol.messages import decode_message

# ICD A.7, copied as printed.
ICD_A7 = {
    "get_info_seq1": "a5 5a 01 00 01 00 01 00 00 00 00 00 0f 8c 64 32 8e a0",
    "set_latitude_31_2_seq2": (
        "a5 5a 01 00 04 00 02 00 00 00 08 00 f8 83 33 33 33 33 33 33 3f 40 99 ef e2 a0"
    ),
    "latitude_reply_seq7_ref2": (
        "a5 5a 01 01 04 00 07 00 02 00 08 00 b2 c6 33 33 33 33 33 33 3f 40 5b a7 aa f1"
    ),
    "nak_unknown_msg_0x0042": (
        "a5 5a 01 01 7f 00 08 00 03 00 0d 00 53 ec 42 00 01 00 00 00 75 6e 6b 6e 6f 77 6e"
        " 33 63 8c bf"
    ),
}

VECTORS = golden_vectors()
IDS = [v["name"] for v in VECTORS]


def frame_of(vector) -> Frame:
    header = vector["frame"]
    message = build_message(vector["message"]["type"], vector["message"]["fields"])
    return Frame(header["flags"], header["msg_id"], header["seq"], header["ref"], message.encode())


def test_the_golden_file_holds_the_icd_examples_verbatim():
    by_name = {v["name"]: v for v in VECTORS}
    for name, printed in ICD_A7.items():
        assert by_name[name]["source"] == "ICD A.7"
        assert by_name[name]["hex"] == printed.replace(" ", "")


@pytest.mark.parametrize("vector", VECTORS, ids=IDS)
def test_golden_hex_is_what_the_icd_tables_give(vector):
    """Recomputed with struct, zlib and binascii only, from the A.1/A.3 tables."""
    header = vector["frame"]
    payload = icd_payload(vector["message"]["type"], vector["message"]["fields"])
    expected = icd_frame(header["flags"], header["msg_id"], header["seq"], header["ref"], payload)
    assert expected.hex() == vector["hex"]


@pytest.mark.parametrize("vector", VECTORS, ids=IDS)
def test_encoding_reproduces_the_golden_bytes(vector):
    assert encode_frame(frame_of(vector)).hex() == vector["hex"]


@pytest.mark.parametrize("vector", VECTORS, ids=IDS)
def test_decoding_the_golden_bytes_gives_the_golden_message(vector):
    frames = FrameDecoder().feed(bytes.fromhex(vector["hex"]), now=0.0)
    assert frames == [frame_of(vector)]
    expected = build_message(vector["message"]["type"], vector["message"]["fields"])
    assert same_values(decode_message(frames[0]), expected)
