"""The one interface every transport gives the runtime: an :class:`Inbox` and :class:`Outlets`.

Every host (one Ray actor, or the driver process) binds one inbox at a path derived from its
name, so a restarted actor rebinds the same path and its peers reconnect by themselves. A
publisher holds one outlet connection per remote host it sends to; what a peer cannot take yet
(not up, or not reading) waits in the outlet, so nothing is lost to a slow joiner and sends never
block, and ordering is FIFO per (sender, receiver) pair, which the lockstep protocol relies on.
A message is a list of byte strings (its parts, :mod:`fsactors.dataplane.framing`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from fsactors.dataplane.peers import PeerAddress


@runtime_checkable
class Inbox(Protocol):
    """Where one host receives everything; built as ``Inbox(ipc_dir, host, token)``."""

    bad_frames: int  # frames that were not data-plane frames (dropped)
    refused: int  # connections closed for breaking the protocol (TCP)

    def listen_tcp(self, ip: str) -> tuple[str, int]:
        """Also listen on TCP at ``ip``; returns (ip, port). ValueError where not supported."""

    def recv(self, timeout_ms: float | None) -> list[bytes] | None:
        """One message's parts, or None after ``timeout_ms`` (None: block; 0: only what is
        queued) or for a frame that is not a data-plane frame."""

    def buffered(self) -> list[bytes] | None:
        """The next message already read along with an earlier ``recv``, without waiting."""

    def close(self) -> None: ...


@runtime_checkable
class Outlets(Protocol):
    """One host's connections to the others; built as ``Outlets(ipc_dir, token,
    tcp_everywhere)`` (``tcp_everywhere``: TCP even to hosts on this machine)."""

    def send(self, host: str, parts: list[bytes]) -> None:
        """Send now, or queue behind what waits for ``host``; never blocks."""

    def retry_in_ms(self) -> float | None:
        """Milliseconds until queued messages are worth another try; None if none wait."""

    def flush(self) -> None:
        """Try again to send what waits."""

    def set_peers(self, where: dict[str, PeerAddress]) -> None:
        """Where the hosts listen (a host that moved gets a new connection)."""

    def close(self) -> None: ...


def recv_sending(inbox: Inbox, out: Outlets | None, timeout_ms: float | None) -> list[bytes] | None:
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
