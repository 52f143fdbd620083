"""northbench: hardware-in-the-loop test bench for an all-attitude gyro north finder."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("northbench")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
