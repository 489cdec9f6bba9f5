"""What a run's driver keeps of the messages its hosts send it (the Ray driver and the
in-process one alike)."""

from __future__ import annotations

from typing import Any, Callable

from fsactors import dataplane as dp
from fsactors.runtime.run_info import HB_PREFIX


class DriverInbox:
    """Each topic's latest message and count, the nodes' latest heartbeats and the last plain
    payload, from a host's batches. The driver sets ``codec``, ``latest``, ``counts``,
    ``heartbeats``, ``last_raw`` and ``on_message``."""

    codec: Any
    latest: dict[str, Any]
    counts: dict[str, int]
    heartbeats: dict[str, Any]
    last_raw: bytes | None
    on_message: Callable[[str, int, Any], None] | None

    def on_data(self, topic_b: bytes, step_b: bytes, payload: bytes) -> None:
        """One message of a host's batch: kept as the topic's latest, counted, handed to
        ``on_message`` (a host's heartbeats: each node's)."""
        topic = topic_b.decode()
        step = dp.unpack_step(step_b)
        msg, plain = self.codec.loads_checked(payload)
        if topic.startswith(HB_PREFIX):  # a host's heartbeats: one topic per node
            self.last_raw = None
            for hb in msg:
                self.heartbeats[hb.node] = hb
                if self.on_message is not None:
                    self.on_message(f"{hb.node}/heartbeat", step, hb)
            return
        # the message's own pickle, for a recorder (None where it holds shared memory)
        self.last_raw = payload if plain else None
        self.latest[topic] = msg
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if self.on_message is not None:
            self.on_message(topic, step, msg)
