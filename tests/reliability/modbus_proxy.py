"""A Modbus TCP proxy on 127.0.0.1 that fails requests on demand: swallowed (the client times
out) or answered with an exception reply in the table's name.

It parses the MBAP header (transaction id, protocol id, length, unit id) of each request so
that it fails whole requests, never half of one; replies are copied as they come.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
from typing import Literal

Failure = Literal["drop", "exception"]
_MBAP = struct.Struct(">HHHB")
SERVER_DEVICE_FAILURE = 4


class ModbusFaultProxy:
    def __init__(self, target_host: str, target_port: int):
        self._target = (target_host, target_port)
        self._server = socket.create_server(("127.0.0.1", 0))
        self.url = f"tcp://127.0.0.1:{self._server.getsockname()[1]}"
        self._lock = threading.Lock()
        self._failing: Failure | None = None
        self._to_fail = 0
        self.failed = 0  # requests failed so far
        self._sockets: list[socket.socket] = [self._server]
        threading.Thread(target=self._accept, daemon=True).start()

    def fail_next(self, requests: int, how: Failure) -> None:
        """Fail the next `requests` requests, then pass everything again."""
        with self._lock:
            self._failing, self._to_fail = how, requests

    def close(self) -> None:
        for sock in self._sockets:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            table = socket.create_connection(self._target)
            self._sockets += [client, table]
            threading.Thread(target=self._requests, args=(client, table), daemon=True).start()
            threading.Thread(target=self._copy, args=(table, client), daemon=True).start()

    def _failure(self) -> Failure | None:
        with self._lock:
            if not self._to_fail:
                return None
            self._to_fail -= 1
            self.failed += 1
            return self._failing

    def _requests(self, client: socket.socket, table: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while True:
                header = _read_exactly(client, _MBAP.size)
                transaction, protocol, length, unit = _MBAP.unpack(header)
                pdu = _read_exactly(client, length - 1)
                how = self._failure()
                if how == "exception":
                    reply = bytes([pdu[0] | 0x80, SERVER_DEVICE_FAILURE])
                    client.sendall(_MBAP.pack(transaction, protocol, 3, unit) + reply)
                elif how is None:
                    table.sendall(header + pdu)

    @staticmethod
    def _copy(source: socket.socket, sink: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := source.recv(4096):
                sink.sendall(data)


def _read_exactly(sock: socket.socket, count: int) -> bytes:
    data = b""
    while len(data) < count:
        chunk = sock.recv(count - len(data))
        if not chunk:
            raise OSError("connection closed")
        data += chunk
    return data
