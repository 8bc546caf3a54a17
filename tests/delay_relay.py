"""A TCP relay that delays every byte by a fixed time in each direction: a slow link for tests.

This machine's kernel has no netem, so the many-hosts test puts this relay between each network
namespace and the router to add latency (packet loss comes from iptables on the veth).

Rules:
1. Each ``--listen HOST:PORT`` (port 0: the OS picks) accepts connections and forwards each one
   to ``--to HOST:PORT``. Bytes read at time t are written on at t + delay, in order; the delay
   is one way, so a round trip through the relay takes at least twice the delay.
2. Bytes in flight (at most the delay times the link's rate) wait in memory; the relay never
   drops, reorders or invents a byte. A side that closes or resets closes the other.
3. Readiness is one line, ``READY relay <listen>=<host:port> ...`` with the ports bound; it
   exits 0 on SIGINT or SIGTERM.

Usage:
    python -m tests.delay_relay --to 127.0.0.1:7447 --delay 0.05 --listen 10.0.0.1:0
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time

#: Bytes read per chunk.
CHUNK = 65536


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                delay: float) -> None:
    """Copies ``reader`` to ``writer``, each chunk written ``delay`` seconds after it was read."""
    queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

    async def read() -> None:
        while True:
            data = await reader.read(CHUNK)
            await queue.put((time.monotonic() + delay, data))
            if not data:
                return

    async def write() -> None:
        while True:
            due, data = await queue.get()
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            if not data:
                return
            writer.write(data)
            await writer.drain()

    reading = asyncio.ensure_future(read())
    try:
        await write()
    finally:
        reading.cancel()
        with contextlib.suppress(asyncio.CancelledError, ConnectionError):
            await reading
        writer.close()


async def _serve(listens: list[tuple[str, int]], to: tuple[str, int], delay: float) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    links: set[asyncio.Task[None]] = set()

    async def accept(down_r: asyncio.StreamReader, down_w: asyncio.StreamWriter) -> None:
        try:
            up_r, up_w = await asyncio.open_connection(*to)
        except OSError:
            down_w.close()
            return
        pumps = [asyncio.ensure_future(_pump(down_r, up_w, delay)),
                 asyncio.ensure_future(_pump(up_r, down_w, delay))]
        done, pending = await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
        failed = any(t.exception() is not None for t in done)
        for task in pending:  # a clean end closed the other socket too; a reset cancels
            if failed:
                task.cancel()
            with contextlib.suppress(ConnectionError, asyncio.CancelledError):
                await task

    def on_connect(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.ensure_future(accept(reader, writer))
        links.add(task)
        task.add_done_callback(links.discard)

    servers = [await asyncio.start_server(on_connect, host, port) for host, port in listens]
    bound = [f"{h}:{p}={s.sockets[0].getsockname()[0]}:{s.sockets[0].getsockname()[1]}"
             for (h, p), s in zip(listens, servers, strict=True)]
    print("READY relay " + " ".join(bound), flush=True)
    await stop.wait()
    for server in servers:
        server.close()
    for task in list(links):
        task.cancel()
    await asyncio.gather(*links, return_exceptions=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.delay_relay", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", type=_host_port, action="append", required=True,
                        metavar="HOST:PORT", help="address to accept on (repeatable; port 0: any)")
    parser.add_argument("--to", type=_host_port, required=True, metavar="HOST:PORT",
                        help="address every connection is forwarded to")
    parser.add_argument("--delay", type=float, required=True, metavar="SECONDS",
                        help="one-way delay added in each direction")
    args = parser.parse_args(argv)
    if not args.delay >= 0:
        parser.error(f"--delay must be >= 0, got {args.delay}")
    asyncio.run(_serve(args.listen, args.to, args.delay))
    return 0


if __name__ == "__main__":
    sys.exit(main())
