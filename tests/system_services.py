"""System services some tests drive for real (PostgreSQL, Chromium): skip without them,
except in CI, where `.ci/run` installs them and a skip would hide a missing install step."""

from __future__ import annotations

import os
from typing import NoReturn

import pytest


def unavailable(reason: str) -> NoReturn:
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason}; CI must have it (see .ci/run)", pytrace=False)
    pytest.skip(reason)
