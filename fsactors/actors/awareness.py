"""Awareness node: laps, lap kind, finish, track limits and the skidpad circle from the vehicle
state and the map (core: :class:`MapAwarenessTracker`)."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.mapping.awareness import MapAwarenessTracker
from fsactors.messages import ConeMap, MapAwareness, TrackBoundaries, VehicleState, merge_traces
from fsactors.missions import PathMode, path_modes


class AwarenessParams(Params):
    path_mode: path_modes(*(m for m in PathMode if m is not PathMode.INSPECTION)) = PathMode.TRACKDRIVE
    laps: int | None = Field(None, ge=1, le=100)  # default: the mission's (trackdrive 10, ...)
    near_finish_m: float = Field(10.0, gt=0.0, le=100.0)
    track_margin_m: float = Field(0.5, ge=0.0, le=5.0)
    # without an orange gate: the start line is laid where the car has driven this far from the
    # start (FS staging is 6 m behind the timekeeping line), and a lap needs this much driving
    # (or half the mapped loop, once closed) before the line counts again; m
    lap_line_m: float = Field(10.0, ge=0.0, le=100.0)
    min_lap_m: float = Field(100.0, gt=0.0, le=5000.0)
    # skidpad circle centres in the map frame (m), e.g. from the aligned layout
    right_center: tuple[float, float] | None = None
    left_center: tuple[float, float] | None = None


class AwarenessNode(Node):
    """Inputs ``state``, ``map`` (optional: big orange gates), ``boundaries`` (optional: track
    limits); output ``awareness`` after each state. ``on_params`` accepts skidpad centres
    ``{"right_center": (x, y), "left_center": (x, y)}``."""

    kind = "awareness"
    Params = AwarenessParams
    inputs = {
        "state": Input(VehicleState),
        "map": Input(ConeMap, required=False),
        "boundaries": Input(TrackBoundaries, required=False),
    }
    outputs = {"awareness": MapAwareness}

    def on_configure(self) -> None:
        p = self.params
        self.tracker = MapAwarenessTracker(p.path_mode, p.laps, p.near_finish_m, p.track_margin_m,
                                           lap_line_m=p.lap_line_m, min_lap_m=p.min_lap_m)
        if p.right_center is not None and p.left_center is not None:
            self.tracker.set_skidpad(p.right_center, p.left_center)
        self._latest: dict[str, Any] = {}

    def on_input(self, port: str, msg: Any, now: float) -> None:
        self._latest[port] = msg
        if port == "map":
            self.tracker.set_cones(msg.xy, msg.color)
        elif port == "boundaries":
            self.tracker.set_boundaries(msg.left, msg.right, msg.loop_closed)
        elif port == "state":
            s = self.tracker.update(msg.x, msg.y, msg.yaw)
            self.emit("awareness", MapAwareness(
                stamp=msg.stamp, trace=merge_traces(*self._latest.values()),
                laps_completed=s.laps_completed, lap_kind=s.lap_kind,
                finish_reached=s.finish_reached, near_finish=s.near_finish,
                out_of_track=s.out_of_track, skidpad_circle=s.skidpad_circle,
                central_crossings=s.central_crossings, distance_m=s.distance_m))

    def on_params(self, values: dict[str, Any]) -> None:
        if "right_center" in values and "left_center" in values:
            self.tracker.set_skidpad(values["right_center"], values["left_center"])

    def health(self) -> dict[str, Any]:
        t = self.tracker
        return {"gate_known": t.start_gate is not None, "lap_mode": t.lap_mode or "undecided",
                "laps": t.state.laps_completed,
                "out_of_track": t.state.out_of_track}
