"""docs/ARCHITECTURE.md names only what exists: every file path and every dotted name of the
bench in backticks (`bench/run/steps/motion.py`, `bench.run.records.MeasurementRecord`) is found
in the checkout or imports. A module renamed without the document fails here."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "ARCHITECTURE.md"
TOP = ("bench", "protocol", "tests", "docs", "benchmarks", "fixtures", "reports")
QUOTED = re.compile(r"`([^`\s]+)`")
PATH = re.compile(rf"^(?:{'|'.join(TOP)})/[\w./-]*$")
DOTTED = re.compile(r"^(?:bench|protocol)(?:\.\w+)+$")


def quoted_names() -> list[str]:
    return sorted({name.rstrip(",.:;") for name in QUOTED.findall(DOC.read_text())})


def resolves(dotted: str) -> bool:
    """A module, or a module's attribute (a class, a function, a class's member)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            target: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            if not hasattr(target, attribute):
                return False
            target = getattr(target, attribute)
        return True
    return False


def test_the_document_names_paths_and_dotted_names() -> None:
    names = quoted_names()
    assert sum(bool(PATH.match(n)) for n in names) >= 20
    assert sum(bool(DOTTED.match(n)) for n in names) >= 5


@pytest.mark.parametrize("name", [n for n in quoted_names() if PATH.match(n)])
def test_named_path_exists(name: str) -> None:
    assert (ROOT / name.rstrip("/")).exists(), f"docs/ARCHITECTURE.md names {name}, not found"


@pytest.mark.parametrize("name", [n for n in quoted_names() if DOTTED.match(n)])
def test_named_module_or_attribute_imports(name: str) -> None:
    assert resolves(name), f"docs/ARCHITECTURE.md names {name}, which does not import"
