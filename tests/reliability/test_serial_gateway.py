"""The quick plan through a real serial gateway: Debian's ser2net serving the emulated unit's
port as RFC 2217, the bench on pyserial's `rfc2217://` client, as labs reach their units.

ser2net cannot set modem lines on a port that has none (a pty, many USB adapters), so the
client must not wait for them: `ign_set_control` (README, "Pointing it at real hardware").
"""

from __future__ import annotations

import contextlib
import shutil
import socket
import subprocess
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

from protocol.link import Link, LinkError
from tests.reliability.bench_setup import (
    FIXTURES,
    GOOD_PROFILE,
    LIMITS,
    assert_good_unit_passed,
    bench_args,
    emulator,
    run_in_process,
    the_report,
    write_station,
    write_toml,
)
from tests.system_services import unavailable

pytestmark = pytest.mark.e2e

# ser2net is the slowest link in the chain (a telnet hop and its own buffering): a time scale
# at which its latency stays far below the unit's timings.
GATEWAY_TIME_SCALE = 300.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def ser2net(device: str, tmp_path: Path) -> Iterator[int]:
    """ser2net serving `device` as RFC 2217 on a loopback port; yields the port."""
    binary = shutil.which("ser2net") or shutil.which("ser2net", path="/usr/sbin:/sbin")
    if binary is None:
        unavailable("ser2net is not installed (Debian package ser2net)")
    port = free_port()
    config = tmp_path / "ser2net.yaml"
    config.write_text(
        "connection: &unit0\n"
        f"  accepter: telnet(rfc2217),tcp,127.0.0.1,{port}\n"
        f"  connector: serialdev,{device},115200n81,local\n",
        encoding="utf-8",
    )
    gateway = subprocess.Popen(
        [binary, "-n", "-c", str(config), "-P", str(tmp_path / "ser2net.pid")],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 10
        while True:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
                break
            if gateway.poll() is not None or time.monotonic() > deadline:
                output = gateway.communicate()[0] if gateway.poll() is not None else ""
                pytest.fail(f"ser2net did not listen on {port}: {output}")
            time.sleep(0.05)
        yield port
    finally:
        gateway.terminate()
        gateway.wait(timeout=10)


def quick_plan(tmp_path: Path) -> Path:
    """The shipped quick plan with the limits a good unit meets over five orientations with
    certainty (bench_setup.LIMITS says why): this test is about the line, not the unit."""
    plan = tomllib.loads((FIXTURES / "plans" / "quick.toml").read_text(encoding="utf-8"))
    return write_toml(tmp_path / "quick.toml", {**plan, "limits": LIMITS})


def test_the_quick_plan_passes_through_ser2net_rfc2217(tmp_path):
    plan = quick_plan(tmp_path)
    out = tmp_path / "out"
    with (
        emulator([GOOD_PROFILE], time_scale=GATEWAY_TIME_SCALE, power_on=False) as handle,
        ser2net(handle.unit_ports[0], tmp_path) as port,
    ):
        url = f"rfc2217://127.0.0.1:{port}?ign_set_control&timeout=3"
        station = write_station(
            tmp_path / "station.toml", handle.table_url, [url], time_scale=GATEWAY_TIME_SCALE
        )
        code, stderr = run_in_process(bench_args(plan, out, "--station", str(station)))
    report, _ = the_report(out)
    assert_good_unit_passed(code, report)
    assert report["units"][0]["serial"] == "NF-0001", stderr
    # Every orientation of the plan was measured through the gateway, none lost on the way.
    measured = [m for m in report["units"][0]["measurements"] if m["step"] == "orientation"]
    assert len(measured) == 5


def test_a_gateway_url_without_ign_set_control_is_refused_with_what_to_add(tmp_path):
    with (
        emulator([GOOD_PROFILE], time_scale=GATEWAY_TIME_SCALE, power_on=False) as handle,
        ser2net(handle.unit_ports[0], tmp_path) as port,
        pytest.raises(LinkError) as refused,
    ):
        Link(f"rfc2217://127.0.0.1:{port}?timeout=1")
    assert "waiting for option 'control'" in str(refused.value)
    assert "?ign_set_control" in str(refused.value)
