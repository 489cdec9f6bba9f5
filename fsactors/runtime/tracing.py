"""Tracing (``RunInfo.trace``): a digest of every message a host publishes, sent to the driver
with each step done, so two runs can be compared message by message."""

from __future__ import annotations

from typing import Any

from fsactors.messages import Message, digest
from fsactors.runtime.hooks import HostHooks


class Tracer:
    """Collects ``(topic, stamp, digest)`` per publication; hands a step's to the driver."""

    def __init__(self) -> None:
        self.entries: list[tuple[str, float, str]] = []

    def attach(self, hooks: HostHooks) -> None:
        hooks.on_publish.append(self.on_publish)
        hooks.on_step_done.append(self.on_step_done)

    def on_publish(self, topic: str, msg: Message, step: int, payload: bytes | None) -> None:
        self.entries.append((topic, msg.stamp, digest(msg)))

    def on_step_done(self, step: int, t: float, info: dict[str, Any]) -> None:
        info["trace"], self.entries = self.entries, []
