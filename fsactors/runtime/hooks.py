"""The points where recording, tracing, the in-process runner and probes attach to a host.

Each hook is a list of callables, called in order on the host's thread (keep them short: they
run inside the step). A host attaches its own (tracing, recording) when it is configured; a
caller may append more, and ``RunInfo.host_hooks`` names functions (``"module:function"``,
called with the configured :class:`~fsactors.runtime.host.NodeHost`) that attach theirs in every
host of a run, Ray actors included.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

from fsactors.messages import Heartbeat, Message

# on_publish(topic, msg, step, payload): a node published ``msg`` on ``topic`` at ``step`` (-1 in
# wall mode); ``payload``: its pickle where it went to another host and holds no shared
# memory, else None
OnPublish = Callable[[str, Message, int, "bytes | None"], None]
# on_heartbeats(heartbeats, step, t): the host built its nodes' heartbeats at run time ``t``
OnHeartbeats = Callable[[tuple[Heartbeat, ...], int, float], None]
# on_step_done(step, t, info): a lockstep step is done (step -1: a turn of the wall loop);
# what a hook puts in ``info`` goes to the driver with the step
OnStepDone = Callable[[int, float, dict[str, Any]], None]
# on_exit(): the loop ends, or the host is about to die (an injected crash, a failed loop)
OnExit = Callable[[], None]


@dataclass
class HostHooks:
    on_publish: list[OnPublish] = field(default_factory=list)
    on_heartbeats: list[OnHeartbeats] = field(default_factory=list)
    on_step_done: list[OnStepDone] = field(default_factory=list)
    on_exit: list[OnExit] = field(default_factory=list)

    def exit(self) -> None:
        for hook in self.on_exit:
            hook()


def attach_named(host: Any, refs: tuple[str, ...]) -> None:
    """Call each ``"module:function"`` in ``refs`` with ``host``."""
    for ref in refs:
        module, _, name = ref.partition(":")
        getattr(importlib.import_module(module), name)(host)
