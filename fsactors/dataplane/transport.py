"""The data plane: brokerless pub/sub between hosts, over Unix sockets or ZeroMQ ``ipc``.

Every host (one Ray actor, or the driver process) binds one *inbox* at a path derived from its
name, so a restarted actor rebinds the same path and its peers reconnect by themselves. A
publisher holds one outlet connection per remote host that subscribes to any of its topics; what
a peer cannot take yet (not up, or not reading) waits in the outlet, so nothing is lost to a slow
joiner and sends never block, and ordering is FIFO per (sender, receiver) pair, which the
lockstep protocol relies on.

Two transports with that contract (:data:`TRANSPORTS`; a run picks one for all its hosts,
:func:`default_transport`): ``sockets`` (:mod:`fsactors.dataplane.sockets`: Unix sockets on one
machine, TCP between machines; Linux: the car's computers and the simulator's laptop) and
``zmq`` (PUSH/PULL ``ipc``, one machine, anywhere pyzmq runs). Measured in one run of
``bench/dataplane.py`` here: one hop 28 µs (Unix sockets) against 81 µs (zmq), the runtime's
6-hop chain at 100 Hz 1.58 against 2.22 ms and 20 against 26 % of a core (another run, the
same rounds), because ZeroMQ passes every message through an I/O thread on both sides. Against
the others measured for the first choice (raw shared memory ~20 µs, iceoryx2 ~50 µs, zenoh
~100 µs per hop): no daemon, router or discovery to run, nothing to install, and iceoryx2 had
no aarch64 (Jetson) wheel.

Large arrays (≥ ``SHM_THRESHOLD`` bytes, e.g. camera frames) are not copied into the socket: the
publisher writes them once into a shared-memory ring and sends a handle; receivers map the segment
and get a read-only view. Re-publishing a received view sends the same handle again, so a frame
crosses any number of hops with one copy in total.

Wire messages: a list of parts ``[kind, ...]`` with kind ``R`` a host's batch for another host,
records ``D`` data (topic, step, message) and ``E`` end of a node's step (node, step) in the
order they were made; ``B`` a host's batch for the driver, (topic, step, payload)*; ``T`` ticks
(step, t)*; ``K`` steps done (host, pickled [(step, info)]); ``M`` a host's MCAP records
(summary, records); ``C`` control (pickled dict). The parts travel as *one* frame
(:func:`pack_parts`: a count, the lengths, then the parts): libzmq and pyzmq cost ~3.5 µs per
frame of a multipart message here, so an 8-part batch took 29 µs to send and receive as
multipart and 10 µs as one frame.
"""

from __future__ import annotations

import logging
import math
import os
import pickle
import struct
import threading
import weakref
from multiprocessing import resource_tracker, shared_memory
from pathlib import Path
from typing import Any

import numpy as np
import zmq

SHM_THRESHOLD = 256 * 1024
SHM_RING = 8
_STEP = struct.Struct("<q")
_TICK = struct.Struct("<qd")
_COUNT = struct.Struct("<I")
log = logging.getLogger(__name__)


def endpoint(ipc_dir: str | Path, host: str) -> str:
    """The inbox endpoint of ``host`` (short: ipc paths are limited to ~100 bytes)."""
    return f"ipc://{Path(ipc_dir) / host}.sock"


