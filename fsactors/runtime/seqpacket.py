"""The data plane's sockets on Linux: Unix ``SOCK_SEQPACKET`` connections, no broker, no thread.

Same contract as the ZeroMQ pair in :mod:`fsactors.runtime.transport` (an inbox bound at a path
derived from the host's name, outlets that connect on first use, queue until the peer is up and
reconnect to a restarted peer, FIFO per sender and receiver, sends that never block), but a send
is one system call from the sending thread straight into the receiver's queue and a receive one
call from the receiving thread: ZeroMQ hands each message to its I/O thread on both sides, two
more thread wake-ups per hop, which on this VM cost more than the hop. Measured here (diagnostic,
six stages in Ray actors at 100 Hz): 0.90-0.92 ms through six ZeroMQ hops, 0.33-0.36 ms through
six of these.

A frame (:func:`~fsactors.runtime.transport.pack_parts`) travels as packets of at most
``PACKET`` bytes, each led by one byte: ``LAST`` for the packet that ends a frame, ``MORE`` for
the others. What the kernel will not take now (the receiver is not reading, or not there yet)
waits in the outlet and is retried on the next send and whenever the owner calls
:meth:`SeqOutlets.flush` (:meth:`SeqOutlets.retry_in_ms` says when that is worth it). Data sent
stays readable after its sender dies, so a killed host loses nothing it had sent.
"""

from __future__ import annotations

import collections
import functools
import logging
import math
import select
import socket
import time
from pathlib import Path

from fsactors.runtime.transport import pack_parts, unpack_parts

PACKET = 1 << 16  # bytes per packet, flag byte included
SNDBUF = 4 << 20  # asked per connection (the kernel caps it at net.core.wmem_max)
LAST, MORE = b"\x00", b"\x01"
_MORE = MORE[0]
RETRY_CONNECT_S = 0.02  # between connection attempts to a peer that is not up
RETRY_FULL_S = 0.001  # between attempts to send to a peer whose queue is full
LINGER_S = 0.5  # what close() waits for queued messages to go
log = logging.getLogger(__name__)


@functools.cache
def supported() -> bool:
    """Whether this platform has Unix ``SOCK_SEQPACKET`` sockets (Linux: yes; macOS: no)."""
    try:
        a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    except (AttributeError, OSError):
        return False
    a.close()
    b.close()
    return True


class SeqInbox:
    """The listening socket a host receives everything on, and its accepted connections."""

    def __init__(self, ipc_dir: str | Path, host: str):
        self.path = Path(ipc_dir) / f"{host}.sock"
        if self.path.exists():
            self.path.unlink()  # a previous incarnation of this host
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._listener.bind(str(self.path))
        self._listener.listen(128)
        self._listener.setblocking(False)
        self._lfd = self._listener.fileno()
        self._epoll = select.epoll()
        self._epoll.register(self._lfd, select.EPOLLIN)
        self._conns: dict[int, socket.socket] = {}
        self._partial: dict[int, list[bytes]] = {}  # fd -> packets of a frame not yet complete
        self._frames: collections.deque[bytes] = collections.deque()  # complete, not returned
        self.bad_frames = 0  # frames that were not pack_parts frames (dropped)

    def recv(self, timeout_ms: float | None) -> list[bytes] | None:
        """One message's parts, or None after ``timeout_ms`` (None: block; 0: only what is
        queued) or for a frame that is not a data-plane frame (counted in ``bad_frames``)."""
        if not self._frames:
            self._wait(timeout_ms)
            if not self._frames:
                return None
        frame = self._frames.popleft()  # led by its last packet's flag byte
        try:
            return unpack_parts(frame, 1)
        except ValueError as e:  # nothing of ours sends these: count, say so once, go on
            self.bad_frames += 1
            if self.bad_frames == 1:
                log.warning("inbox %s: %s", self.path, e)
            return None

    def _wait(self, timeout_ms: float | None) -> None:
        """Read what the ready connections hold until a frame is complete or time is up."""
        if timeout_ms is None:
            deadline = None
        elif timeout_ms <= 0:
            deadline = 0.0
        else:  # round up as poll's milliseconds did: a short wait must not spin
            deadline = time.monotonic() + math.ceil(timeout_ms) / 1e3
        while True:
            if deadline is None:
                wait = -1.0
            elif deadline == 0.0:
                wait = 0.0
            else:
                wait = max(0.0, deadline - time.monotonic())
            for fd, _ in self._epoll.poll(wait):
                if fd == self._lfd:
                    self._accept()
                else:
                    self._read(fd)
            if self._frames or wait == 0.0:
                return

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            self._conns[conn.fileno()] = conn
            self._epoll.register(conn.fileno(), select.EPOLLIN)

    def _read(self, fd: int) -> None:
        """Packets from one connection until a frame is complete (to ``_frames``) or none is
        left; one frame per call, so a sender that is done costs no failing ``recv``."""
        conn = self._conns[fd]
        while True:
            try:
                packet = conn.recv(PACKET)
            except BlockingIOError:
                return
            except OSError:  # reset by a dying peer: what it sent before was read
                packet = b""
            if not packet:  # the peer closed (a frame it left unfinished is dropped)
                self._epoll.unregister(fd)
                conn.close()
                del self._conns[fd]
                self._partial.pop(fd, None)
                return
            if packet[0] == _MORE:
                self._partial.setdefault(fd, [LAST]).append(packet[1:])
                continue
            head = self._partial.pop(fd, None) if self._partial else None
            if head is None:
                self._frames.append(packet)
            else:
                head.append(packet[1:])
                self._frames.append(b"".join(head))
            return

    def close(self) -> None:
        for conn in self._conns.values():
            conn.close()
        self._conns.clear()
        self._epoll.close()
        self._listener.close()


