"""The ``sockets`` transport's sending side: connections to remote hosts (Unix or TCP) and the
frames they could not take yet (the wire format: :mod:`fsactors.dataplane.sockets`)."""

from __future__ import annotations

import collections
import errno
import socket
import time
from pathlib import Path

from fsactors.dataplane.framing import pack_parts
from fsactors.dataplane.peers import PeerAddress, machine_id
from fsactors.dataplane.sockets import (FRAME_LEN, LAST, LINGER_S, MORE, PACKET, RETRY_CONNECT_S,
                                        RETRY_FULL_S, SNDBUF)


class _Peer:
    """One connection to a remote host and the frames it could not take yet."""

    __slots__ = ("sock", "stream", "queue", "sent", "retry_at")

    def __init__(self, stream: bool) -> None:
        self.sock: socket.socket | None = None
        self.stream = stream  # TCP: frames as one length-prefixed buffer each
        self.queue: collections.deque[list[bytes]] = collections.deque()  # frames as packets
        self.sent = 0  # Unix: packets of queue[0] sent; TCP: bytes of its one buffer
        self.retry_at = 0.0  # monotonic time of the next attempt


class SockOutlets:
    """Connections to remote hosts, made on first use: over Unix sockets, or over TCP to a host
    the directory (:meth:`set_peers`) places on another machine (or on every one with
    ``tcp_everywhere``, for tests and benchmarks)."""

    def __init__(self, ipc_dir: str | Path, token: bytes = b"", tcp_everywhere: bool = False):
        self.ipc_dir = Path(ipc_dir)
        self.machine = machine_id()
        self._token, self._everywhere = token, tcp_everywhere
        self._peers: dict[str, _Peer] = {}
        self._waiting: set[str] = set()  # hosts with queued frames
        self._where: dict[str, PeerAddress] = {}

    def set_peers(self, where: dict[str, PeerAddress]) -> None:
        """Where the hosts listen; a host that moved gets a new connection."""
        for host, addr in where.items():
            if self._where.get(host) == addr:
                continue
            self._where[host] = addr
            peer = self._peers.get(host)
            if peer is None:
                continue
            self._reset(peer)  # a new incarnation: connect again
            if peer.stream != self._is_tcp(host):  # ... on the other kind of socket
                token = self._pack(LAST + self._token, True)
                peer.stream = not peer.stream
                peer.queue = collections.deque(self._repack(p, peer.stream)
                                               for p in peer.queue if p != token)

    def _is_tcp(self, host: str) -> bool:
        addr = self._where.get(host)
        return addr is not None and addr.tcp is not None and (
            self._everywhere or addr.machine != self.machine)

    @staticmethod
    def _pack(frame: bytes, stream: bool) -> list[bytes]:
        """A frame (led by its flag byte) as what goes on the wire."""
        if stream:
            return [FRAME_LEN.pack(len(frame)) + frame]
        if len(frame) <= PACKET:
            return [frame]
        body = memoryview(frame)[1:]  # split: each packet gets its own flag byte
        step = PACKET - 1
        packets = [MORE + body[i:i + step] for i in range(0, len(body), step)]
        packets[-1] = LAST + packets[-1][1:]
        return packets

    @classmethod
    def _repack(cls, packets: list[bytes], stream: bool) -> list[bytes]:
        if stream:  # from packets
            frame = LAST + b"".join(p[1:] for p in packets)
        else:  # from one length-prefixed buffer
            frame = packets[0][4:]
        return cls._pack(frame, stream)

    def send(self, host: str, parts: list[bytes]) -> None:
        """Send ``parts`` to ``host`` now, or queue them (behind what waits) for a retry."""
        frame = pack_parts(parts, LAST)
        peer = self._peers.get(host)
        if peer is not None and peer.sock is not None and not peer.queue \
                and not peer.stream and len(frame) <= PACKET:
            try:  # the common case: one packet, nothing waiting
                peer.sock.send(frame, socket.MSG_NOSIGNAL)
                return
            except OSError:  # full, or gone: _drain sorts it out
                pass
        if peer is None:
            peer = self._peers[host] = _Peer(self._is_tcp(host))
        peer.queue.append(self._pack(frame, peer.stream))
        if len(peer.queue) == 1 or time.monotonic() >= peer.retry_at:
            self._drain(host, peer)
        if peer.queue:
            self._waiting.add(host)

    def _drain(self, host: str, peer: _Peer) -> None:
        """Send the peer's queue in order until done or the kernel says wait."""
        if peer.sock is None and not self._connect(host, peer):
            return
        sock = peer.sock
        while peer.queue:
            packets = peer.queue[0]
            try:
                if peer.stream:
                    buf = packets[0]
                    while peer.sent < len(buf):
                        peer.sent += sock.send(memoryview(buf)[peer.sent:], socket.MSG_NOSIGNAL)
                else:
                    while peer.sent < len(packets):
                        sock.send(packets[peer.sent], socket.MSG_NOSIGNAL)
                        peer.sent += 1
            except BlockingIOError:  # its queue is full (or TCP still connecting): soon
                peer.retry_at = time.monotonic() + RETRY_FULL_S
                return
            except OSError:  # the peer went away: reconnect (to its next incarnation)
                self._reset(peer)
                return
            peer.queue.popleft()
            peer.sent = 0
        self._waiting.discard(host)

    def _reset(self, peer: _Peer) -> None:
        """Close the peer's connection; a frame half sent on it went with it."""
        if peer.sock is not None:
            peer.sock.close()
            peer.sock = None
        if peer.sent:
            peer.queue.popleft()
            peer.sent = 0
        peer.retry_at = time.monotonic() + RETRY_CONNECT_S

    def _connect(self, host: str, peer: _Peer) -> bool:
        if peer.stream:
            ip, port = self._where[host].tcp
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            err = sock.connect_ex((ip, port))  # completes in the background
            if err not in (0, errno.EINPROGRESS):
                sock.close()
                peer.retry_at = time.monotonic() + RETRY_CONNECT_S
                return False
            peer.queue.appendleft(self._pack(LAST + self._token, True))  # its first frame
        else:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)
            sock.setblocking(False)
            try:
                sock.connect(str(self.ipc_dir / f"{host}.sock"))
            except OSError:  # not bound yet, or not listening (dead, or its backlog is full)
                sock.close()
                peer.retry_at = time.monotonic() + RETRY_CONNECT_S
                return False
        peer.sock = sock
        return True

    def queued(self) -> int:
        """Frames waiting here (not yet taken by the kernel: lost if this process dies)."""
        return sum(len(self._peers[h].queue) for h in self._waiting)

    def retry_in_ms(self) -> float | None:
        """Milliseconds until queued messages are worth another try; None if none wait."""
        if not self._waiting:
            return None
        due = min(self._peers[h].retry_at for h in self._waiting)
        return max(0.0, (due - time.monotonic()) * 1e3)

    def flush(self) -> None:
        """Try again to send what waits (call when :meth:`retry_in_ms` is due)."""
        now = time.monotonic()
        for host in list(self._waiting):
            peer = self._peers[host]
            if now >= peer.retry_at:
                self._drain(host, peer)

    def close(self) -> None:
        """Send what waits for up to ``LINGER_S``, then close (what is sent stays readable)."""
        end = time.monotonic() + LINGER_S
        while (wait := self.retry_in_ms()) is not None and time.monotonic() < end:
            time.sleep(min(wait, 5.0) / 1e3)
            self.flush()
        for peer in self._peers.values():
            if peer.sock is not None:
                peer.sock.close()
        self._peers.clear()
        self._waiting.clear()
