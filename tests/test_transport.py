"""The data plane's sockets, both transports (and the sockets transport's TCP between machines,
here on loopback): framing, foreign frames and connections, slow joiners, large frames, order,
restarted peers, a receiver that does not read, a sender that dies."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time

import pytest
import zmq

from fsactors.dataplane import sockets, zmq_transport
from fsactors import dataplane as dp

KINDS = [k for k in dp.transports() if dp.available(k)]
MODES = KINDS + (["tcp"] if "sockets" in KINDS else [])  # tcp: the sockets transport's TCP
TOKEN = b"0123456789abcdef"


def open_pair(mode: str, tmp_path, host: str = "h", n_out: int = 1):
    """An inbox for ``host`` and ``n_out`` outlets that reach it (over TCP for ``tcp``)."""
    kind = "sockets" if mode == "tcp" else mode
    inbox = dp.open_inbox(kind, tmp_path, host, TOKEN)
    outs = [dp.open_outlets(kind, tmp_path, TOKEN) for _ in range(n_out)]
    if mode == "tcp":
        where = {host: dp.PeerAddress("other-node", inbox.listen_tcp("127.0.0.1"))}
        for out in outs:
            out.set_peers(where)
    return inbox, outs


def recv_all(inbox, n: int, out=None, timeout_s: float = 5.0) -> list[list[bytes]]:
    """``n`` messages from ``inbox`` (retrying ``out``'s queued sends meanwhile)."""
    got: list[list[bytes]] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        parts = inbox.recv(20)
        if parts is not None:
            got.append(parts)
        if out is not None:
            out.flush()
    return got


@pytest.mark.parametrize("mode", MODES)
def test_parts_travel_as_one_frame_and_a_foreign_frame_is_dropped_and_counted(tmp_path, mode):
    parts = [b"R", b"D", b"ekf/state", b"\x01" * 8, b"x" * 3000, b"E", b"ekf", b""]
    assert dp.unpack_parts(dp.pack_parts(parts)) == parts
    assert dp.unpack_parts(dp.pack_parts(parts, b"\x00"), 1) == parts
    inbox, (out,) = open_pair(mode, tmp_path)
    if mode == "zmq":
        rogue = zmq.Context.instance().socket(zmq.PUSH)
        rogue.connect(zmq_transport.endpoint(tmp_path, "h"))
        rogue.send(b"\xff\xff\xff\x7fnot ours")  # claims 2^31 parts
    else:
        rogue = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        rogue.connect(str(tmp_path / "h.sock"))
        rogue.send(b"\x00\xff\xff\xff\x7fnot ours")
    try:
        assert inbox.recv(2000) is None and inbox.bad_frames == 1
        if mode == "tcp":  # a connection without the run's token is dropped, nothing read
            intruder = socket.create_connection(inbox.tcp_address)
            intruder.sendall(b"\x10\x00\x00\x00\x00" + b"not the token..")
            assert recv_all(inbox, 1, timeout_s=0.5) == [] and inbox.refused == 1
            intruder.close()
        out.send("h", parts)
        assert inbox.recv(2000) == parts
        assert inbox.recv(0) is None  # nothing queued: no wait
        out.send("h", parts)
        assert recv_all(inbox, 1) == [parts]
    finally:
        rogue.close()
        out.close()
        inbox.close()


@pytest.mark.parametrize("kind", KINDS)
def test_what_is_sent_before_the_inbox_exists_arrives_in_order(tmp_path, kind):
    out = dp.open_outlets(kind, tmp_path)
    for i in range(5):
        out.send("late", [b"m", str(i).encode()])
    time.sleep(0.05)
    inbox = dp.open_inbox(kind, tmp_path, "late")
    try:
        got = recv_all(inbox, 5, out)
        assert [p[1] for p in got] == [b"0", b"1", b"2", b"3", b"4"]
        assert out.retry_in_ms() is None  # nothing waits any more
    finally:
        out.close()
        inbox.close()


@pytest.mark.parametrize("mode", MODES)
def test_large_frames_and_the_order_of_each_sender(tmp_path, mode):
    inbox, outs = open_pair(mode, tmp_path, n_out=2)
    big = os.urandom(sockets.PACKET * 5 + 123)  # in packets on Unix sockets, streamed on TCP
    try:
        for i in range(40):
            for k, out in enumerate(outs):
                body = big if i % 7 == 3 else b"s" * i
                out.send("h", [str(k).encode(), str(i).encode(), body])
        got = recv_all(inbox, 80, outs[0])
        got += recv_all(inbox, 80 - len(got), outs[1])
        assert len(got) == 80
        for k in (b"0", b"1"):
            mine = [p for p in got if p[0] == k]
            assert [int(p[1]) for p in mine] == list(range(40))
            assert all(p[2] == (big if int(p[1]) % 7 == 3 else b"s" * int(p[1])) for p in mine)
        assert inbox.bad_frames == 0
    finally:
        for out in outs:
            out.close()
        inbox.close()


@pytest.mark.parametrize("mode", MODES)
def test_a_restarted_peer_gets_what_is_sent_after_it_is_back(tmp_path, mode):
    inbox, (out,) = open_pair(mode, tmp_path)
    out.send("h", [b"before"])
    assert recv_all(inbox, 1, out) == [[b"before"]]
    inbox.close()  # the host dies; its next incarnation binds the same path (TCP: a new port)
    inbox, _ = open_pair(mode, tmp_path, n_out=0)
    if mode == "tcp":  # the driver tells everyone where the new incarnation listens
        out.set_peers({"h": dp.PeerAddress("other-node", inbox.listen_tcp("127.0.0.1"))})
    try:
        got: list[list[bytes]] = []
        deadline = time.monotonic() + 5.0
        i = 0
        while (not got or got[-1] != [b"last"]) and time.monotonic() < deadline:
            out.send("h", [str(i).encode()])
            i += 1
            if i > 10:
                out.send("h", [b"last"])
            got += recv_all(inbox, 1, out, timeout_s=0.02)
        assert got and got[-1] == [b"last"]
        numbers = [int(p[0]) for p in got if p != [b"last"]]
        assert numbers == sorted(numbers)  # in order, whatever the old incarnation took
    finally:
        out.close()
        inbox.close()


@pytest.mark.parametrize("mode", [m for m in MODES if m != "zmq"])
def test_a_receiver_that_does_not_read_never_blocks_the_sender(tmp_path, mode):
    inbox, (out,) = open_pair(mode, tmp_path)
    body = b"z" * 60_000
    n = 600  # ~36 MB: more than the connection's send buffer holds
    try:
        t0 = time.monotonic()
        for i in range(n):
            out.send("h", [str(i).encode(), body])
        assert time.monotonic() - t0 < 5.0
        assert out.retry_in_ms() is not None  # the rest waits in the outlet
        got = recv_all(inbox, n, out, timeout_s=30)
        assert [int(p[0]) for p in got] == list(range(n))
        assert out.retry_in_ms() is None
    finally:
        out.close()
        inbox.close()


@pytest.mark.skipif("sockets" not in KINDS, reason="no SOCK_SEQPACKET here")
def test_what_a_killed_sender_sent_is_still_read(tmp_path):
    inbox = dp.open_inbox("sockets", tmp_path, "h")
    code = textwrap.dedent(f"""
        import os
        from fsactors import dataplane as dp
        out = dp.open_outlets("sockets", {str(tmp_path)!r})
        for i in range(50):
            out.send("h", [str(i).encode(), b"x" * 200_000])
        print(out.queued(), flush=True)
        os._exit(0)  # no close, no linger: what waited in the outlet is lost
    """)
    try:
        run = subprocess.run([sys.executable, "-c", code], check=True, timeout=60,
                             capture_output=True, text=True)
        sent = 50 - int(run.stdout)
        assert sent >= 2  # the kernel took some (its buffer holds at least 400 kB)
        got = recv_all(inbox, 50, timeout_s=2.0)
        assert [int(p[0]) for p in got] == list(range(sent))
    finally:
        inbox.close()


def test_the_transport_is_chosen_once_per_run(monkeypatch):
    monkeypatch.setenv("FSACTORS_TRANSPORT", "zmq")
    assert dp.default_transport() == "zmq"
    monkeypatch.setenv("FSACTORS_TRANSPORT", "carrier-pigeon")
    with pytest.raises(ValueError, match="FSACTORS_TRANSPORT"):
        dp.default_transport()
    monkeypatch.delenv("FSACTORS_TRANSPORT")
    assert dp.default_transport() == ("sockets" if sockets.supported() else "zmq")


def test_zmq_refuses_to_span_machines(tmp_path):
    inbox = dp.open_inbox("zmq", tmp_path, "h")
    try:
        with pytest.raises(ValueError, match="this machine only"):
            inbox.listen_tcp("127.0.0.1")
    finally:
        inbox.close()


@pytest.mark.parametrize("mode", MODES)
def test_buffered_gives_what_a_receive_read_along_without_waiting(tmp_path, mode):
    """A host pumps one receive, then ``buffered`` (what that receive read with it): every
    message comes once, in each sender's order, and a foreign frame among them is counted."""
    inbox, outs = open_pair(mode, tmp_path, n_out=2)
    try:
        assert inbox.buffered() is None  # nothing, and no wait
        for i in range(3):
            for k, out in enumerate(outs):
                out.send("h", [b"%d" % k, b"%d" % i])
        time.sleep(0.2)  # all six in the kernel before the first receive
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < 6 and time.monotonic() < deadline:
            parts = inbox.recv(20)
            while parts is not None:
                got.append(parts)
                parts = inbox.buffered()
        assert sorted(got) == sorted([[b"%d" % k, b"%d" % i] for k in range(2) for i in range(3)])
        for k in range(2):
            assert [p[1] for p in got if p[0] == b"%d" % k] == [b"0", b"1", b"2"]
        assert inbox.buffered() is None and inbox.recv(0) is None
    finally:
        for out in outs:
            out.close()
        inbox.close()
    if mode == "sockets":  # a foreign frame read along with a good one: skipped and counted
        inbox = dp.open_inbox("sockets", tmp_path, "g", TOKEN)
        inbox._frames.extend([sockets.LAST + b"not a frame", dp.pack_parts([b"ok"], sockets.LAST)])
        assert inbox.buffered() == [b"ok"] and inbox.bad_frames == 1
        inbox.close()
