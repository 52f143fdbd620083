"""Characters XML cannot carry, or that reorder text, become visible escapes; others stay."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from hypothesis import given, settings
from hypothesis import strategies as st

from bench.report import printable, printable_tree


def test_control_characters_become_visible_escapes():
    assert printable("a\x07b\x1b[31m\x00") == "a\\x07b\\x1b[31m\\x00"
    assert printable("\x7f\x85") == "\\x7f\\x85"
    assert printable("evil\u202etxt") == "evil\\u202etxt"


def test_tab_newline_and_ordinary_text_are_kept():
    text = "serial\tNF-42\nline 2\r° ± σ <b> \"'"
    assert printable(text) == text


def test_tree_keys_and_values_are_cleaned_and_other_types_kept():
    tree = {"k\x01": ["v\x02", 1, 2.5, None, True, {"x": "\x1b"}]}
    assert printable_tree(tree) == {"k\\x01": ["v\\x02", 1, 2.5, None, True, {"x": "\\x1b"}]}


@settings(max_examples=200, deadline=None)
@given(st.text())
def test_any_text_becomes_well_formed_xml(text):
    """The XML parser is the judge: whatever a unit sends, the document stays well formed."""
    element = ET.Element("t", {"a": printable(text)})
    element.text = printable(text)
    parsed = ET.fromstring(ET.tostring(element, encoding="unicode"))
    # XML 1.0 section 2.11: a parser reports every line end as a single newline.
    assert (parsed.text or "") == printable(text).replace("\r\n", "\n").replace("\r", "\n")
