"""The data plane's own sockets: Unix ``SOCK_SEQPACKET`` on one machine, TCP between machines.

Same contract as the ZeroMQ pair (:mod:`fsactors.dataplane.interface`: an inbox at a path
derived from the host's name, outlets that connect on first use, queue until the peer is up and
reconnect to a restarted peer, FIFO per sender and receiver, sends that never block), but a send
is one system call from the sending thread straight into the receiver's queue and a receive one
call from the receiving thread: ZeroMQ hands each message to its I/O thread on both sides, two
more thread wake-ups per hop, which cost more than the hop (bench/README.md, data plane). This
module is the wire format and the receiving side (:class:`SockInbox`); the sending side is
:mod:`fsactors.dataplane.sockets_outlets`.

On one machine a frame (:func:`~fsactors.dataplane.framing.pack_parts`) travels as packets of at
most ``PACKET`` bytes, each led by one byte: ``LAST`` for the packet that ends a frame, ``MORE``
for the others. Between machines (the dual-computer car: the CAN gateway's host on the in-car PC)
the inbox also listens on TCP at its machine's address and a frame travels as its length (uint32)
and the same bytes. Authenticated frames are pickles, so the run's token (random, handed to every
host through Ray's authenticated channel) is the only barrier, and it comes first: a new TCP
connection must send it as its first frame, of the token's length, within ``HELLO_S``, and
nothing else is read from it before; at most ``MAX_UNAUTHED`` connections may be waiting for
theirs (beyond that a new one is closed at once), and no frame, even after the token, may declare
more than ``MAX_FRAME`` bytes. A connection that breaks any of this is closed and counted in
``refused``.

What the kernel will not take now (the receiver is not reading, or not there yet) waits in the
outlet and is retried on the next send and whenever the owner calls ``SockOutlets.flush``
(``SockOutlets.retry_in_ms`` says when that is worth it). Data sent on a Unix socket stays
readable after its sender dies, so a killed host loses only what still waited in its outlet.
"""

from __future__ import annotations

import collections
import functools
import hmac
import logging
import math
import select
import socket
import struct
import time
from pathlib import Path

from fsactors.dataplane.framing import unpack_parts

PACKET = 1 << 16  # bytes per packet, flag byte included
SNDBUF = 4 << 20  # asked per connection (the kernel caps it at net.core.wmem_max)
TCP_READ = 1 << 18  # bytes per TCP read
LAST, MORE = b"\x00", b"\x01"
_MORE = MORE[0]
FRAME_LEN = struct.Struct("<I")
RETRY_CONNECT_S = 0.02  # between connection attempts to a peer that is not up
RETRY_FULL_S = 0.001  # between attempts to send to a peer whose queue is full
LINGER_S = 0.5  # what close() waits for queued messages to go
HELLO_S = 1.0  # a new TCP connection's time to present the token
HELLO_TOKEN_MAX = 255  # bytes: the first frame stays small
MAX_UNAUTHED = 16  # TCP connections waiting for their token at once
# The largest frame a peer may declare: a batch of a step's records holds a few camera frames
# (a 1280x720 side-by-side stereo frame is 5.5 MB) pickled inline between machines.
MAX_FRAME = 64 << 20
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


class _Conn:
    __slots__ = ("sock", "stream", "buf", "authed", "partial", "partial_len")

    def __init__(self, sock: socket.socket, stream: bool):
        self.sock, self.stream = sock, stream
        self.buf = bytearray()  # TCP: bytes received, not yet a whole frame
        self.authed = not stream  # TCP: after its first frame, the token
        self.partial: list[bytes] | None = None  # Unix: packets of an unfinished frame
        self.partial_len = 0  # Unix: their bytes


