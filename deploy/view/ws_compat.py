"""The live view's front door: one port for ``foxglove.sdk.v1`` and ``foxglove.websocket.v1``.

The foxglove-sdk server accepts only the ``foxglove.sdk.v1`` WebSocket subprotocol and answers
HTTP 400 to clients that offer only ``foxglove.websocket.v1``: ``@foxglove/ws-protocol``'s
``FoxgloveClient`` as shipped, Lichtblick before late 2025, older Foxglove apps. Both names
stand for the same wire protocol (the ws-protocol spec), so this front door accepts either.

Rules:
1. It listens on the port the user asked for and relays each TCP connection, byte for byte,
   to the SDK server on an ephemeral port of 127.0.0.1. Only the opening HTTP handshake is
   rewritten: a request that offers ``foxglove.websocket.v1`` but not ``foxglove.sdk.v1`` is
   passed on offering ``foxglove.sdk.v1``, and the answer's ``Sec-WebSocket-Protocol`` is
   given back as ``foxglove.websocket.v1`` (the accept key depends only on the client's key).
   Frames after the handshake are never looked at.
2. One daemon thread accepts; each connection has two relay threads. ``close()`` stops
   accepting and shuts every relayed connection.
"""

from __future__ import annotations

import contextlib
import re
import socket
import threading

LEGACY = "foxglove.websocket.v1"
CURRENT = "foxglove.sdk.v1"
#: Largest HTTP handshake read before it is passed on as it is.
MAX_HEADER = 64 * 1024
_PROTOCOL = re.compile(rb"^(sec-websocket-protocol:[ \t]*)([^\r\n]*)", re.IGNORECASE | re.MULTILINE)


def _read_head(sock: socket.socket) -> bytes:
    """Reads until the end of the HTTP head (or EOF, or ``MAX_HEADER`` bytes)."""
    data = b""
    while b"\r\n\r\n" not in data and len(data) < MAX_HEADER:
        chunk = sock.recv(4096)
        if not chunk:
            break
        data += chunk
    return data


def rewrite_request(head: bytes) -> tuple[bytes, bool]:
    """``(head, rewritten)``: the request offering ``foxglove.sdk.v1`` where it offered only the
    legacy name (rule 1)."""
    end = head.find(b"\r\n\r\n")
    headers = head if end < 0 else head[:end]
    match = _PROTOCOL.search(headers)
    if match is None:
        return head, False
    offered = [p.strip() for p in match.group(2).decode("latin-1").split(",")]
    if LEGACY not in offered or CURRENT in offered:
        return head, False
    value = ", ".join(CURRENT if p == LEGACY else p for p in offered).encode("latin-1")
    return head[:match.start(2)] + value + head[match.end(2):], True


def rewrite_response(head: bytes) -> bytes:
    """The SDK's answer naming the legacy subprotocol the client asked for (rule 1)."""
    end = head.find(b"\r\n\r\n")
    headers = head if end < 0 else head[:end]
    match = _PROTOCOL.search(headers)
    if match is None or match.group(2).strip() != CURRENT.encode():
        return head
    return head[:match.start(2)] + LEGACY.encode() + head[match.end(2):]


def _pump(src: socket.socket, dst: socket.socket) -> None:
    try:
        while chunk := src.recv(65536):
            dst.sendall(chunk)
    except OSError:
        pass
    finally:
        for sock in (src, dst):
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)


class CompatFrontDoor:
    """Listens on ``host:port`` and relays to the SDK server on ``127.0.0.1:upstream``.

    Args:
        host: Interface to bind.
        port: Port to bind; 0 lets the OS choose (read ``port``).
        upstream: The SDK server's port on 127.0.0.1.

    Raises:
        OSError: when the port cannot be bound.
    """

    def __init__(self, host: str, port: int, upstream: int) -> None:
        #: The SDK server's port (settable: the front door binds first, so a busy port fails
        #: before the SDK server starts).
        self.upstream = upstream
        self._listener = socket.create_server((host, port), reuse_port=False)
        self.port = int(self._listener.getsockname()[1])
        self._lock = threading.Lock()
        self._open: list[socket.socket] = []
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name="foxglove-door", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                client, _addr = self._listener.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        try:
            upstream = socket.create_connection(("127.0.0.1", self.upstream), timeout=10)
            upstream.settimeout(None)
        except OSError:
            client.close()
            return
        with self._lock:
            if self._closed:
                client.close()
                upstream.close()
                return
            self._open += [client, upstream]
        try:
            head, legacy = rewrite_request(_read_head(client))
            upstream.sendall(head)
            if legacy:
                client.sendall(rewrite_response(_read_head(upstream)))
        except OSError:
            for sock in (client, upstream):
                sock.close()
            return
        back = threading.Thread(target=_pump, args=(upstream, client), daemon=True)
        back.start()
        _pump(client, upstream)
        back.join(5)
        with self._lock:
            self._open = [s for s in self._open if s not in (client, upstream)]
        client.close()
        upstream.close()

    def close(self) -> None:
        """Stops accepting and shuts every relayed connection; safe to call twice."""
        with self._lock:
            self._closed = True
            socks, self._open = self._open, []
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)
        self._listener.close()
        for sock in socks:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()
        self._thread.join(5)
