"""The HTML report: escaped, self-contained, and showing what the report holds."""

from __future__ import annotations

import copy
import html
import math
import re
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bench.report.html import render_html, tilt_deg, write_html

from .sample import HOSTILE_FIRMWARE, HOSTILE_NAK, HOSTILE_SERIAL, build_sample

# Every element the page may contain; anything else came from the data.
ALLOWED_TAGS = {
    "html", "head", "meta", "title", "style", "body", "header", "footer", "section", "div",
    "span", "ul", "li", "h1", "h2", "h3", "p", "table", "caption", "thead", "tbody", "tr",
    "th", "td", "details", "summary", "svg", "g", "line", "rect", "circle", "polyline", "text",
}  # fmt: skip


class Page(HTMLParser):
    """Tags with their attributes, and the text as a browser would show it (entities decoded)."""

    def __init__(self, document: str):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []
        self.feed(document)

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def run():
    return build_sample()


@pytest.fixture(scope="module")
def page(run):
    return render_html(run.report)


def test_unit_strings_are_escaped_never_markup(page):
    assert "<script" not in page.lower()
    assert html.escape(HOSTILE_SERIAL, quote=False) in page
    parsed = Page(page)
    assert {tag for tag, _ in parsed.tags} <= ALLOWED_TAGS
    text = "".join(parsed.text)
    assert HOSTILE_SERIAL in text
    # The quotes and the <b> of the firmware string come back as text; its controls as escapes.
    assert HOSTILE_FIRMWARE[:12] in text
    assert "\\x07\\x1b[31m\\x00" in text
    assert not re.search(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\u202e]", page)
    assert 'NAK PARAM_RANGE detail "<img src=http://evil.example/x.png>"' in HOSTILE_NAK
    assert 'detail "<img src=http://evil.example/x.png>"' in text


def test_page_has_no_script_and_no_external_resource(page):
    parsed = Page(page)
    assert not any(tag == "script" for tag, _ in parsed.tags)
    for _, attrs in parsed.tags:
        for name, value in attrs.items():
            assert not name.startswith("on")  # no event handlers either
            if name in ("src", "href", "xlink:href", "action", "poster", "data", "srcset"):
                assert not re.match(r"\s*([a-z][a-z0-9+.-]*:|//)", value or "", re.I), value
    style = "".join(re.findall(r"<style>(.*?)</style>", page, re.S))
    assert "@import" not in style and "url(" not in style


def test_verdict_comes_first_and_says_the_run_verdict(run, page):
    parsed = Page(page)
    body = [
        attrs
        for tag, attrs in parsed.tags
        if tag not in ("html", "head", "meta", "title", "style", "body")
    ]
    assert body[0].get("id") == "verdict"
    assert f"verdict-{run.report['verdict']}" in body[0]["class"]
    header = re.search(r'<header id="verdict".*?</header>', page, re.S).group(0)
    assert run.report["verdict"].upper() in header
    for unit in run.report["units"]:
        serial = html.escape(unit["serial"], quote=False)
        assert f"slot {unit['slot']} · {serial} · {unit['verdict'].upper()}" in page


def test_identity_plan_and_bench_are_shown(run, page):
    report = run.report
    for text in (report["plan"]["sha256"], report["bench"]["git_commit"], report["run_id"],
                 report["started"], report["finished"], report["station"]["name"]):  # fmt: skip
        assert text in page
    assert "0x1234abcd, 0x55aa0001" in page  # both boot ids of the unit that rebooted


def _checks_rows(page: str, slot: int) -> list[list[str]]:
    section = re.search(rf'<section class="unit" id="unit-{slot}">.*?</section>', page, re.S).group(
        0
    )
    table = re.search(r'<table class="checks">.*?</table>', section, re.S).group(0)
    rows = re.findall(r'<tr class="check check-[a-z]+">(.*?)</tr>', table, re.S)
    return [
        [
            html.unescape(re.sub(r"<[^>]+>", "", c)).strip()
            for c in re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)
        ]
        for r in rows
    ]


def test_checks_table_lists_every_check_with_its_outcome(run, page):
    for unit in run.report["units"]:
        rows = _checks_rows(page, unit["slot"])
        assert [r[0] for r in rows] == [c["name"] for c in unit["checks"]]
        assert [r[3] for r in rows] == [c["outcome"] for c in unit["checks"]]
        details = [r[4] for r in rows]
        assert details == [c["detail"] for c in unit["checks"]]


def _svgs(page: str) -> list[ET.Element]:
    return [ET.fromstring(s) for s in re.findall(r"<svg\b.*?</svg>", page, re.S)]


def test_plots_parse_as_xml_with_one_point_per_measurement(run, page):
    svgs = _svgs(page)
    assert len(svgs) == 3 * len(run.report["units"])
    for unit, plots in zip(run.report["units"], zip(*[iter(svgs)] * 3, strict=True), strict=True):
        with_error = [m for m in unit["measurements"] if m["error"]["azimuth_deg"] is not None]
        heading, tilt, hist = plots
        assert "heading" in heading.find("title").text and "tilt" in tilt.find("title").text
        assert len(heading.findall(".//circle[@class='point']")) == len(with_error)
        assert len(tilt.findall(".//circle[@class='point']")) == len(with_error)
        assert len(heading.findall(".//g[@class='bands']/line")) == len(with_error)
        counts = [int(bar.get("data-count")) for bar in hist.findall(".//rect[@class='bar']")]
        assert sum(counts) == len(with_error)


def test_raw_table_has_both_positions_of_every_measurement(run, page):
    for unit in run.report["units"]:
        section = re.search(rf'id="unit-{unit["slot"]}">.*?</section>', page, re.S).group(0)
        raw = re.search(r'<table class="raw">.*?</table>', section, re.S).group(0)
        body = raw.split("<tbody>")[1]
        assert body.count("<tr>") == 2 * len(unit["measurements"])
        first = unit["measurements"][0]["raw"][0]
        assert f"{first['gx_dph']:.5f}" in body and f"{first['ay_g']:.6f}" in body


def test_timeline_skipped_and_link_counters_are_shown(run, page):
    assert page.count("</tr>", page.index('id="timeline"')) >= len(run.report["timeline"])
    assert run.report["skipped"][0]["reason"] in page
    assert "header_crc_errors" in page and "retransmissions" in page


def test_an_aborted_run_without_units_still_renders(run):
    report = copy.deepcopy(run.report)
    report.update(units=[], verdict="error", complete=False, finished=None, skipped=[])
    report["error"] = "link lost: <no reply> from slot 1"
    page = render_html(report)
    assert "verdict-error" in page
    assert html.escape(report["error"], quote=False) in page
    assert "nothing was skipped" in page


def test_write_html_writes_the_rendered_page(run, tmp_path):
    path = write_html(run.report, tmp_path / "report.html")
    assert path.read_text(encoding="utf-8") == render_html(run.report)


@settings(max_examples=100, deadline=None)
@given(st.floats(-89, 89), st.floats(-179, 179))
def test_tilt_is_the_angle_between_the_case_z_axis_and_the_vertical(pitch, roll):
    down = Rotation.from_euler("ZYX", [37.0, pitch, roll], degrees=True).apply([0.0, 0.0, 1.0])
    expected = math.degrees(math.acos(max(-1.0, min(1.0, down[2]))))
    assert tilt_deg(pitch, roll) == pytest.approx(expected, abs=1e-6)
