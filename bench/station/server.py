"""The station's web server: the page, its event stream, the run files, and four actions.

Built on the standard library's ThreadingHTTPServer: the station serves one page to a few
browsers on a line, and every request is short except the event streams, which each hold a
thread. A follower thread reads the current run's journal every POLL_S and, when anything
changed, renders the changed parts of the page (the same templates as the first page) and
wakes the streams.
"""

from __future__ import annotations

import contextlib
import functools
import hmac
import json
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import jinja2

from bench.run.identity import serial_problem
from bench.run.prompts import ANSWERS_NAME
from bench.safe_names import printable
from bench.station import history
from bench.station.files import content_type, run_file
from bench.station.launcher import RunCommand, interrupt
from bench.station.runs import FollowedRun, newest_run, open_prompt, report_of
from bench.station.view import run_view, slot_views

POLL_S = 0.05
# Without a run of ours to watch, a run started elsewhere is looked for this often.
RESCAN_S = 1.0
HEARTBEAT_S = 15.0
MAX_FORM_BYTES = 16_384
TEMPLATE = "station.html.j2"
PARTS = "station_parts.html.j2"
PAGE_POLICY = (
    "default-src 'none'; style-src 'unsafe-inline'; script-src 'unsafe-inline'; "
    "connect-src 'self'; img-src data:; form-action 'self'; frame-ancestors 'none'"
)
REPORT_POLICY = "default-src 'none'; style-src 'unsafe-inline'; img-src data:"


@dataclass
class StationConfig:
    name: str
    slots: list[int]
    plans: list[Path]
    out_dir: Path
    db_url: str
    runs: RunCommand
    token: str | None = None
    plan_names: list[str] = field(default_factory=list)


