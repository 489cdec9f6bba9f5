"""``MyPlanner``: a skidpad planner written outside fsactors, as a team would write its own.

It drives the figure of eight at one constant speed (capped by the mission's ``v_max``), where
the fsactors planner runs a speed profile over the curvature. The circles come from the mapper's
aligned layout (``skidpad_centers``, ``entry_yaw`` through the ``params`` input) or, until the
layout is known, from the car's pose when planning starts.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from fsactors.actors import Input, Node, Params
from fsactors.messages import Path, VehicleState, merge_traces

from my_planner.figure_eight import constant_speed, figure_eight, skidpad_from_pose


class MyPlannerParams(Params):
    path_mode: Literal["skidpad"] = Field("skidpad", description="the only path it drives")
    v_max: float = Field(10.0, gt=0.0, le=40.0, description="the mission's speed cap, m/s")
    cruise_speed: float = Field(7.0, gt=0.0, le=20.0, description="speed on the circles, m/s")
    a_lat_max: float = Field(6.0, gt=0.0, le=20.0, description="lateral acceleration limit, m/s²")
    decel: float = Field(3.0, gt=0.0, le=10.0, description="braking to the stop, m/s²")
    entry_m: float = Field(15.0, ge=1.0, le=50.0, description="start to centre point, m")
    stop_m: float = Field(18.0, ge=1.0, le=30.0,
                          description="centre point to the stop, m (the stop zone: 12 to 25 m)")
    spacing: float = Field(0.25, ge=0.05, le=2.0, description="between waypoints, m")
    rate_hz: float = Field(10.0, gt=0.0, le=100.0, description="how often the path is sent, Hz")


class MyPlanner(Node):
    """The skidpad's figure of eight at a constant speed."""

    kind = "my_planner"
    Params = MyPlannerParams
    inputs = {"state": Input(VehicleState, doc="pose of base_link in the map frame")}
    outputs = {"path": Path}
    autostart = False  # the master activates it in AS Driving

    def on_configure(self) -> None:
        self.state: VehicleState | None = None
        self.layout: dict[str, Any] = {}
        self.path: Path | None = None
        self.layout_updates = 0

    def on_params(self, values: dict[str, Any]) -> None:
        """The aligned layout (mapper) or the start pose (master): the path is built anew."""
        self.layout.update(values)
        self.layout_updates += 1
        self.path = None

    def on_input(self, port: str, msg: VehicleState, now: float) -> None:
        if np.isfinite([msg.x, msg.y, msg.yaw]).all():
            self.state = msg

    def on_timer(self, now: float) -> None:
        if not self.active or self.state is None:
            return
        if self.path is None:
            self.path = self._build()
        p = self.path
        self.emit("path", Path(stamp=now, trace=merge_traces(self.state), xy=p.xy, speed=p.speed,
                               curvature=p.curvature, mode="global", closed=False))

    def _build(self) -> Path:
        p = self.params
        if "skidpad_centers" in self.layout:
            right, left = (np.asarray(c, float) for c in self.layout["skidpad_centers"])
            yaw = float(self.layout["entry_yaw"])
        else:
            pose = self.layout.get("start_pose") or (self.state.x, self.state.y, self.state.yaw)
            right, left, yaw = skidpad_from_pose(*pose, p.entry_m)
        # start the entry behind the car, so that the car is on the path whatever the layout
        centre = 0.5 * (right + left)
        entry = max(p.entry_m, float(np.hypot(self.state.x - centre[0], self.state.y - centre[1])))
        xy, kappa, stop_s = figure_eight(right, left, yaw, entry + 2.0, p.stop_m, p.spacing)
        speed = constant_speed(xy, kappa, min(p.cruise_speed, p.v_max), p.a_lat_max, p.decel,
                               stop_s)
        return Path(stamp=0.0, xy=xy, speed=speed, curvature=kappa, mode="global")

    def health(self) -> dict[str, Any]:
        return {"layout_updates": self.layout_updates,
                "waypoints": 0 if self.path is None else len(self.path.xy)}
