"""The HTML report in a real browser: it renders, its DOM is whole, and nothing runs.

Uses the system's Chromium headless (nothing is installed by the test). The page carries no
script at all, so the console must stay silent; a page that does log is rendered first to
show that the console check can see it.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import pytest

from bench.report.html import write_html
from tests.system_services import unavailable

from .sample import build_sample

CHROMIUM = shutil.which("chromium")


@pytest.fixture(autouse=True)
def _needs_chromium() -> None:
    if CHROMIUM is None:
        unavailable("no chromium on PATH (Debian: apt-get install chromium)")


WINDOW = (1280, 2000)


def _chromium(tmp_path: Path, url: str, *extra: str) -> subprocess.CompletedProcess[str]:
    profile = tmp_path / "chromium-profile"
    profile.mkdir(exist_ok=True)
    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        "--enable-logging=stderr",
        "--v=0",
        *extra,
        url,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=90, check=True)


def _console_lines(stderr: str) -> list[str]:
    """Chromium logs page console output (and uncaught exceptions) as CONSOLE lines."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line or "Uncaught" in line]


def _png_pixels(path: Path) -> tuple[int, int, bytes]:
    """Width, height and the decompressed (still filtered) scanlines of a PNG file."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    idat, offset = b"", 8
    while offset < len(data):
        (length,) = struct.unpack(">I", data[offset : offset + 4])
        kind = data[offset + 4 : offset + 8]
        if kind == b"IDAT":
            idat += data[offset + 8 : offset + 8 + length]
        offset += 12 + length
    return width, height, zlib.decompress(idat)


@pytest.fixture(scope="module")
def report_page(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    return run_dir, write_html(build_sample().report, run_dir / "report.html")


def test_screenshot_in_the_run_folder_shows_a_page(report_page, tmp_path):
    run_dir, page = report_page
    screenshot = run_dir / "screenshot.png"
    size = f"--window-size={WINDOW[0]},{WINDOW[1]}"
    _chromium(tmp_path, page.as_uri(), f"--screenshot={screenshot}", size)
    width, height, pixels = _png_pixels(screenshot)
    assert (width, height) == WINDOW
    # A blank page compresses to almost nothing and has a handful of byte values.
    assert screenshot.stat().st_size > 50_000
    assert len(set(pixels)) > 200


def test_dom_has_the_verdict_the_plots_and_the_checks(report_page, tmp_path):
    _, page = report_page
    result = _chromium(tmp_path, page.as_uri(), "--dump-dom")
    dom = result.stdout
    assert re.search(r'<header id="verdict" class="verdict verdict-error">', dom)
    assert len(re.findall(r"<svg\b", dom)) == 6
    assert len(re.findall(r'<table class="checks">', dom)) == 2
    assert "<script" not in dom
    assert _console_lines(result.stderr) == []


def test_the_console_check_sees_a_page_that_logs(tmp_path):
    noisy = tmp_path / "noisy.html"
    noisy.write_text("<!DOCTYPE html><script>console.error('boom'); undefined_call();</script>")
    lines = _console_lines(_chromium(tmp_path, noisy.as_uri(), "--dump-dom").stderr)
    assert any("boom" in line for line in lines)
    assert any("Uncaught" in line for line in lines)