class _Peer:
    """One connection to a remote host and the packets it could not take yet."""

    __slots__ = ("sock", "queue", "sent", "retry_at")

    def __init__(self) -> None:
        self.sock: socket.socket | None = None
        self.queue: collections.deque[list[bytes]] = collections.deque()  # frames as packets
        self.sent = 0  # packets of queue[0] already sent
        self.retry_at = 0.0  # monotonic time of the next attempt


class SeqOutlets:
    """Connections to remote hosts, made on first use."""

    def __init__(self, ipc_dir: str | Path):
        self.ipc_dir = Path(ipc_dir)
        self._peers: dict[str, _Peer] = {}
        self._waiting: set[str] = set()  # hosts with queued packets

    def send(self, host: str, parts: list[bytes]) -> None:
        """Send ``parts`` to ``host`` now, or queue them (behind what waits) for a retry."""
        frame = pack_parts(parts, LAST)
        peer = self._peers.get(host)
        if peer is not None and peer.sock is not None and not peer.queue \
                and len(frame) <= PACKET:
            try:  # the common case: one packet, nothing waiting
                peer.sock.send(frame, socket.MSG_NOSIGNAL)
                return
            except OSError:  # full, or gone: _drain sorts it out
                pass
        if len(frame) <= PACKET:
            packets = [frame]
        else:  # split: each packet gets its own flag byte
            body = memoryview(frame)[1:]
            step = PACKET - 1
            packets = [MORE + body[i:i + step] for i in range(0, len(body), step)]
            packets[-1] = LAST + packets[-1][1:]
        if peer is None:
            peer = self._peers[host] = _Peer()
        peer.queue.append(packets)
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
            while peer.sent < len(packets):
                try:
                    sock.send(packets[peer.sent], socket.MSG_NOSIGNAL)
                except BlockingIOError:  # its queue is full: try again soon
                    peer.retry_at = time.monotonic() + RETRY_FULL_S
                    return
                except OSError:  # the peer went away: reconnect (to its next incarnation)
                    sock.close()
                    peer.sock = None
                    if peer.sent:  # the frame's beginning went to the dead peer: drop the rest
                        peer.queue.popleft()
                        peer.sent = 0
                    peer.retry_at = time.monotonic() + RETRY_CONNECT_S
                    return
                peer.sent += 1
            peer.queue.popleft()
            peer.sent = 0
        self._waiting.discard(host)

    def _connect(self, host: str, peer: _Peer) -> bool:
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
