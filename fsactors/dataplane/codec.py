"""Message (de)serialisation for the data plane: pickle protocol 5, large arrays by shared memory.

Large arrays (≥ ``SHM_THRESHOLD`` bytes, e.g. camera frames) are not copied into the socket: the
publisher writes them once into a shared-memory ring and sends a handle; receivers map the segment
and get a read-only view. Re-publishing a received view sends the same handle again, so a frame
crosses any number of hops with one copy in total.
"""

from __future__ import annotations

import pickle
import threading
import weakref
from multiprocessing import resource_tracker, shared_memory
from typing import Any

import numpy as np

SHM_THRESHOLD = 256 * 1024
SHM_RING = 8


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
    ``pickle.loads`` reads (C speed both ways, where persistent-id hooks would call Python once per
    object of every frame message)."""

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
