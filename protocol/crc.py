"""The two CRCs of the frame (ICD A.1), from the C implementations in the standard library.

`binascii.crc_hqx` is CRC-16/CCITT-FALSE when seeded with 0xFFFF, and `zlib.crc32` is
CRC-32/ISO-HDLC; both run in C, which is what lets the decoder keep up with a fast line.
"""

from __future__ import annotations

import binascii
import zlib

# What the C CRC functions accept; `collections.abc.Buffer` only arrives in Python 3.12.
BytesLike = bytes | bytearray | memoryview


def crc16_ccitt_false(data: BytesLike) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, xorout 0 (the header CRC)."""
    return binascii.crc_hqx(data, 0xFFFF)


def crc32(data: BytesLike) -> int:
    """CRC-32/ISO-HDLC, as an unsigned 32-bit value (the frame CRC)."""
    return zlib.crc32(data)  # unsigned on Python 3, no mask needed
