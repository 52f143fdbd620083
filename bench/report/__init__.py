"""Documents made from a run's report: report.json's data as an HTML page and as JUnit XML.

Both carry strings that came from a unit (serial, firmware, NAK text) or from a file. Escaping
is left to the libraries (jinja2 autoescaping, ElementTree), but some characters cannot be
escaped at all: XML 1.0 has no way to write most C0 control characters, and bidirectional
overrides make a serial *display* differently from what it is. `printable` turns those into
visible escapes, so a garbled serial shows up as garbage instead of breaking the file.
"""

from __future__ import annotations

from typing import Any

# Unicode bidirectional embeddings, overrides and isolates: they reorder the text around them.
_BIDI_CONTROLS = frozenset(range(0x202A, 0x202F)) | frozenset(range(0x2066, 0x206A))


def _needs_escape(code: int) -> bool:
    return (
        (code < 0x20 and code not in (0x09, 0x0A, 0x0D))
        or 0x7F <= code <= 0x9F
        or 0xD800 <= code <= 0xDFFF
        or code in (0xFFFE, 0xFFFF)
        or code in _BIDI_CONTROLS
    )


def printable(text: str) -> str:
    r"""`text` with control, surrogate and bidi characters written as `\xNN` / `\uNNNN`."""
    if not any(_needs_escape(ord(char)) for char in text):
        return text
    return "".join(
        (f"\\x{ord(char):02x}" if ord(char) < 0x100 else f"\\u{ord(char):04x}")
        if _needs_escape(ord(char))
        else char
        for char in text
    )


def printable_tree(value: Any) -> Any:
    """A copy of a JSON-like tree with every string (keys included) passed through `printable`."""
    if isinstance(value, str):
        return printable(value)
    if isinstance(value, dict):
        return {printable_tree(key): printable_tree(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [printable_tree(item) for item in value]
    return value
