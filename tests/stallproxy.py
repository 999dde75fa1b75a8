"""A loopback TCP proxy that can stall: the connections stay open, no byte flows.

For the tests of a storage server that stops answering mid-run (a network that drops
packets without closing anything): :class:`StallProxy` forwards between its own port on
127.0.0.1 and ``upstream`` until :meth:`StallProxy.stall` is called; from then on it
reads nothing more from either side and forwards nothing (new connections are accepted
and left silent), until it is closed.
"""

from __future__ import annotations

import socket
import threading


class StallProxy:
    """Forward ``127.0.0.1:port`` to ``upstream`` (``(host, port)``) until stalled."""

    def __init__(self, upstream: tuple[str, int]) -> None:
        self.upstream = upstream
        self.stalled = threading.Event()
        self.waiting = threading.Event()  # a byte was held back: its sender waits for an answer
        self.closed = threading.Event()
        self.connections = 0
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = int(self._listener.getsockname()[1])
        self._sockets: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def stall(self) -> None:
        """Stop every byte, in both directions, on every connection old and new."""
        self.stalled.set()

    def close(self) -> None:
        """Close the listener and every connection."""
        self.closed.set()
        for s in [self._listener, *self._sockets]:
            try:
                s.close()
            except OSError:
                pass

    def _accept(self) -> None:
        while not self.closed.is_set():
            try:
                client, _ = self._listener.accept()
            except OSError:
                return
            self.connections += 1
            self._sockets.append(client)
            if self.stalled.is_set():
                continue  # accepted, and silent
            try:
                server = socket.create_connection(self.upstream)
            except OSError:
                client.close()
                continue
            self._sockets.append(server)
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        while not self.closed.is_set():
            try:
                src.settimeout(0.05)
                data = src.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            if self.stalled.is_set():  # held back: the peer waits for it forever
                self.waiting.set()
                self.closed.wait()
                return
            try:
                dst.sendall(data)
            except OSError:
                return
