"""Which heartbeats a recording or a dashboard needs: each node's at ``period_s`` (run-clock
seconds), and at once whenever its ``ok`` flag or lifecycle changes. A host publishes one
heartbeat per node per 10 ms step; every one of them still reaches the supervisor."""

from __future__ import annotations

from fsactors.messages import Heartbeat


class HeartbeatThinner:
    """``keep(hb, t)``: whether ``hb`` (published at run time ``t`` s) is kept."""

    def __init__(self, period_s: float = 0.1):
        self.period_s = period_s
        self._last: dict[str, tuple[float, bool, object]] = {}

    def keep(self, hb: Heartbeat, t: float) -> bool:
        prev = self._last.get(hb.node)
        if prev is not None and (hb.ok, hb.lifecycle) == prev[1:] \
                and t - prev[0] < self.period_s - 1e-9:
            return False
        self._last[hb.node] = (t, hb.ok, hb.lifecycle)
        return True