class Station:
    """The state the page shows, kept current by `follow()` on its own thread."""

    def __init__(self, config: StationConfig):
        self.config = config
        self.run: FollowedRun | None = newest_run(config.out_dir)
        self.starting_since: float | None = None
        self.message = ""  # a run that could not start says why here
        self.version = 0
        self.fragments: dict[str, Any] = {}
        self.changed = threading.Condition()
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self._busy = False
        self._render()

    # ------------------------------------------------------------------ following

    def follow(self) -> None:
        last_scan = 0.0
        while not self._stop.wait(POLL_S):
            with self._lock:
                busy = self.config.runs.busy()
                changed = busy != self._busy  # Start waits for the last run's process to end
                self._busy = busy
                now = time.monotonic()
                if self.starting_since is not None or now - last_scan > RESCAN_S:
                    last_scan = now
                    changed |= self._look_for_newer_run()
                if self.run is not None and self.starting_since is None:
                    status = self.run.status()
                    with contextlib.suppress(OSError):
                        changed |= self.run.poll()
                    changed |= status != self.fragments.get("status")
                    # The report comes after the journal's end: show its link when it is there.
                    changed |= (
                        self.run.ended
                        and not self.fragments["finished"]
                        and report_of(self.run.folder(self.config.out_dir)) is not None
                    )
                if self.starting_since is not None and not busy:
                    changed |= self._start_failed()
                if changed:
                    self._render()

    def _look_for_newer_run(self) -> bool:
        newest = newest_run(self.config.out_dir)
        if newest is None or (self.run is not None and newest.run_id <= self.run.run_id):
            if newest is not None:
                newest.close()
            return False
        if self.run is not None:
            self.run.close()
        self.run, self.starting_since, self.message = newest, None, ""
        return True

    def _start_failed(self) -> bool:
        """The run process ended before its run folder showed: its log says why."""
        if self._look_for_newer_run():
            return True
        logs = sorted(self.config.out_dir.glob(".station/run-*.log"))
        last = logs[-1].read_text(encoding="utf-8", errors="replace").strip() if logs else ""
        self.message = printable(last.splitlines()[-1]) if last else "the run did not start"
        self.starting_since = None
        return True

    def stop(self) -> None:
        self._stop.set()

    # ------------------------------------------------------------------ rendering

    def _render(self) -> None:
        module = template_module()
        run = self.run if self.starting_since is None else None
        views = slot_views(run, self.config.slots)
        view = run_view(run)
        if self.starting_since is not None:
            view["status"] = "starting"
            for slot in views:
                slot["state"] = "starting"
        report = report_of(run.folder(self.config.out_dir)) if run and run.ended else None
        self.fragments = {
            "status": view["status"] if self.starting_since is None else "starting",
            # Markup (escaped already): the page inserts them as they are, the stream as text.
            "slots": [module.slot_live(slot) for slot in views],
            "prompt": module.prompt_dialog(view["prompt"]),
            "banner": module.banner(view, self.message, self._report_url(report)),
            "controls": self.controls(view),
            # The report is written (or the run was cut short): history and line view change.
            "finished": report is not None or (view["status"] == "interrupted" and not run.ended),
        }
        with self.changed:
            self.version += 1
            self.changed.notify_all()

    def _report_url(self, report: Path | None) -> str | None:
        if report is None:
            return None
        relative = report.relative_to(self.config.out_dir.resolve())
        return "/runs/" + "/".join(relative.parts)

    def controls(self, view: dict[str, Any]) -> dict[str, bool]:
        status = view["status"]
        idle = not self._busy
        return {
            "start": idle and status in ("idle", "done", "interrupted", "stopped"),
            "abort": status in ("running", "waiting"),
            "resume": idle and status in ("interrupted", "stopped"),
        }

    def page_context(self, serial_filter: str) -> dict[str, Any]:
        with self._lock:
            db = self.config.db_url
            rows = history.history(db, serial_filter or None)
            for row in rows or []:
                row["report"] = history.report_link(self.config.out_dir, row["run_id"])
            return {
                "station": self.config,
                "fragments": self.fragments,
                "history": rows,
                "line": history.line_view(db),
                "serial_filter": serial_filter,
            }

    # ------------------------------------------------------------------ actions

    def start(self, plan_index: int, serials: Sequence[str], operator: str | None) -> str | None:
        with self._lock:
            if self.config.runs.busy() or self.fragments["status"] in ("running", "waiting"):
                return "a run is in progress"
            if not 0 <= plan_index < len(self.config.plans):
                return "no such plan"
            scanned = list(serials) if any(serials) else []
            self.config.runs.start(self.config.plans[plan_index], scanned, operator)
            self.starting_since = time.monotonic()
            self.message = ""
            self._render()
            return None

    def abort(self) -> str | None:
        with self._lock:
            if self.run is None or not interrupt(self.run.pid):
                return "no run to abort"
            return None

    def resume(self) -> str | None:
        with self._lock:
            run = self.run
            if run is None or run.status() not in ("interrupted", "stopped") or self._busy:
                return "no interrupted run to resume"
            folder = run.folder(self.config.out_dir)
            if folder is None:
                return "the run's folder is gone"
            self.config.runs.resume(folder)
            return None

    def answer(self, prompt: str, button: str, operator: str | None) -> str | None:
        with self._lock:
            run = self.run
            open_one = open_prompt(run.state) if run is not None else None
            if open_one is None or open_one["id"] != prompt or button not in open_one["buttons"]:
                return "no such prompt open"
            folder = run.folder(self.config.out_dir) if run is not None else None
            if folder is None:
                return "the run's folder is gone"
            line = json.dumps({"prompt": prompt, "button": button, "operator": operator})
            with (folder / ANSWERS_NAME).open("a", encoding="utf-8") as answers:
                answers.write(line + "\n")
            return None


@functools.cache
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("bench", "templates"),
        autoescape=True,  # every device and operator string is data
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def template_module() -> Any:
    """The page template's macros: each live part of the page, rendered alone."""
    return _environment().get_template(PARTS).module


def render_page(context: dict[str, Any]) -> str:
    return _environment().get_template(TEMPLATE).render(**context)


def checked_serial(text: str) -> str:
    """A scanned serial from the form: what a barcode reader types, checked as --serial is."""
    serial = text.strip()
    problem = serial_problem(serial)
    if problem:
        raise ValueError(f"serial {printable(serial)!r}: {problem}")
    return serial


