"""fsactors.dataplane: brokerless pub/sub between the hosts of a run.

One interface (:mod:`~fsactors.dataplane.interface`: an :class:`Inbox` per host, its
:class:`Outlets` to the others), transports behind it found by name
(:mod:`~fsactors.dataplane.registry`: ``sockets``, ``zmq``, and those of installed packages),
the frames and wire messages (:mod:`~fsactors.dataplane.framing`), and the message codec with
shared memory for large arrays (:mod:`~fsactors.dataplane.codec`). Messages never travel
through Ray.
"""

from fsactors.dataplane.codec import SHM_RING, SHM_THRESHOLD, Codec
from fsactors.dataplane.framing import (pack_parts, pack_step, pack_tick, unpack_parts,
                                        unpack_step, unpack_tick)
from fsactors.dataplane.interface import Inbox, Outlets, recv_sending
from fsactors.dataplane.peers import PeerAddress, machine_id
from fsactors.dataplane.registry import (Transport, available, default_transport, ipc_dir_for,
                                         open_inbox, open_outlets, register_transport,
                                         transports)

__all__ = [
    "SHM_RING", "SHM_THRESHOLD", "Codec", "Inbox", "Outlets", "PeerAddress", "Transport",
    "available", "default_transport", "ipc_dir_for", "machine_id", "open_inbox", "open_outlets",
    "pack_parts", "pack_step", "pack_tick", "recv_sending", "register_transport", "transports",
    "unpack_parts", "unpack_step", "unpack_tick",
]
