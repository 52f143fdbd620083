"""Device strings as data: safe file-name components and printable log text.

A unit's serial number and firmware string arrive over the wire; a faulty or hostile unit can
send "../../etc", control characters or terminal escapes. Before such a string names a file or
reaches a log it goes through one of these two functions.
"""

from __future__ import annotations

import hashlib
import re

MAX_COMPONENT_LENGTH = 64
"""Well under every file system's limit, with room for the caller's own prefix or suffix."""

HASH_MARK = "~"
"""Starts the hash suffix. It is never kept from the input, so an output that carries a hash
suffix can never equal an output that does not."""

HASH_DIGITS = 12

# Portable file-name characters (POSIX "portable filename character set").
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")
# Leading dots hide a file and make "." and ".."; Windows drops trailing ones.
_EDGE_DOTS = re.compile(r"^\.+|\.+$")
# Names that Windows reserves for devices, with any extension.
_WINDOWS_DEVICE = re.compile(r"(CON|PRN|AUX|NUL|COM[0-9]|LPT[0-9])(\..*)?", re.IGNORECASE)


def safe_component(text: str) -> str:
    """`text` as one path component: portable characters only, never empty, "." or "..".

    A string that is already safe comes back unchanged. Anything else (unsafe characters
    replaced by "_", leading or trailing dots, too long, empty, a Windows device name) gets
    "~" and a hash of the original text, so two inputs that differ only in what was replaced
    still give two different names. The result is deterministic.
    """
    cleaned = _EDGE_DOTS.sub(lambda dots: "_" * len(dots[0]), _UNSAFE.sub("_", text))
    if _WINDOWS_DEVICE.fullmatch(cleaned):
        # The suffix alone would not do: "CON.txt~..." still names the console device.
        cleaned = "_" + cleaned
    if cleaned == text and text and len(text) <= MAX_COMPONENT_LENGTH:
        return text
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:HASH_DIGITS]
    keep = MAX_COMPONENT_LENGTH - len(HASH_MARK) - HASH_DIGITS
    return (cleaned[:keep] or "_") + HASH_MARK + digest


def printable(text: str) -> str:
    """`text` for a log line: non-printable characters and backslashes as Python escapes.

    Escaping the backslash too keeps the result unambiguous: it reads back, as the body of a
    Python string literal, to exactly `text`.
    """
    return "".join(
        char if char.isprintable() and char != "\\" else repr(char)[1:-1] for char in text
    )