class Handler(BaseHTTPRequestHandler):
    station: Station  # set on the subclass made by make_server
    server_version = "northbench-station"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:
        pass  # the page is polled by nobody; an access log would only fill the terminal

    # ------------------------------------------------------------------ GET

    def do_GET(self) -> None:
        parts = urlsplit(self.path)
        if parts.path == "/":
            query = parse_qs(parts.query)
            serial = query.get("serial", [""])[0][:64]
            context = self.station.page_context(serial)
            context["token"] = self._token_from(query.get("token", [""])[0])
            self._send(HTTPStatus.OK, render_page(context).encode(), "text/html; charset=utf-8")
        elif parts.path == "/events":
            self._events()
        elif parts.path.startswith("/runs/"):
            path = run_file(self.station.config.out_dir, parts.path.removeprefix("/runs/"))
            if path is None:
                self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")
            else:
                self._send(HTTPStatus.OK, path.read_bytes(), content_type(path), REPORT_POLICY)
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")

    def _token_from(self, given: str) -> str:
        """The token for the page's forms, only to a browser that already showed it."""
        expected = self.station.config.token
        if expected is None:
            return ""
        return given if hmac.compare_digest(given.encode(), expected.encode()) else ""

    def _events(self) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        station = self.station
        seen = -1
        try:
            while True:
                with station.changed:
                    station.changed.wait_for(lambda seen=seen: station.version != seen, HEARTBEAT_S)
                    version, fragments = station.version, station.fragments
                if version == seen:
                    self.wfile.write(b": keep-alive\n\n")
                else:
                    seen = version
                    data = json.dumps({"version": version, **fragments})
                    self.wfile.write(f"data: {data}\n\n".encode())
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True

    # ------------------------------------------------------------------ POST

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_FORM_BYTES:
            self._reply(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, "form too large")
            return
        form = {
            key: values[0]
            for key, values in parse_qs(self.rfile.read(length).decode("utf-8", "replace")).items()
        }
        if not self._allowed(form):
            self._reply(HTTPStatus.FORBIDDEN, "token required")
            return
        operator = form.get("operator", "").strip()[:64] or None
        action = urlsplit(self.path).path
        station = self.station
        if action == "/start":
            try:
                serials = [
                    checked_serial(form.get(f"serial-{slot}", "")) for slot in station.config.slots
                ]
                plan = int(form.get("plan", "0"))
            except ValueError as exc:
                self._reply(HTTPStatus.BAD_REQUEST, str(exc))
                return
            problem = station.start(plan, serials, operator)
        elif action == "/abort":
            problem = station.abort()
        elif action == "/resume":
            problem = station.resume()
        elif action == "/answer":
            problem = station.answer(form.get("prompt", ""), form.get("button", ""), operator)
        else:
            self._reply(HTTPStatus.NOT_FOUND, "no such action")
            return
        self._reply(HTTPStatus.CONFLICT if problem else HTTPStatus.OK, problem or "ok")

    def _allowed(self, form: dict[str, str]) -> bool:
        """The token when the station has one (constant-time); and never a form sent from
        another site's page (a browser names the page's origin on every POST)."""
        origin = self.headers.get("Origin")
        if origin and urlsplit(origin).netloc != self.headers.get("Host"):
            return False
        expected = self.station.config.token
        if expected is None:
            return True
        given = form.get("token") or self.headers.get("X-Station-Token") or ""
        return hmac.compare_digest(given.encode(), expected.encode())

    def _reply(self, status: HTTPStatus, text: str) -> None:
        body = json.dumps({"ok": status == HTTPStatus.OK, "message": text}).encode()
        self._send(status, body, "application/json")

    def _send(self, status: HTTPStatus, body: bytes, kind: str, policy: str = PAGE_POLICY) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Content-Security-Policy", policy)
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)


def make_server(station: Station, host: str, port: int) -> ThreadingHTTPServer:
    handler = type("StationHandler", (Handler,), {"station": station})
    server = ThreadingHTTPServer((host, port), handler)
    server.daemon_threads = True
    return server
