"""A hosted node's input queues: what each input buffers, what a step may take from it (by the
producer's step and the input's policy), and the check every message passes on delivery."""

from __future__ import annotations

import collections
from typing import Any, Protocol

from fsactors.messages import Message
from fsactors.graph.spec import HEARTBEAT_INPUT, InputSpec

# The run-clock window a delivered message's stamp must lie in (s): a little ahead (the clocks of
# two computers, a producer's own latency compensation), and not so old that it can only be a
# stuck or replayed sample. Outside it the message is rejected and counted, never delivered.
STAMP_AHEAD_S = 1.0
STAMP_MAX_AGE_S = 10.0
# Messages an input buffers at most (or its queue depth if larger): in lockstep a buffer holds
# a few steps' messages, in wall mode those of one pump; past it the oldest go, counted as drops.
INPUT_BUFFER_CAP = 4096


def rejection(msg: Any, now: float) -> str:
    """Why ``msg`` may not be delivered at run-clock time ``now`` (s), "" if it may: its stamp
    outside [now - STAMP_MAX_AGE_S, now + STAMP_AHEAD_S], or what :meth:`Message.problem`
    finds."""
    try:
        s = msg.stamp
        if not now - STAMP_MAX_AGE_S <= s <= now + STAMP_AHEAD_S:
            return (f"stamp {s!r} outside [{now - STAMP_MAX_AGE_S:.3f}, "
                    f"{now + STAMP_AHEAD_S:.3f}] s of the run clock")
        return msg.problem()
    except Exception as e:  # noqa: BLE001 - not a message at all (a foreign peer's object)
        return f"not a message: {type(msg).__name__} ({type(e).__name__})"


class DropCounter(Protocol):
    """What counts an input's drops (a hosted node's :class:`~fsactors.runtime.slot.Slot`)."""

    drops: int


class InputQueue:
    """One input of a hosted node: its buffer of (producer step, message), its counters, and the
    latest message kept while the node is inactive. ``control``: ``lifecycle``/``params``
    (delivered whatever the node's state); ``feedback``: fed from the previous step."""

    __slots__ = ("name", "spec", "buf", "last_rx", "count", "control", "pending", "feedback",
                 "cap")

    def __init__(self, name: str, spec: InputSpec | None, control: bool = False,
                 feedback: bool | None = None):
        self.name = name
        self.feedback = bool(spec and spec.feedback) if feedback is None else feedback
        self.spec = spec
        self.buf: collections.deque[tuple[int, Message]] = collections.deque()
        self.last_rx: float | None = None
        self.count = 0
        self.control = control
        self.pending: Message | None = None  # latest message kept while the node is inactive
        self.cap = max(INPUT_BUFFER_CAP, spec.depth if spec is not None else 0)

    def push(self, entry: tuple[int, Message], drops: DropCounter) -> None:
        """Buffer ``entry`` (producer step, message); a full buffer drops its oldest (counted in
        ``drops.drops``)."""
        buf = self.buf
        if len(buf) >= self.cap:
            buf.popleft()
            drops.drops += 1
        buf.append(entry)

    def take(self, limit: int | None, drops: DropCounter) -> list[Message]:
        """The messages of producer steps ≤ ``limit`` (all with None: wall mode), in order,
        thinned by the input's policy (``latest``: the newest; ``queue``: the newest ``depth``),
        what is thinned out counted in ``drops.drops``."""
        buf = self.buf
        if not buf:
            return []
        if limit is None:
            taken = [m for _, m in buf]
            buf.clear()
        elif self.name == HEARTBEAT_INPUT:
            # many producers: their steps interleave in arrival order, so filter (not a prefix),
            # and sort by (step, node) so the order does not depend on who answered first
            due = sorted(((s, m) for s, m in buf if s <= limit), key=lambda e: (e[0], e[1].node))
            rest = [(s, m) for s, m in buf if s > limit]
            buf.clear()
            buf.extend(rest)
            taken = [m for _, m in due]
        else:  # one producer per input: its steps arrive in order
            taken = []
            while buf and buf[0][0] <= limit:
                taken.append(buf.popleft()[1])
        if not taken or self.control or self.spec is None:
            return taken
        if self.spec.policy == "latest" and len(taken) > 1:
            drops.drops += len(taken) - 1
            taken = taken[-1:]
        elif self.spec.policy == "queue" and len(taken) > self.spec.depth:
            drops.drops += len(taken) - self.spec.depth
            taken = taken[-self.spec.depth:]
        return taken

