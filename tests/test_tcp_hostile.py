"""Hostile peers on the data plane's TCP inbox (issue 25, point 4): a connection must present the
run's token first, small and soon, or it is closed and counted; nothing it sends before is
buffered; unauthenticated connections are bounded; no frame may declare more than MAX_FRAME,
even after the token; and the run's own peers go on meanwhile."""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
import tracemalloc

import pytest

from fsactors.dataplane import PeerAddress, pack_parts, sockets
from fsactors.dataplane.sockets_outlets import SockOutlets

pytestmark = pytest.mark.skipif(not sockets.supported(), reason="no SOCK_SEQPACKET here")

TOKEN = b"0123456789abcdef"
HELLO = struct.pack("<I", 1 + len(TOKEN)) + b"\x00" + TOKEN
MiB = 1 << 20


@pytest.fixture
def inbox(tmp_path):
    box = sockets.SockInbox(tmp_path, "h", TOKEN)
    box.listen_tcp("127.0.0.1")
    yield box
    box.close()


def outlet(inbox) -> SockOutlets:
    out = SockOutlets(inbox.path.parent, TOKEN)
    out.set_peers({"h": PeerAddress("other-machine", inbox.tcp_address)})
    return out


def pump(inbox, seconds: float, out=None, until=None) -> list[list[bytes]]:
    """Receive for ``seconds`` (or until ``until()``), retrying ``out``'s sends meanwhile."""
    got: list[list[bytes]] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (until is not None and until()):
        parts = inbox.recv(20)
        if parts is not None:
            got.append(parts)
        if out is not None:
            out.flush()
    return got


def closed(sock: socket.socket) -> bool:
    """Whether the inbox has closed this client's connection (without waiting)."""
    if not select.select([sock], [], [], 0)[0]:
        return False
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


def flood(sock: socket.socket, nbytes: int) -> threading.Thread:
    """Send up to ``nbytes`` of junk from a thread until the inbox cuts the connection."""
    def run():
        try:
            sock.sendall(b"\xab" * nbytes)
        except OSError:
            pass
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def buffered_peak(inbox, seconds: float, until) -> int:
    """Peak bytes the Python heap held while the inbox was pumped (tracemalloc)."""
    tracemalloc.start()
    try:
        pump(inbox, seconds, until=until)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_silent_peer_is_closed_within_the_deadline(inbox):
    intruder = socket.create_connection(inbox.tcp_address)
    t0 = time.monotonic()
    pump(inbox, sockets.HELLO_S + 3.0, until=lambda: closed(intruder))
    assert closed(intruder) and inbox.refused == 1
    assert sockets.HELLO_S - 0.05 <= time.monotonic() - t0 <= sockets.HELLO_S + 1.0
    intruder.close()


@pytest.mark.parametrize("hello", [
    HELLO[:5] + b"X" * len(TOKEN),  # the right length, the wrong token
    struct.pack("<I", 3) + b"\x00hi",  # too short to be the token
    HELLO[:-1],  # the token short of its last byte (the next one taken for it)
])
def test_a_wrong_token_is_refused_and_nothing_after_it_is_read(inbox, hello):
    intruder = socket.create_connection(inbox.tcp_address)
    intruder.sendall(hello + struct.pack("<I", 8) + b"\x00payload")
    got = pump(inbox, sockets.HELLO_S + 1.0, until=lambda: closed(intruder))
    assert got == [] and inbox.refused == 1 and inbox.bad_frames == 0
    intruder.close()


@pytest.mark.parametrize("authed", [False, True])
def test_a_huge_declared_frame_is_refused_with_bounded_memory(inbox, authed):
    intruder = socket.create_connection(inbox.tcp_address)
    intruder.sendall((HELLO if authed else b"") + b"\xff\xff\xff\xff")  # 4 GiB to come
    sender = flood(intruder, 64 * MiB)
    peak = buffered_peak(inbox, 3.0, until=lambda: inbox.refused > 0)
    assert inbox.refused == 1 and peak < MiB
    sender.join(5.0)
    intruder.close()


def test_a_frame_past_max_frame_after_the_token_is_refused(inbox):
    frame = pack_parts([b"ok"], b"\x00")
    peer = socket.create_connection(inbox.tcp_address)
    peer.sendall(HELLO + struct.pack("<I", len(frame)) + frame
                 + struct.pack("<I", sockets.MAX_FRAME + 1))
    got = pump(inbox, 2.0, until=lambda: inbox.refused > 0)
    assert got == [[b"ok"]] and inbox.refused == 1
    pump(inbox, 0.5, until=lambda: closed(peer))
    assert closed(peer)
    peer.close()


def test_many_idle_connections_are_bounded_and_closed_while_peers_go_on(inbox):
    out = outlet(inbox)
    out.send("h", [b"before"])
    got = pump(inbox, 2.0, out, until=lambda: out.retry_in_ms() is None)
    got += pump(inbox, 0.2)
    assert got == [[b"before"]]
    got.clear()

    stop = threading.Event()

    def receive():
        while not stop.is_set():
            parts = inbox.recv(20)
            if parts is not None:
                got.append(parts)

    receiver = threading.Thread(target=receive, daemon=True)
    receiver.start()
    try:
        idle = [socket.create_connection(inbox.tcp_address) for _ in range(200)]
        t0 = time.monotonic()
        for i in range(50):  # the connected peer goes on meanwhile
            out.send("h", [b"during", str(i).encode()])
            out.flush()
            time.sleep(0.005)
        time.sleep(0.3)
        early = sum(closed(s) for s in idle)
        assert early >= 200 - sockets.MAX_UNAUTHED  # past the bound: closed at once
        while not all(closed(s) for s in idle) and time.monotonic() - t0 < sockets.HELLO_S + 2:
            time.sleep(0.05)
        assert all(closed(s) for s in idle)
        assert time.monotonic() - t0 <= sockets.HELLO_S + 1.0
        deadline = time.monotonic() + 3.0
        while len(got) < 50 and time.monotonic() < deadline:
            out.flush()
            time.sleep(0.01)
        assert [p[1] for p in got] == [str(i).encode() for i in range(50)]
        assert inbox.refused == 200
        for s in idle:
            s.close()
        late = outlet(inbox)  # a peer that joins after the flood is let in
        late.send("h", [b"late"])
        deadline = time.monotonic() + 3.0
        while [b"late"] not in got and time.monotonic() < deadline:
            late.flush()
            time.sleep(0.01)
        assert [b"late"] in got and inbox.refused == 200
        late.close()
    finally:
        stop.set()
        receiver.join(2.0)
        out.close()
