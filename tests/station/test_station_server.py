"""The station's server without a browser: a killed server does not stop its run, a new one
shows it; no request reaches a file outside the run folders; changes need the token."""

from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest

from bench.run.journal import JOURNAL_NAME
from tests.station.station_helpers import (
    FIXTURES,
    emulated,
    running_station,
    start_station,
    stop_station,
)

pytestmark = pytest.mark.e2e


def test_a_killed_server_leaves_its_run_to_finish_and_a_new_server_shows_it(tmp_path):
    out = tmp_path / "out"
    first = start_station(out, *emulated("good", time_scale=300))
    try:
        assert first.post("/start", plan="0")[0] == 200
        deadline = time.monotonic() + 60
        while not any(run.state.units and run.state.units[0].measurements for run in first.runs()):
            assert time.monotonic() < deadline, "the run never measured"
            time.sleep(0.1)
        first.process.send_signal(signal.SIGKILL)
        first.process.wait(10)
        report = first.report(timeout_s=90)  # the run goes on without its server
        assert report["verdict"] == "pass" and report["complete"] is True
        with running_station(out, "--emulate", "--time-scale=300") as second:
            status, body = second.get("/")
            assert status == 200
            page = body.decode()
            live = re.search(r'id="live-0"[^>]*>(.*?)</div>\s*</section>', page, re.S)
            assert live is not None
            assert "PASS" in live.group(1) and report["run_id"] in page
    finally:
        stop_station(first)


TRAVERSALS = [
    "/runs/../../secret.txt",
    "/runs/%2e%2e/%2e%2e/secret.txt",
    "/runs/%2E%2E%2Fsecret.txt",
    "/runs/NF-1/..%2f..%2fsecret.txt",
    "/runs/%2fetc%2fpasswd",
    "/runs//etc/passwd",
    "/runs/NF-1/20261217T000000Z-abcdef/..%2f..%2f..%2fsecret.txt",
    "/runs/NF-1/20261217T000000Z-abcdef/link.txt",  # a symlink out of the run folder
    "/runs/NF-1/20261217T000000Z-abcdef/%00report.html",
    "/runs/NF-1/not-a-run/report.html",
    "/runs/NF-1/20261217T000000Z-abcdef",
    "/runs/.station/emulator.log",
    "/../secret.txt",
]


def test_no_request_reaches_a_file_outside_the_run_folders(tmp_path):
    out = tmp_path / "out"
    run_dir = out / "NF-1" / "20261217T000000Z-abcdef"
    run_dir.mkdir(parents=True)
    (run_dir / JOURNAL_NAME).write_text("")
    (run_dir / "report.html").write_text("<p>the report</p>")
    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET")
    (out / "secret.txt").write_text("SECRET")
    (not_a_run := out / "NF-1" / "not-a-run").mkdir()
    (not_a_run / "report.html").write_text("SECRET")
    os.symlink(secret, run_dir / "link.txt")
    lab = FIXTURES / "stations" / "lab-example.toml"  # no emulator: nothing is started
    with running_station(out, f"--station={lab}") as station:
        assert station.get("/runs/NF-1/20261217T000000Z-abcdef/report.html") == (
            200,
            b"<p>the report</p>",
        )
        for path in TRAVERSALS:
            status, body = station.get(path)
            assert status == 404 and b"SECRET" not in body, path


def test_changes_need_the_token_when_the_station_has_one(tmp_path):
    lab = FIXTURES / "stations" / "lab-example.toml"
    with running_station(tmp_path / "out", f"--station={lab}", "--token=s3cret") as station:
        assert station.post("/abort")[0] == 403
        assert station.post("/abort", token="wrong")[0] == 403
        status, reply = station.post("/abort", token="s3cret")
        assert (status, reply["message"]) == (409, "no run to abort")
        # The page offers its forms' token only to a browser that came with it.
        assert b"s3cret" not in station.get("/")[1]
        assert b'data-token="s3cret"' in station.get("/?token=s3cret")[1]


def test_another_host_than_loopback_gets_a_generated_token(tmp_path):
    from bench.station.cli import build_parser, token_for

    args = build_parser().parse_args(["--station=x.toml", "--host=192.0.2.1"])
    token, generated = token_for(args)
    assert token and token == generated and len(token) >= 24
    args = build_parser().parse_args(["--station=x.toml"])
    assert token_for(args) == (None, None)
    args = build_parser().parse_args(["--station=x.toml", "--host=::", "--token=t"])
    assert token_for(args) == ("t", None)


def test_a_hostile_serial_stays_text_on_the_page(tmp_path):
    lab = FIXTURES / "stations" / "lab-example.toml"
    with running_station(tmp_path / "out", f"--station={lab}") as station:
        status, reply = station.post("/start", **{"serial-0": "<script>x</script>"})
        assert status == 400 and "16 printable" in reply["message"]
    json.dumps(reply)  # the message is data, returned as JSON