class SockInbox:
    """The sockets a host receives everything on: a Unix listener, a TCP one if asked."""

    def __init__(self, ipc_dir: str | Path, host: str, token: bytes = b""):
        self.path = Path(ipc_dir) / f"{host}.sock"
        if self.path.exists():
            self.path.unlink()  # a previous incarnation of this host
        self._token = token
        self._epoll = select.epoll()
        self._listeners: dict[int, tuple[socket.socket, bool]] = {}  # fd -> (socket, stream)
        unix = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        unix.bind(str(self.path))
        self._listen(unix, stream=False)
        self.tcp_address: tuple[str, int] | None = None
        self._conns: dict[int, _Conn] = {}
        self._frames: collections.deque[bytes] = collections.deque()  # complete, not returned
        self.bad_frames = 0  # frames that were not pack_parts frames (dropped)
        self.refused = 0  # connections closed for breaking the protocol (module docstring)
        self._hello_due: dict[int, float] = {}  # TCP fd -> monotonic deadline of its token
        self._hello = FRAME_LEN.pack(1 + len(token)) + LAST + token  # what a TCP peer sends first

    def _listen(self, sock: socket.socket, stream: bool) -> None:
        sock.listen(128)
        sock.setblocking(False)
        self._listeners[sock.fileno()] = (sock, stream)
        self._epoll.register(sock.fileno(), select.EPOLLIN)

    def listen_tcp(self, ip: str) -> tuple[str, int]:
        """Also listen on TCP at ``ip`` (a port the kernel picks); returns (ip, port)."""
        if not self._token or len(self._token) > HELLO_TOKEN_MAX:
            raise ValueError(f"a TCP inbox needs the run's token (1-{HELLO_TOKEN_MAX} bytes)")
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.bind((ip, 0))
        self._listen(sock, stream=True)
        self.tcp_address = sock.getsockname()[:2]
        return self.tcp_address

    def recv(self, timeout_ms: float | None) -> list[bytes] | None:
        """One message's parts, or None after ``timeout_ms`` (None: block; 0: only what is
        queued) or for a frame that is not a data-plane frame (counted in ``bad_frames``)."""
        if not self._frames:
            self._wait(timeout_ms)
            if not self._frames:
                return None
        return self._parts(self._frames.popleft())

    def buffered(self) -> list[bytes] | None:
        """The next message already read from the sockets, or None: no system call (what has
        arrived since the last ``recv`` waits for the next one)."""
        while self._frames:
            parts = self._parts(self._frames.popleft())
            if parts is not None:
                return parts
        return None

    def _parts(self, frame: bytes) -> list[bytes] | None:
        """A frame (led by its last packet's flag byte) as its parts; None for a frame that is
        not a data-plane frame (counted)."""
        try:
            return unpack_parts(frame, 1)
        except ValueError as e:  # nothing of ours sends these: count, say so once, go on
            self.bad_frames += 1
            if self.bad_frames == 1:
                log.warning("inbox %s: %s", self.path, e)
            return None

    def _wait(self, timeout_ms: float | None) -> None:
        """Read what the ready connections hold until a frame is complete or time is up
        (closing, meanwhile, TCP connections whose token is overdue)."""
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
            poll = wait
            if self._hello_due:  # wake up for the first one due (deadlines come in order)
                due = max(0.0, next(iter(self._hello_due.values())) - time.monotonic())
                poll = due if wait < 0 else min(wait, due)
            for fd, _ in self._epoll.poll(poll):
                conn = self._conns.get(fd)
                if conn is None:
                    if fd in self._listeners:
                        self._accept(fd)
                elif not conn.authed:
                    self._read_hello(fd, conn)
                elif conn.stream:
                    self._read_stream(fd, conn)
                else:
                    self._read(fd, conn)
            if self._hello_due:
                self._expire_hellos()
            if self._frames or wait == 0.0:
                return

    def _accept(self, fd: int) -> None:
        listener, stream = self._listeners[fd]
        while True:
            try:
                sock, _ = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            if stream and len(self._hello_due) >= MAX_UNAUTHED:
                sock.close()
                self._refuse(f"more than {MAX_UNAUTHED} TCP connections without the token")
                continue
            sock.setblocking(False)
            if stream:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._hello_due[sock.fileno()] = time.monotonic() + HELLO_S
            self._conns[sock.fileno()] = _Conn(sock, stream)
            self._epoll.register(sock.fileno(), select.EPOLLIN)

    def _drop(self, fd: int) -> None:
        self._epoll.unregister(fd)
        self._hello_due.pop(fd, None)
        self._conns.pop(fd).sock.close()

    def _refuse(self, why: str, fd: int | None = None) -> None:
        """Count a connection that broke the protocol (and close it); say so the first time."""
        self.refused += 1
        if self.refused == 1:
            log.warning("inbox %s: %s: connection closed (further ones only counted)",
                        self.path, why)
        if fd is not None:
            self._drop(fd)

    def _expire_hellos(self) -> None:
        now = time.monotonic()
        for fd, due in list(self._hello_due.items()):
            if due > now:
                return
            self._refuse(f"no token within {HELLO_S} s", fd)

    def _recv(self, fd: int, conn: _Conn, size: int) -> bytes | None:
        """Up to ``size`` bytes from one connection; None when it has nothing now, or when the
        peer closed or reset it (dropped then: what it sent before was read)."""
        try:
            data = conn.sock.recv(size)
        except BlockingIOError:
            return None
        except OSError:  # reset by a dying peer
            data = b""
        if not data:
            self._drop(fd)
            return None
        return data

    def _read_hello(self, fd: int, conn: _Conn) -> None:
        """A new TCP connection's first frame, and not a byte more: its length, which must be
        the token frame's, then the frame, which must be the token."""
        buf, size = conn.buf, len(self._hello)
        while len(buf) < size:
            data = self._recv(fd, conn, (4 if len(buf) < 4 else size) - len(buf))
            if data is None:
                return
            buf += data
            if len(buf) == 4 and buf != self._hello[:4]:
                self._refuse(f"a first TCP frame of {FRAME_LEN.unpack_from(buf)[0]} bytes", fd)
                return
        if not hmac.compare_digest(bytes(buf), self._hello):
            self._refuse("a TCP connection without the run's token", fd)
            return
        buf.clear()
        conn.authed = True
        del self._hello_due[fd]
        self._read_stream(fd, conn)  # what it sent along

    def _read(self, fd: int, conn: _Conn) -> None:
        """Packets from one Unix connection until a frame is complete (to ``_frames``) or none
        is left; one frame per call, so a sender that is done costs no failing ``recv``."""
        while True:
            packet = self._recv(fd, conn, PACKET)
            if packet is None:  # (closed: a frame it left unfinished is dropped)
                return
            if packet[0] == _MORE:
                if conn.partial is None:
                    conn.partial, conn.partial_len = [LAST], 0
                conn.partial.append(packet[1:])
                conn.partial_len += len(packet)
                if conn.partial_len > MAX_FRAME:
                    self._refuse(f"a frame of more than {MAX_FRAME} bytes", fd)
                    return
                continue
            if conn.partial is None:
                self._frames.append(packet)
            else:
                conn.partial.append(packet[1:])
                self._frames.append(b"".join(conn.partial))
                conn.partial = None
            return

    def _read_stream(self, fd: int, conn: _Conn) -> None:
        """What one authenticated TCP connection holds, cut into frames (length, then the
        frame)."""
        data = self._recv(fd, conn, TCP_READ)
        if data is None:
            return
        buf = conn.buf
        buf += data
        i = 0
        while len(buf) - i >= 4:
            (n,) = FRAME_LEN.unpack_from(buf, i)
            if n > MAX_FRAME:
                self._refuse(f"a TCP frame of {n} bytes", fd)
                return
            if len(buf) - i - 4 < n:
                break
            self._frames.append(bytes(buf[i + 4:i + 4 + n]))
            i += 4 + n
        del buf[:i]

    def close(self) -> None:
        for conn in self._conns.values():
            conn.sock.close()
        self._conns.clear()
        self._hello_due.clear()
        for sock, _ in self._listeners.values():
            sock.close()
        self._listeners.clear()
        self._epoll.close()
