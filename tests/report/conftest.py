"""Keep Rerun's first-use notice and settings out of the home directory."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _rerun_home(tmp_path_factory: pytest.TempPathFactory):
    home = tmp_path_factory.mktemp("rerun-home")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XDG_CONFIG_HOME", str(home / "config"))
        patch.setenv("XDG_DATA_HOME", str(home / "data"))
        yield
