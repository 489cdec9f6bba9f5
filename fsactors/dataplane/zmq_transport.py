"""The ``zmq`` transport: PUSH/PULL over ZeroMQ ``ipc``, hosts on one machine only.

For platforms without Unix ``SOCK_SEQPACKET`` (macOS), or chosen with ``FSACTORS_TRANSPORT=zmq``.
Its I/O thread queues what a peer cannot take yet, so a send never waits here; that thread is
also why it costs more per hop than :mod:`fsactors.dataplane.sockets` (two more thread wake-ups
per hop).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import zmq

from fsactors.dataplane.framing import pack_parts, unpack_parts

log = logging.getLogger(__name__)


def endpoint(ipc_dir: str | Path, host: str) -> str:
    """The inbox endpoint of ``host`` (short: ipc paths are limited to ~100 bytes)."""
    return f"ipc://{Path(ipc_dir) / host}.sock"


class ZmqInbox:
    """The PULL socket a host receives everything on (the ``zmq`` transport)."""

    def __init__(self, ipc_dir: str | Path, host: str, token: bytes = b""):
        # (token: the run's, for TCP; ipc connections cannot come from another machine)
        ctx = zmq.Context.instance()
        path = Path(ipc_dir) / f"{host}.sock"
        if path.exists():
            path.unlink()  # a previous incarnation of this host
        self.sock = ctx.socket(zmq.PULL)
        self.sock.setsockopt(zmq.RCVHWM, 0)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.bind(endpoint(ipc_dir, host))
        self.bad_frames = 0  # frames that were not pack_parts frames (dropped)
        self.refused = 0  # (ipc only: no connection to refuse; kept so both inboxes report alike)
        self.poller = zmq.Poller()
        self.poller.register(self.sock, zmq.POLLIN)

    def listen_tcp(self, ip: str) -> tuple[str, int]:
        raise ValueError("the zmq transport reaches hosts on this machine only: use the "
                         "sockets transport (FSACTORS_TRANSPORT=sockets) across machines")

    def recv(self, timeout_ms: float | None) -> list[bytes] | None:
        """One message's parts, or None after ``timeout_ms`` (None: block) or for a frame
        that is not a data-plane frame (counted in ``bad_frames``)."""
        if timeout_ms is not None and timeout_ms <= 0:
            try:  # what is queued already: cheaper than a poll(0) and a recv
                frame = self.sock.recv(zmq.NOBLOCK, copy=True)
            except zmq.Again:
                return None
        else:
            # round up: a sub-millisecond wait must not become poll(0) and spin to the deadline
            if timeout_ms is not None and not self.poller.poll(math.ceil(timeout_ms)):
                return None
            frame = self.sock.recv(copy=True)
        try:
            return unpack_parts(frame)
        except ValueError as e:  # nothing of ours sends these: count, say so once, go on
            self.bad_frames += 1
            if self.bad_frames == 1:
                log.warning("inbox %s: %s", self.sock.LAST_ENDPOINT, e)
            return None

    def buffered(self) -> list[bytes] | None:
        """The next message already queued (libzmq's own queue: no poll), or None."""
        return self.recv(0)

    def close(self) -> None:
        self.sock.close(0)


class ZmqOutlets:
    """PUSH sockets to remote hosts, created on first use (the ``zmq`` transport: its I/O
    thread queues what a peer cannot take yet, so nothing waits here)."""

    def __init__(self, ipc_dir: str | Path, token: bytes = b"", tcp_everywhere: bool = False):
        # (token, tcp_everywhere: for TCP, which this transport does not speak)
        self.ctx, self.ipc_dir = zmq.Context.instance(), ipc_dir
        self._socks: dict[str, zmq.Socket] = {}

    def send(self, host: str, parts: list[bytes]) -> None:
        sock = self._socks.get(host)
        if sock is None:
            sock = self.ctx.socket(zmq.PUSH)
            sock.setsockopt(zmq.SNDHWM, 0)
            sock.setsockopt(zmq.LINGER, 500)
            sock.setsockopt(zmq.IMMEDIATE, 0)
            sock.connect(endpoint(self.ipc_dir, host))
            self._socks[host] = sock
        sock.send(pack_parts(parts), copy=True)

    def retry_in_ms(self) -> float | None:
        return None

    def flush(self) -> None:
        pass

    def set_peers(self, where: dict[str, Any]) -> None:
        """Nothing to do: every host is on this machine (ZmqInbox.listen_tcp refuses others)."""

    def close(self) -> None:
        for s in self._socks.values():
            s.close()
        self._socks.clear()
