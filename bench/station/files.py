"""Which files a request may fetch: a file directly inside a run folder, and nothing else.

No path from a request reaches the file system before it is checked: the URL's path is
decoded once, split, and every part must be a plain name (no "", ".", "..", no separator,
no NUL); the folder must be a run folder (it holds a journal) under OUT, and the resolved
path must be the very path asked for, so a symlink cannot lead out.
"""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

from bench.run.journal import JOURNAL_NAME

RUN_ID = re.compile(r"[0-9]{8}T[0-9]{6}Z-[0-9a-f]{6}")
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".json": "application/json",
    ".jsonl": "application/json",
    ".xml": "application/xml",
    ".toml": "text/plain; charset=utf-8",
}


def run_file(out_dir: Path, url_path: str) -> Path | None:
    """The file `url_path` ("<serial>/<run-id>/<name>", URL-encoded) names, or None."""
    try:
        decoded = unquote(url_path, errors="strict")
    except UnicodeDecodeError:
        return None
    parts = decoded.split("/")
    if len(parts) != 3 or any(_unsafe(part) for part in parts) or not RUN_ID.fullmatch(parts[1]):
        return None
    root = out_dir.resolve()
    asked = root.joinpath(*parts)
    try:
        resolved = asked.resolve(strict=True)
    except (OSError, RuntimeError):
        return None
    if resolved != asked or not resolved.is_file():
        return None
    if not (resolved.parent / JOURNAL_NAME).is_file() or resolved.parent.parent.parent != root:
        return None
    return resolved


def _unsafe(part: str) -> bool:
    return part in ("", ".", "..") or any(c in part for c in "/\\\x00") or part.startswith("~")


def content_type(path: Path) -> str:
    return CONTENT_TYPES.get(path.suffix, "application/octet-stream")
