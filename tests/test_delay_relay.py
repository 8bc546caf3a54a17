"""``tests.delay_relay``, the slow link of the many-hosts test: bytes exact and in order, late.

A real relay process between this test and an echo server on loopback.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time

from tests.procs import Proc

DELAY = 0.03  # s, one way


def _echo_server() -> tuple[socket.socket, threading.Thread]:
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        conn, _ = server.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return server, thread


def _recv_exactly(sock: socket.socket, size: int) -> bytes:
    chunks, got = [], 0
    while got < size:
        chunk = sock.recv(min(65536, size - got))
        assert chunk, "the relay closed the connection early"
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def test_relay_delays_each_way_and_keeps_every_byte_in_order() -> None:
    server, thread = _echo_server()
    with server, Proc([sys.executable, "-m", "tests.delay_relay", "--listen", "127.0.0.1:0",
                       "--to", f"127.0.0.1:{server.getsockname()[1]}", "--delay", str(DELAY)],
                      raw=True) as relay:
        port = int(relay.wait_for(r"^READY relay 127\.0\.0\.1:0=127\.0\.0\.1:(\d+)").group(1))
        with socket.create_connection(("127.0.0.1", port)) as sock:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            rtts = []
            for _ in range(5):
                start = time.monotonic()
                sock.sendall(b"ping")
                assert _recv_exactly(sock, 4) == b"ping"
                rtts.append(time.monotonic() - start)
            blob = os.urandom(2_000_000)
            sender = threading.Thread(target=sock.sendall, args=(blob,))
            sender.start()
            echoed = _recv_exactly(sock, len(blob))
            sender.join()
        assert echoed == blob
        assert min(rtts) >= 2 * DELAY, rtts  # one delay out, one back
        assert relay.stop() == 0, relay.output
    thread.join(5)


def test_relay_refuses_a_bad_address() -> None:
    with Proc([sys.executable, "-m", "tests.delay_relay", "--listen", "nowhere",
               "--to", "127.0.0.1:1", "--delay", "0.01"], raw=True) as relay:
        assert relay.wait(20) == 2
    assert "expected HOST:PORT" in relay.output
