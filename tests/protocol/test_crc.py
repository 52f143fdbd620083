"""The two check values of ICD A.1, and both CRCs against bit-by-bit textbook versions."""

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.crc import crc16_ccitt_false, crc32


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE from its definition: poly 0x1021, init 0xFFFF, MSB first, no xorout."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = (crc << 1) ^ 0x1021 if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def crc32_bitwise(data: bytes) -> int:
    """CRC-32/ISO-HDLC from its definition: reflected poly 0xEDB88320, init and xorout ~0."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
    return crc ^ 0xFFFFFFFF


def test_check_values_of_icd_a1():
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc32(b"123456789") == 0xCBF43926


@settings(max_examples=200)
@given(st.binary(max_size=64))
def test_crcs_match_their_definitions(data):
    assert crc16_ccitt_false(data) == crc16_bitwise(data)
    assert crc32(data) == crc32_bitwise(data)
