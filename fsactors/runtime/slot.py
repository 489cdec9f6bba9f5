"""One hosted node (:class:`Slot`): the node, its input queues, its timer, its counters, and the
heartbeat and stats built from them."""

from __future__ import annotations

import collections
import math
from typing import Any

from fsactors.actors.base import Node
from fsactors.messages import Heartbeat, Lifecycle
from fsactors.phaselock import PhaseLock
from fsactors.runtime.faults import Fault
from fsactors.runtime.inputs import InputQueue


def percentiles(values: Any, qs: tuple[float, ...]) -> tuple[float, ...]:
    """Percentiles (``qs`` as fractions) of a few hundred values, interpolated linearly between
    closest ranks as numpy's default does, cheaper than ``np.percentile`` for so few."""
    a = sorted(values)
    out = []
    for q in qs:
        pos = (len(a) - 1) * q
        lo = int(pos)
        hi = min(lo + 1, len(a) - 1)
        out.append(a[lo] + (a[hi] - a[lo]) * (pos - lo))
    return tuple(out)


def node_health(node: Node) -> dict[str, Any]:
    """The node's own health fields; an exception in them becomes ``health_error``."""
    try:
        return node.health()
    except Exception as e:  # noqa: BLE001 - health must never crash the host
        return {"health_error": repr(e)}


class Slot:
    """One hosted node with its buffers and statistics. ``fwd_remote``/``fb_remote``: the
    producers on other hosts whose END of this step (forward edges) or of the previous one
    (feedback edges) the node waits for in lockstep."""

    def __init__(self, name: str, node: Node, period: float | None, critical: bool):
        self.name = name
        self.node = node
        self.period = period
        self.next_timer = 0.0
        self.critical = critical
        self.inputs: dict[str, InputQueue] = {}
        self.proc_ms: collections.deque[float] = collections.deque(maxlen=256)
        self.drops = 0
        self.errors = 0
        self.nan_outputs = 0
        self.last_error = ""
        self.rejected = 0
        self.last_rejected = ""
        self.hb_seq = 0
        self.faults_seen = (0, 0)  # (errors, nan) at the last heartbeat
        self.fault: Fault | None = None
        self.nan_mode = False
        self.activated_at: float | None = None
        self.fwd_remote: set[str] = set()
        self.fb_remote: set[str] = set()
        self.pct_cache = (0.0, 0.0)
        self.replay = False  # outputs come from a recording (replay), the node does not run
        self.triggers: frozenset[str] = frozenset()  # inputs whose messages fire the timer (wall)
        self.lock: PhaseLock | None = None  # the timer's phase lock (wall clock, triggers)

    def heartbeat(self, t: float) -> Heartbeat:
        """The node's heartbeat at run time ``t`` (s): not ok after new errors or NaN outputs,
        with a stale input (past its deadline while active), or when the node failed."""
        self.hb_seq += 1
        if self.proc_ms and (self.hb_seq % 10 == 1):
            self.pct_cache = percentiles(self.proc_ms, (0.50, 0.99))
        ages, stale = [], []
        node = self.node
        lifecycle = node.lifecycle
        active = lifecycle is Lifecycle.ACTIVE  # (node.active)
        for st in self.inputs.values():
            spec = st.spec
            if spec is None or st.control:
                continue
            ref = st.last_rx if st.last_rx is not None else self.activated_at
            if ref is None:
                ages.append((st.name, math.inf))
                continue
            age = t - ref
            ages.append((st.name, round(age, 6)))
            if spec.deadline_s and active and age > spec.deadline_s:
                stale.append(st.name)
        faults = (self.errors, self.nan_outputs)
        new_faults = faults != self.faults_seen
        self.faults_seen = faults
        extra = tuple(sorted(node_health(node).items()))
        return Heartbeat(
            stamp=t, node=self.name, seq=self.hb_seq, lifecycle=lifecycle,
            ok=not new_faults and not stale and lifecycle is not Lifecycle.FAILED,
            proc_p50_ms=self.pct_cache[0], proc_p99_ms=self.pct_cache[1], drops=self.drops,
            errors=self.errors, nan_outputs=self.nan_outputs, last_error=self.last_error,
            rejected=self.rejected, last_rejected=self.last_rejected,
            input_age_s=tuple(ages), stale_inputs=tuple(stale), extra=extra,
        )

    def stats(self) -> dict[str, Any]:
        """The node's counters for the driver and the dashboard."""
        return {
            "lifecycle": self.node.lifecycle.value, "errors": self.errors, "drops": self.drops,
            "nan_outputs": self.nan_outputs, "last_error": self.last_error,
            "rejected": self.rejected, "last_rejected": self.last_rejected,
            "inputs": {n: st.count for n, st in self.inputs.items() if not st.control},
            "health": node_health(self.node),
        }
