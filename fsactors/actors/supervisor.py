"""Supervisor node: turns every node's heartbeat into one health view for the master.

The runtime wires the ``heartbeat`` input to every host's heartbeats (one per node per step in
lockstep, every 20 ms on the wall clock) and tells the supervisor which nodes exist, which are
critical and their heartbeat timeouts (``ctx.extra["nodes"]``). A node fails when its heartbeat
is missing for longer than its timeout (actor death, hang), or a heartbeat reports a new
exception, a NaN output or an input past its deadline. ``critical`` is set while any critical
node fails; the master decides what that means in the current AS state.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.causes import NodeFailure
from fsactors.messages import Heartbeat, HealthReport, Lifecycle


class SupervisorParams(Params):
    default_timeout_s: float = Field(0.03, gt=0.0, le=10.0)
    startup_grace_s: float = Field(1.0, ge=0.0, le=60.0)  # no "missed heartbeat" before this
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)


class SupervisorNode(Node):
    kind = "supervisor"
    Params = SupervisorParams
    inputs = {"heartbeat": Input(Heartbeat, required=False, doc="wired by the runtime")}
    outputs = {"health": HealthReport}

    def on_configure(self) -> None:
        self.expected: dict[str, dict[str, Any]] = dict(self.ctx.extra.get("nodes", {}))
        self.last: dict[str, Heartbeat] = {}
        self.last_t: dict[str, float] = {}
        self.failing: dict[str, str] = {}
        self.failures = 0

    def on_input(self, port: str, msg: Heartbeat, now: float) -> None:
        self.last[msg.node] = msg
        self.last_t[msg.node] = msg.stamp
        self.expected.setdefault(msg.node, {"critical": True})

    def _status(self, name: str, now: float) -> tuple[str, str]:
        spec = self.expected.get(name, {})
        timeout = spec.get("heartbeat_timeout_s", self.params.default_timeout_s)
        hb = self.last.get(name)
        if hb is None:
            if now > self.params.startup_grace_s:
                return "fail", NodeFailure.NO_HEARTBEAT.text()
            return "warn", "starting"
        age = now - self.last_t[name]
        if age > timeout + 1e-9:
            return "fail", NodeFailure.MISSED_HEARTBEAT.text(f"({age * 1e3:.0f} ms)")
        if hb.nan_outputs and not hb.ok:
            return "fail", NodeFailure.NAN_OUTPUT.text(hb.last_error)
        if not hb.ok and hb.stale_inputs:
            return "fail", NodeFailure.STALE_INPUT.text(",".join(hb.stale_inputs))
        if not hb.ok:
            return "fail", NodeFailure.ERROR.text(hb.last_error)
        if hb.lifecycle in (Lifecycle.CREATED, Lifecycle.FAILED):
            return "warn", hb.lifecycle.value
        return "ok", ""

    def on_timer(self, now: float) -> None:
        statuses, reasons = [], []
        critical = False
        all_ready = bool(self.expected)
        for name in sorted(self.expected):
            status, why = self._status(name, now)
            statuses.append((name, status))
            if status != "ok":
                all_ready = False
            if status == "fail":
                reasons.append(f"{name}: {why}")
                if self.expected[name].get("critical", True):
                    critical = True
                if name not in self.failing:
                    self.failures += 1
                self.failing[name] = why
            else:
                self.failing.pop(name, None)
        self.emit("health", HealthReport(stamp=now, nodes=tuple(statuses), all_ready=all_ready,
                                         critical=critical, reasons=tuple(reasons)))

    def health(self) -> dict[str, Any]:
        return {"failing": len(self.failing), "failures": self.failures}
