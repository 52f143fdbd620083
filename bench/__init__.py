"""northbench: hardware-in-the-loop test bench for an all-attitude gyro north finder."""

from typing import Any


def __getattr__(name: str) -> Any:
    """`__version__` on first use (PEP 562): importlib.metadata costs every command a tenth
    of a second at start-up, and only a run's report needs the version."""
    if name != "__version__":
        raise AttributeError(f"module 'bench' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("northbench")
    except PackageNotFoundError:  # running from a source tree that was never installed
        value = "0.0.0+unknown"
    globals()["__version__"] = value
    return value
