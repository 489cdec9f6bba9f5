"""Transports by name, as python-can finds its interfaces: a name maps to where its inbox and
outlets classes live (imported on first use), and installed packages add names through the
``fsactors.transports`` entry-point group (each entry point a :class:`Transport`). A run picks
one transport for all its hosts (:func:`default_transport`)."""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Callable

from fsactors.dataplane.interface import Inbox, Outlets

ENTRY_POINT_GROUP = "fsactors.transports"


@dataclass(frozen=True)
class Transport:
    """Where a transport's classes live, as ``"module:Class"``; ``available``: a
    ``"module:function"`` saying whether this platform can run it (None: always)."""

    inbox: str
    outlets: str
    available: str | None = None


_BUILTIN = {
    # Unix sockets on one machine, TCP between machines (Linux: the car and the laptop)
    "sockets": Transport("fsactors.dataplane.sockets:SockInbox",
                         "fsactors.dataplane.sockets_outlets:SockOutlets",
                         "fsactors.dataplane.sockets:supported"),
    # ZeroMQ ipc, one machine, anywhere pyzmq runs
    "zmq": Transport("fsactors.dataplane.zmq_transport:ZmqInbox",
                     "fsactors.dataplane.zmq_transport:ZmqOutlets"),
}
_registered: dict[str, Transport] = dict(_BUILTIN)
_entry_points_read = False


def _load(ref: str) -> Any:
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


def register_transport(name: str, transport: Transport) -> None:
    """Add (or replace) the transport ``name``."""
    _registered[name] = transport


def transports() -> dict[str, Transport]:
    """Every transport by name: the built-in ones, then those of installed packages."""
    global _entry_points_read
    if not _entry_points_read:
        _entry_points_read = True
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            _registered.setdefault(ep.name, ep.load())
    return dict(_registered)


def _transport(kind: str) -> Transport:
    # the installed packages' entry points are read only for a name not registered yet
    found = _registered.get(kind) or transports().get(kind)
    if found is None:
        raise ValueError(f"unknown transport {kind!r}: expected one of {', '.join(transports())}")
    return found


def available(kind: str) -> bool:
    """Whether transport ``kind`` runs on this platform."""
    t = _transport(kind)
    check: Callable[[], bool] | None = _load(t.available) if t.available else None
    return check is None or bool(check())


def default_transport() -> str:
    """``FSACTORS_TRANSPORT`` if set, else ``sockets`` where the platform has Unix
    ``SOCK_SEQPACKET`` (Linux), else ``zmq``."""
    kind = os.environ.get("FSACTORS_TRANSPORT", "")
    if kind and kind not in _registered and kind not in transports():
        raise ValueError(f"FSACTORS_TRANSPORT={kind!r}: expected one of {', '.join(transports())}")
    return kind or ("sockets" if available("sockets") else "zmq")


def open_inbox(kind: str, ipc_dir: str | Path, host: str, token: bytes = b"") -> Inbox:
    """The inbox of ``host`` on transport ``kind``; ``token``: the run's, which a TCP
    connection must present."""
    return _load(_transport(kind).inbox)(ipc_dir, host, token)


def open_outlets(kind: str, ipc_dir: str | Path, token: bytes = b"",
                 tcp_everywhere: bool = False) -> Outlets:
    """A host's outlets on transport ``kind`` (hosts on other machines over TCP, or every host
    with ``tcp_everywhere``, where the transport speaks TCP)."""
    return _load(_transport(kind).outlets)(ipc_dir, token, tcp_everywhere)


def ipc_dir_for(run_id: str, base: str | None = None) -> Path:
    """A short directory for the run's ipc sockets."""
    root = Path(base or os.environ.get("FSACTORS_IPC_DIR", "/tmp"))
    d = root / f"fsa-{run_id}"
    d.mkdir(parents=True, exist_ok=True)
    return d
