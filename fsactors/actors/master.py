"""Master node: the entry point of the AS.

It runs the AS state machine on what the VCU reports (switches, Go, AS_STATE), what the
supervisor reports (node health) and what map awareness reports (mission progress); it selects the
mission, hands initial-state parameters to the planner when the car is ready, activates planner
and controller only in AS Driving (and deactivates them when it is left), requests the E-stop on a
critical failure, and publishes the AS state (which doubles as its heartbeat for the CAN gateway's
watchdog) and the mission status the gateway sends to the VCU.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.causes import emergency_reason
from fsactors.messages import (
    AsState,
    AsStatus,
    EmergencyRequest,
    HealthReport,
    LifecycleCommand,
    MapAwareness,
    MissionStatus,
    ParamUpdate,
    VcuStatus,
    VehicleState,
    WheelSpeeds,
    merge_traces,
)
from fsactors.missions import MissionName, get_mission
from fsactors.statemachine import AsInputs, AsStateMachine

# ADS-DV: FINISHED and NEUTRAL only when every wheel is below 10 rpm. Wheel speeds are noisy
# (~1 rpm) and reach the VCU one frame later, so the AS asks for margin and a short hold.
STANDSTILL_RPM = 5.0
STANDSTILL_HOLD_S = 0.3


class MasterParams(Params):
    mission: MissionName = MissionName.SKIDPAD
    ready_hold_s: float = Field(5.0, ge=5.0, le=60.0)  # FS T14.8.4: at least 5 s in AS Ready
    r2d_hold_s: float = Field(3.0, ge=3.0, le=60.0)  # FS T14.8.5: no motion for 3 s
    ebs_hold_s: float = Field(15.0, ge=0.0, le=120.0)
    vcu_mismatch_s: float = Field(0.1, gt=0.0, le=5.0)
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)


class MasterNode(Node):
    kind = "master"
    Params = MasterParams
    inputs = {
        "vcu": Input(VcuStatus, doc="decoded VCU2AI state from the CAN gateway"),
        "wheels": Input(WheelSpeeds, required=False, doc="standstill check"),
        "health": Input(HealthReport, doc="the supervisor's view of every node"),
        "awareness": Input(MapAwareness, required=False, doc="mission progress"),
        "state": Input(VehicleState, required=False, doc="pose handed to the planner"),
    }
    outputs = {
        "as_status": AsStatus,
        "mission": MissionStatus,
        "emergency": EmergencyRequest,
        "activation": LifecycleCommand,
        "planner_params": ParamUpdate,
    }

    def on_configure(self) -> None:
        p = self.params
        self.mission = get_mission(p.mission)
        self.sm = AsStateMachine(ready_hold_s=p.ready_hold_s, r2d_hold_s=p.r2d_hold_s,
                                 ebs_hold_s=p.ebs_hold_s, vcu_mismatch_s=p.vcu_mismatch_s)
        self.vcu: VcuStatus | None = None
        self.health_report: HealthReport | None = None
        self.wheels: WheelSpeeds | None = None
        self.awareness: MapAwareness | None = None
        self.state: VehicleState | None = None
        self.transitions: list[tuple[float, str]] = []
        self.motion_since: float | None = None
        self.active_sent: bool | None = None
        self.still_since: float | None = None

    def on_input(self, port: str, msg: Any, now: float) -> None:
        if port == "health":
            self.health_report = msg
        else:
            setattr(self, port, msg)

    def _standstill(self, now: float) -> bool:
        w = self.wheels
        if w is None:
            return True
        if max(abs(w.fl_rpm), abs(w.fr_rpm), abs(w.rl_rpm), abs(w.rr_rpm)) >= STANDSTILL_RPM:
            self.still_since = None
            return False
        if self.still_since is None:
            self.still_since = now
        return now - self.still_since >= STANDSTILL_HOLD_S

    def _inputs(self, now: float) -> AsInputs:
        v, h = self.vcu, self.health_report
        running_s = 0.0 if self.motion_since is None else now - self.motion_since
        return AsInputs(
            mission_selected=v is not None and v.ami == self.mission.ami,
            asms_on=v is not None and v.asms_on,
            ts_active=v is not None and v.tsms_on,
            ebs_armed=v is not None and v.ebs_armed,
            go=v is not None and v.go,
            res_estop=False,  # the RES opens the SDC: seen as the VCU's own EMERGENCY
            mission_complete=self.mission.complete(self.awareness, running_s),
            standstill=self._standstill(now),
            critical_failure=h is not None and h.critical,
            all_nodes_ready=h is not None and h.all_ready,
            vcu_as_state=v.as_state if v is not None else None,
        )

    def on_timer(self, now: float) -> None:
        was = self.sm.state
        for t in self.sm.update(now, self._inputs(now)):
            self.transitions.append((now, t))
        state = self.sm.state
        if self.motion_since is None and self.sm.motion_allowed(now):
            self.motion_since = now
        trace = merge_traces(self.vcu, self.health_report, self.awareness)
        if state is AsState.READY and was is not AsState.READY and self.state is not None:
            s = self.state
            self.emit("planner_params", ParamUpdate(stamp=now, trace=trace,
                                                    values=(("start_pose", (s.x, s.y, s.yaw)),)))
        active = state is AsState.DRIVING
        if active != self.active_sent:
            self.active_sent = active
            self.emit("activation", LifecycleCommand(stamp=now, trace=trace, active=active))
        if self.sm.request_estop():
            reason = emergency_reason(self.sm.emergency_reason, self.health_report.reasons
                                      if self.health_report is not None else ())
            self.emit("emergency", EmergencyRequest(stamp=now, trace=trace, reason=reason,
                                                    source=self.name))
        aw = self.awareness
        self.emit("as_status", AsStatus(stamp=now, trace=trace, state=state,
                                        substate=self.sm.substate, mission=self.mission.name))
        self.emit("mission", MissionStatus(
            stamp=now, trace=trace, mission=self.mission.name, status=self.sm.mission_status(),
            lap=aw.laps_completed if aw else 0,
            complete=self.mission.complete(aw, 0.0 if self.motion_since is None
                                           else now - self.motion_since)))

    def health(self) -> dict[str, Any]:
        return {"as_state": self.sm.state.name, "substate": self.sm.substate,
                "emergency_reason": self.sm.emergency_reason,
                "transitions": len(self.transitions)}