class ShmRing:
    """Shared-memory slots for large arrays published by one host."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self._slots: dict[int, list[shared_memory.SharedMemory]] = {}
        self._next: dict[int, int] = {}
        self._lock = threading.Lock()

    def put(self, arr: np.ndarray) -> tuple[str, tuple[int, ...], str]:
        size = arr.nbytes
        with self._lock:
            slots = self._slots.setdefault(size, [])
            i = self._next.get(size, 0)
            if i >= len(slots):
                name = f"{self.prefix}_{size}_{i}"
                try:
                    shared_memory.SharedMemory(name=name).unlink()
                except FileNotFoundError:
                    pass
                slots.append(shared_memory.SharedMemory(name=name, create=True, size=size))
            shm = slots[i]
            self._next[size] = (i + 1) % SHM_RING
        np.ndarray(arr.shape, arr.dtype, buffer=shm.buf)[...] = arr
        return shm.name, arr.shape, arr.dtype.str

    def close(self) -> None:
        with self._lock:
            for slots in self._slots.values():
                for shm in slots:
                    shm.close()
                    try:
                        shm.unlink()
                    except FileNotFoundError:
                        pass
            self._slots.clear()


class ShmViews:
    """Receiver side: maps segments by name and remembers which arrays are views of them."""

    def __init__(self) -> None:
        self._segments: dict[str, shared_memory.SharedMemory] = {}
        self._handle_of: dict[int, tuple[str, tuple[int, ...], str]] = {}
        self._live: dict[str, int] = {}  # segment -> number of views alive

    def view(self, name: str, shape: tuple[int, ...], dtype: str) -> np.ndarray:
        shm = self._segments.get(name)
        if shm is None:
            shm = shared_memory.SharedMemory(name=name)
            # The publisher owns the segment: keep this process's tracker from unlinking it.
            resource_tracker.unregister(shm._name, "shared_memory")  # noqa: SLF001
            self._segments[name] = shm
        arr = np.ndarray(shape, np.dtype(dtype), buffer=shm.buf)
        arr.flags.writeable = False
        key = id(arr)
        self._handle_of[key] = (name, tuple(shape), dtype)
        self._live[name] = self._live.get(name, 0) + 1
        weakref.finalize(arr, self._release, key, name)
        return arr

    def _release(self, key: int, name: str) -> None:
        self._handle_of.pop(key, None)
        self._live[name] -= 1

    def handle(self, arr: np.ndarray) -> tuple[str, tuple[int, ...], str] | None:
        return self._handle_of.get(id(arr))

    def close(self) -> None:
        """Unmap the segments no view refers to any more (the others go with the process)."""
        for name in [n for n in self._segments if self._live.get(n, 0) == 0]:
            self._segments.pop(name).close()


class _Shared:
    """Stands for an array in shared memory inside a pickle: it unpickles as a read-only view
    of the segment (:func:`_attach`), so a message with frames is an ordinary pickle that plain
    ``pickle.loads`` reads (C speed both ways; the persistent-id hooks this replaces called
    Python once per object of every frame message, both ways, ~2-3x the cost)."""

    __slots__ = ("handle",)

    def __init__(self, handle: tuple[str, tuple[int, ...], str]):
        self.handle = handle

    def __reduce__(self) -> tuple[Any, tuple[str, tuple[int, ...], str]]:
        return _attach, self.handle


VIEWS = ShmViews()  # this process's views of the segments it received
_attached = 0  # views made so far (loads_checked: whether a pickle held any)


def _attach(name: str, shape: tuple[int, ...], dtype: str) -> np.ndarray:
    global _attached
    _attached += 1
    return VIEWS.view(name, shape, dtype)


def _big_arrays(msg: Any) -> bool:
    """Whether a message (or a tuple of them) has a top-level field holding an array for shared
    memory (camera frames). (A big array nested deeper, or in an object without ``__dict__``,
    is pickled inline: correct, only copied.)"""
    if type(msg) is tuple:  # a batch (a host's heartbeats)
        return any(_big_arrays(x) for x in msg)
    try:
        values = vars(msg).values()
    except TypeError:  # no __dict__
        return False
    for v in values:  # (a loop: a generator costs more on every message's path)
        if type(v) is np.ndarray and v.nbytes >= SHM_THRESHOLD:
            return True
    return False


class Codec:
    """Message (de)serialisation for one host: pickle protocol 5 plus shared memory."""

    def __init__(self, shm_prefix: str | None = None):
        self.ring = ShmRing(shm_prefix) if shm_prefix else None
        self.views = VIEWS

    def dumps(self, msg: Any) -> bytes:
        return self.dumps_checked(msg)[0]

    def dumps_checked(self, msg: Any) -> tuple[bytes, bool]:
        """(data, plain): ``plain`` when ``data`` holds no array in shared memory (so it
        unpickles anywhere, any time)."""
        if self.ring is None or not _big_arrays(msg):
            return pickle.dumps(msg, protocol=5), True
        return pickle.dumps(self._shared(msg), protocol=5), False

    def _shared(self, msg: Any) -> Any:
        """A shallow copy of ``msg`` whose big arrays stand for themselves in shared memory
        (written once into this host's ring; a view received from another host keeps its
        handle, so a frame crosses any number of hops with one copy)."""
        if type(msg) is tuple:
            return tuple(self._shared(x) if _big_arrays(x) else x for x in msg)
        copy = object.__new__(type(msg))
        fields = copy.__dict__
        for k, v in vars(msg).items():
            if type(v) is np.ndarray and v.nbytes >= SHM_THRESHOLD:
                v = _Shared(VIEWS.handle(v) or self.ring.put(v))
            fields[k] = v
        return copy

    def loads(self, data: bytes) -> Any:
        return pickle.loads(data)

    def loads_checked(self, data: bytes) -> tuple[Any, bool]:
        """(message, plain): ``plain`` when ``data`` held no shared-memory array, so
        ``pickle.loads(data)`` gives the message anywhere."""
        before = _attached
        msg = pickle.loads(data)
        return msg, _attached == before

    def close(self) -> None:
        self.views.close()
        if self.ring is not None:
            self.ring.close()


class ZmqInbox:
    """The PULL socket a host receives everything on (the ``zmq`` transport)."""

    def __init__(self, ipc_dir: str | Path, host: str):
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

    def __init__(self, ipc_dir: str | Path):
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


def pack_parts(parts: list[bytes], prefix: bytes = b"") -> bytes:
    """``parts`` as one frame: little-endian uint32 count, uint32 lengths, then the parts
    (after ``prefix``, which is not part of the frame)."""
    n = len(parts)
    return b"".join([prefix, struct.pack(f"<I{n}I", n, *map(len, parts)), *parts])


def unpack_parts(frame: bytes, start: int = 0) -> list[bytes]:
    """The parts of the :func:`pack_parts` frame at ``frame[start:]`` (ValueError if it is not
    one)."""
    try:
        (n,) = _COUNT.unpack_from(frame, start)
        lens = struct.unpack_from(f"<{n}I", frame, start + 4)
    except struct.error as e:
        raise ValueError(f"not a data-plane frame ({len(frame) - start} bytes): {e}") from None
    out, i = [], start + 4 + 4 * n
    for k in lens:
        out.append(frame[i:i + k])
        i += k
    if i != len(frame):
        raise ValueError(f"data-plane frame of {len(frame) - start} bytes holds {i - start}")
    return out


def pack_step(step: int) -> bytes:
    return _STEP.pack(step)


def unpack_step(b: bytes) -> int:
    return _STEP.unpack(b)[0]


def pack_tick(step: int, t: float) -> bytes:
    return _TICK.pack(step, t)


def unpack_tick(b: bytes) -> tuple[int, float]:
    return _TICK.unpack(b)


TRANSPORTS = ("sockets", "zmq")


def default_transport() -> str:
    """``FSACTORS_TRANSPORT`` if set, else ``sockets`` where the platform has Unix
    ``SOCK_SEQPACKET`` (Linux), else ``zmq``."""
    from fsactors.dataplane import sockets

    kind = os.environ.get("FSACTORS_TRANSPORT", "")
    if kind and kind not in TRANSPORTS:
        raise ValueError(f"FSACTORS_TRANSPORT={kind!r}: expected one of {', '.join(TRANSPORTS)}")
    return kind or ("sockets" if sockets.supported() else "zmq")


def recv_sending(inbox: Any, out: Any, timeout_ms: float | None) -> list[bytes] | None:
    """``inbox.recv(timeout_ms)``, but waiting no longer than until what waits in ``out`` (a
    peer not up, or not reading) is due for another try, which it then makes: every owner of
    an inbox and outlets pumps through this."""
    retry = out.retry_in_ms() if out is not None else None
    if retry is not None:
        timeout_ms = retry if timeout_ms is None else min(timeout_ms, retry)
    parts = inbox.recv(timeout_ms)
    if retry is not None:
        out.flush()
    return parts


def open_inbox(kind: str, ipc_dir: str | Path, host: str, token: bytes = b"") -> Any:
    """The inbox of ``host`` on transport ``kind`` (see :data:`TRANSPORTS`); ``token``: the
    run's, which a TCP connection must present (``sockets``)."""
    from fsactors.dataplane import sockets

    if kind == "sockets":
        return sockets.SockInbox(ipc_dir, host, token)
    return ZmqInbox(ipc_dir, host)


def open_outlets(kind: str, ipc_dir: str | Path, token: bytes = b"",
                 tcp_everywhere: bool = False) -> Any:
    """A host's outlets on transport ``kind`` (``sockets``: hosts on other machines over TCP,
    or every host with ``tcp_everywhere``)."""
    from fsactors.dataplane import sockets

    if kind == "sockets":
        return sockets.SockOutlets(ipc_dir, token, tcp_everywhere)
    return ZmqOutlets(ipc_dir)


def ipc_dir_for(run_id: str, base: str | None = None) -> Path:
    """A short directory for the run's ipc sockets."""
    root = Path(base or os.environ.get("FSACTORS_IPC_DIR", "/tmp"))
    d = root / f"fsa-{run_id}"
    d.mkdir(parents=True, exist_ok=True)
    return d
