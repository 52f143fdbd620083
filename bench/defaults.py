"""Where the shipped defaults live: the plans, the ICD table map, the stations and the
emulator's unit profiles.

`fixtures/` at the top of the checkout is their editable source; `bench/fixtures` points at
it, so the wheel carries them as package data and an installed bench finds its defaults
without the checkout, from any folder.
"""

from __future__ import annotations

from pathlib import Path

FIXTURES = Path(__file__).resolve().parent / "fixtures"
