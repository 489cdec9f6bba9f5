"""Where a host listens, and which machine it is on (hosts on one machine share Unix sockets
and shared memory, whatever Ray node they run on)."""

from __future__ import annotations

import functools
import socket
from dataclasses import dataclass
from pathlib import Path


@functools.cache
def machine_id() -> str:
    """This machine (host name and boot id)."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        boot = ""
    return f"{socket.gethostname()}:{boot}"


@dataclass(frozen=True)
class PeerAddress:
    """Where a host listens: its machine (:func:`machine_id`), and its TCP (ip, port) if it
    listens on TCP."""

    machine: str = ""
    tcp: tuple[str, int] | None = None
