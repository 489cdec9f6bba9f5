"""Planner node: the racing line (local or global) or the mission's fixed path, with its speed
profile, published as a :class:`Path` at ``rate_hz``.

Phases (see :func:`fsactors.planning.missions.driving_phase`): autocross and the trackdrive
discovery lap use the local line from the cones around the car; after loop closure the trackdrive
uses the global line, computed once. Skidpad and acceleration follow fixed paths built from the
layout: circle centres / lane start given by ``on_params`` (``skidpad_centers`` =
((xr, yr), (xl, yl)) and ``entry_yaw``, or ``start_pose`` = (x, y, yaw)), or a layout file
(loaded with ``fsactors.sim.track_formats.load_track``; ``layout_transform`` = 2x3 [R | t] maps
it into the map frame), or else the car's pose when planning starts. When the mission says stop,
a stop point ``v² / (2 stop_decel)`` ahead (at most ``stop_within_m``, braking up to ``a_brake``)
is fixed in the map and the profile ends there. A local line's end is its sensing horizon: the
profile slows to ``local_end_speed`` there (the rules' tightest corner, so whatever lies beyond
can be taken), and the path also carries the profile without that ramp (``preview_speed``) for
the controller's preview, since the horizon moves on with the car. Inspection publishes nothing
(the controller generates its commands).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from pydantic import Field

from fsactors.actors.base import Input, Node, Params
from fsactors.messages import MapAwareness, Path, TrackBoundaries, VehicleState, merge_traces
from fsactors.missions import PathMode, path_modes
from fsactors.planning.geometry import arc_length, project
from fsactors.planning.missions import (
    MissionPath,
    acceleration_path,
    driving_phase,
    fit_lane,
    skidpad_from_start,
    skidpad_path,
    stop_s_in_zone,
)
from fsactors.planning.racing_line import LineParams, local_racing_line, racing_line
from fsactors.planning.speed_profile import DriveLimit, SpeedLimits, speed_profile
from fsactors.vehicle import VehicleParams

_V = VehicleParams()


class PlannerParams(Params):
    path_mode: path_modes(*(m for m in PathMode if m is not PathMode.CUSTOM)) = PathMode.TRACKDRIVE
    v_max: float = Field(15.0, gt=0.0, le=40.0)  # m/s
    a_lat_max: float = Field(_V.lat_accel_max, gt=0.0, le=30.0)  # m/s²
    a_accel: float = Field(_V.accel_max, gt=0.0, le=20.0)  # m/s²
    # plan on the car's own drive envelope as well (its axles' torque less drag and rolling
    # resistance, fsactors.planning.speed_profile.DriveLimit), capped by a_accel. Off: with
    # today's short discovery line the slower profile led the car into cones on more real
    # layouts than it saved (bench/README.md); the benchmarks' oracle always uses it
    drive_envelope: bool = False
    a_brake: float = Field(_V.decel_max, gt=0.0, le=20.0)  # m/s²
    # the steering the speed profile plans with (rad, rad/s), within the car's: a limit of its
    # own, like the accelerations above (default: the ADS-DV's)
    steer_max: float = Field(_V.steer_max, gt=0.0, lt=math.radians(45))
    steer_rate_max: float = Field(_V.steer_rate_max, gt=0.0, le=20.0)
    stop_decel: float = Field(4.0, gt=0.0, le=20.0)  # m/s², finishing stops
    # m: a finishing stop that would run longer at stop_decel brakes harder (up to a_brake) to
    # end within this distance of where it starts (the stop zone: 30 m past the finish line)
    stop_within_m: float = Field(20.0, gt=0.0, le=200.0)
    spacing: float = Field(0.5, ge=0.1, le=2.0)  # m between waypoints
    track_width: float = Field(3.0, ge=1.0, le=10.0)  # m
    horizon: float = Field(20.0, ge=3.0, le=100.0)  # m, local line reach
    # 1-sigma (m) of midpoint noise the racing line's smoothing spline may take out (it never
    # moves the line more than 0.25 m off a midpoint): cones seen once or twice sit 0.1-0.3 m
    # off (modelled perception) and a line through them bends at every cone
    local_line_smoothing: float = Field(0.03, ge=0.0, le=1.0)
    # m: the global line's smoother halves wiggles of this wavelength (a fixed linear filter,
    # so the line moves by millimetres when the map does; see fsactors.planning.racing_line)
    global_line_wavelength_m: float = Field(6.0, gt=0.0, le=50.0)
    # m/s at the end of a discovery line (its sensing horizon). Unset: the speed of the tightest
    # corner the rules allow, sqrt(a_lat_max * min_corner_radius) (5.4 m/s): whatever the cones
    # beyond the horizon turn out to be, the car can take it from there. 0: stop at the horizon
    local_end_speed: float | None = Field(None, ge=0.0, le=40.0)
    # FS rules track layout: hairpins of at least 9 m outside diameter on a track at least 3 m
    # wide, so a centre-line radius of at least 4.5 - 1.5 = 3 m
    min_corner_radius: float = Field(3.0, gt=0.0, le=100.0)  # m
    # m: with a window, the profile's limits take the line's curvature averaged over it (the
    # controller drives a kink as a bend spread over about its lookahead) and bounded by the
    # tightest corner above (a line that bends tighter does so at its freshly mapped end).
    # 0: the line's own curvature; 2 m made the discovery laps faster but the short discovery
    # line then leads the car into cones on more layouts (bench/README.md), so it is off
    profile_curvature_window: float = Field(0.0, ge=0.0, le=20.0)
    total_laps: int = Field(10, ge=1, le=100)
    skidpad_entry: float = Field(15.0, ge=1.0, le=50.0)  # m from start to the centre point
    accel_length: float = Field(75.0, ge=10.0, le=200.0)  # m start to finish line
    accel_stop: float = Field(125.0, ge=10.0, le=400.0)  # m from start to the stop point
    layout_file: str | None = None
    # discovery start: while the mapped cones give no line yet (before the car moves only the
    # orange start cones may be in range), a straight path along the start heading this far from
    # the start pose, at most start_speed, ending at rest
    start_straight_m: float = Field(8.0, ge=0.0, le=30.0)  # m
    start_speed: float = Field(3.0, gt=0.0, le=10.0)  # m/s
    rate_hz: float = Field(10.0, gt=0.0, le=100.0)


def speed_limits(p: PlannerParams, car: VehicleParams,
                 envelope: bool | None = None) -> SpeedLimits:
    """The limits the planner's profiles are solved with: its own, on ``car``'s drive envelope
    where ``envelope`` (default: ``p.drive_envelope``). The benchmarks' oracle passes True: the
    fastest lap the car can drive."""
    use = p.drive_envelope if envelope is None else envelope
    return SpeedLimits(p.v_max, p.a_lat_max, p.a_accel, p.a_brake, car.wheelbase, p.steer_max,
                       p.steer_rate_max, drive=DriveLimit.of(car) if use else None,
                       kappa_max=(1.0 / p.min_corner_radius if p.profile_curvature_window > 0
                                  else math.inf),
                       curvature_window=p.profile_curvature_window)


class PlannerNode(Node):
    kind = "planner"
    Params = PlannerParams
    inputs = {
        "state": Input(VehicleState, doc="pose of base_link in the map frame"),
        "boundaries": Input(TrackBoundaries, required=False, doc="ordered cone boundaries"),
        "awareness": Input(MapAwareness, required=False, doc="laps, finish"),
        "far_boundaries": Input(TrackBoundaries, required=False,
                                doc="boundaries of far, range-biased looks (the track's extent)"),
    }
    outputs = {"path": Path}
    autostart = False

    def on_configure(self) -> None:
        p, car = self.params, self.ctx.vehicle
        self.limits = speed_limits(p, car)
        self.line_params = LineParams(spacing=p.spacing, track_width=p.track_width,
                                      loop_wavelength=p.global_line_wavelength_m)
        self.local_line_params = dataclasses.replace(self.line_params,
                                                     smoothing=p.local_line_smoothing)
        self.local_end_speed = (p.local_end_speed if p.local_end_speed is not None
                                else math.sqrt(p.a_lat_max * p.min_corner_radius))
        self.state: VehicleState | None = None
        self.boundaries: TrackBoundaries | None = None
        self.awareness: MapAwareness | None = None
        self.far_boundaries: TrackBoundaries | None = None
        self.far_used = 0  # discovery lines whose end speed the far looks raised
        self.far_rejected = 0  # far-look lines that left the discovery line's end
        self.layout: dict[str, Any] = {}
        self.fixed: Path | None = None
        self.global_path: Path | None = None
        self.stop_xy: np.ndarray | None = None
        self.start: tuple[float, float, float] | None = None  # pose when planning started
        self.rejected = 0
        self.empty = 0
        self.last_ms = 0.0
        self.track = None
        if p.layout_file:
            from fsactors.sim.track_formats import load_track  # noqa: PLC0415 (optional, sim)

            self.track = load_track(p.layout_file)

    def on_params(self, values: dict[str, Any]) -> None:
        self.layout.update(values)
        self.fixed = None
        self.start = None

    def on_input(self, port: str, msg, now: float) -> None:
        if port == "state":
            if not all(np.isfinite([msg.x, msg.y, msg.yaw, msg.v])):
                self.rejected += 1
                return
            self.state = msg
        elif port in ("boundaries", "far_boundaries"):
            if not (np.isfinite(msg.left).all() and np.isfinite(msg.right).all()):
                self.rejected += 1
                return
            if port == "far_boundaries":
                self.far_boundaries = msg
                return
            self.boundaries = msg
            if self.params.path_mode == "acceleration":
                self.fixed = None  # the lane is refitted to the mapped cones
        elif port == "awareness":
            self.awareness = msg

    # --- fixed paths (skidpad, acceleration) --------------------------------------------------

    def _start_pose(self) -> tuple[float, float, float]:
        if "start_pose" in self.layout:
            return tuple(float(v) for v in self.layout["start_pose"])
        if self.track is not None:
            x, y, yaw = self.track.start_pose
            t = np.asarray(self.layout.get("layout_transform", [[1, 0, 0], [0, 1, 0]]), float)
            xy = t[:, :2] @ [x, y] + t[:, 2]
            return float(xy[0]), float(xy[1]), yaw + math.atan2(t[1, 0], t[0, 0])
        if self.start is None:  # the car's pose when planning started
            self.start = self.state.x, self.state.y, self.state.yaw
        return self.start

    def _fixed_path(self) -> MissionPath:
        p = self.params
        if p.path_mode == "skidpad":
            if "skidpad_centers" in self.layout:
                cr, cl = (np.asarray(c, float) for c in self.layout["skidpad_centers"])
                yaw = float(self.layout["entry_yaw"])
                d = np.array([math.cos(yaw), math.sin(yaw)])
                start = 0.5 * (cr + cl) - d * p.skidpad_entry
                entry = float(np.hypot(*(np.array([self.state.x, self.state.y]) - start)))
                return skidpad_path(cr, cl, d, entry_length=max(p.skidpad_entry, entry))
            cr, cl, d = skidpad_from_start(self._start_pose(), p.skidpad_entry)
            return skidpad_path(cr, cl, d, entry_length=p.skidpad_entry)
        x, y, yaw = self._start_pose()
        start, u = np.array([x, y]), np.array([math.cos(yaw), math.sin(yaw)])
        lane = None if self.boundaries is None else fit_lane(self.boundaries.left,
                                                             self.boundaries.right, u)
        if lane is not None:  # the mapped lane: start on its midline, along it
            point, u = lane
            start = point + u * float((start - point) @ u)
        path = acceleration_path(start, u, p.accel_length,
                                 p.accel_stop, exit_length=max(100.0, p.accel_stop - p.accel_length),
                                 spacing=p.spacing)
        zone = getattr(self.track, "stop_zone", None)
        if zone is not None and "layout_transform" not in self.layout:
            return MissionPath(path.xy, path.curvature, stop_s_in_zone(path.xy, zone), path.sections)
        return path

    def _start_straight(self) -> Path | None:
        """The start of a discovery lap before the cones give a line: straight ahead along the
        start heading up to ``start_straight_m`` from the start pose, ending at rest; None once
        the car is past it (no line then is a fault)."""
        p, st = self.params, self.state
        x0, y0, yaw0 = self._start_pose()
        u = np.array([math.cos(yaw0), math.sin(yaw0)])
        along = float(np.dot([st.x - x0, st.y - y0], u))
        left = p.start_straight_m - max(along, 0.0)
        if left < 2 * p.spacing or abs(math.remainder(st.yaw - yaw0, math.tau)) > math.radians(30):
            return None
        xy = np.array([st.x, st.y]) + np.outer(np.arange(0.0, left + 1e-9, p.spacing), u)
        kappa = np.zeros(len(xy))
        limits = dataclasses.replace(self.limits, v_max=min(p.start_speed, p.v_max))
        prof = speed_profile(xy, limits, kappa=kappa, stop_s=float(left))
        return Path(stamp=0.0, xy=xy, speed=prof.speed, curvature=kappa, mode="local",
                    closed=False)

    # --- planning ------------------------------------------------------------------------------

    def _stop_s(self, xy: np.ndarray, stop: bool) -> float | None:
        if not stop:
            self.stop_xy = None
            return None
        st = self.state
        s = arc_length(xy)
        s_car, _, _ = project(xy, s, np.array([st.x, st.y]), 0, len(xy), False)
        if self.stop_xy is None:
            p = self.params
            brake = min(st.v**2 / (2 * p.stop_decel), max(p.stop_within_m, st.v**2 / (2 * p.a_brake)))
            s_stop = s_car + brake + 0.5
            k = int(np.searchsorted(s, min(s_stop, s[-1])))
            self.stop_xy = xy[min(k, len(xy) - 1)].copy()
        return float(s[int(np.argmin(np.hypot(*(xy - self.stop_xy).T)))])

    def _plan(self) -> Path | None:
        p, st = self.params, self.state
        aw = self.awareness or MapAwareness(stamp=0.0)
        closed_loop = bool(self.boundaries is not None and self.boundaries.loop_closed)
        phase = driving_phase(p.path_mode, aw.laps_completed, aw.finish_reached, closed_loop,
                              p.total_laps)
        if phase.mode == "inspection":
            return None
        if phase.mode == "fixed":
            if self.fixed is None:
                f = self._fixed_path()
                prof = speed_profile(f.xy, self.limits, kappa=f.curvature, stop_s=f.stop_s)
                self.fixed = Path(stamp=0.0, xy=f.xy, speed=prof.speed, curvature=f.curvature,
                                  mode="global", closed=False)
            return self.fixed
        if self.boundaries is None:
            return self._start_straight()
        b = self.boundaries
        if phase.mode == "global":
            if self.global_path is None:
                line = racing_line(b.left, b.right, closed=True, params=self.line_params)
                if len(line.xy) < 3:
                    return None
                prof = speed_profile(line.xy, self.limits, closed=line.closed,
                                     kappa=line.curvature)
                self.global_path = Path(stamp=0.0, xy=line.xy, speed=prof.speed,
                                        curvature=line.curvature, mode="global",
                                        closed=line.closed)
            g = self.global_path
            if not phase.stop:
                return g
            xy, kappa = _unroll(g.xy, g.curvature, st)
            return Path(stamp=0.0, xy=xy, curvature=kappa, mode="global", closed=False,
                        speed=speed_profile(xy, self.limits, kappa=kappa,
                                            stop_s=self._stop_s(xy, True)).speed)
        line = local_racing_line(b.left, b.right, (st.x, st.y, st.yaw), p.horizon,
                                 params=self.local_line_params, wrap=b.loop_closed)
        if len(line.xy) < 2:
            return self._start_straight()
        stop_s = self._stop_s(line.xy, phase.stop)
        if stop_s is not None:
            speed = speed_profile(line.xy, self.limits, kappa=line.curvature, stop_s=stop_s).speed
            preview = np.zeros(0)
        else:  # the end is the sensing horizon: the bound ramps down to it, the preview not
            speed = speed_profile(line.xy, self.limits, kappa=line.curvature,
                                  v_end=self._horizon_speed(line)).speed
            preview = speed_profile(line.xy, self.limits, kappa=line.curvature).speed
        return Path(stamp=0.0, xy=line.xy, speed=speed, curvature=line.curvature,
                    preview_speed=preview, mode="local", closed=False)

    def _horizon_speed(self, line) -> float:
        """The speed (m/s) a discovery line may end at: ``local_end_speed`` at the sensing
        horizon; where the far looks (input ``far_boundaries``) show the track going on past
        the line's end, the speed their own line's profile allows there, ending at
        ``local_end_speed`` in turn. Far looks are ranged short, so their line bends no less
        than the track. They are ignored when stale or when their line strays from the
        discovery line's end by more than half the track width."""
        p, st, la, v_end = self.params, self.state, self.far_boundaries, self.local_end_speed
        if la is None or self.boundaries.loop_closed or la.stamp < self.boundaries.stamp - 0.5:
            return v_end
        far = local_racing_line(la.left, la.right, (st.x, st.y, st.yaw), p.horizon,
                                params=self.local_line_params)
        s_end = float(line.s[-1])
        if len(far.xy) < 2 or far.s[-1] <= s_end + p.spacing:
            return v_end
        at = [np.interp(s_end, far.s, far.xy[:, k]) for k in (0, 1)]  # where the line ends
        if np.hypot(*(at - line.xy[-1])) > 0.5 * p.track_width:
            self.far_rejected += 1
            return v_end
        self.far_used += 1
        far_speed = speed_profile(far.xy, self.limits, kappa=far.curvature, v_end=v_end).speed
        return max(v_end, float(np.interp(s_end, far.s, far_speed)))

    def on_timer(self, now: float) -> None:
        if not self.active or self.state is None:
            return
        t0 = time.perf_counter()
        path = self._plan()
        self.last_ms = 1e3 * (time.perf_counter() - t0)
        if path is None:
            self.empty += 1
            return
        trace = merge_traces(self.state, self.boundaries, self.awareness)
        self.emit("path", Path(stamp=now, trace=trace, xy=path.xy, speed=path.speed,
                               curvature=path.curvature, preview_speed=path.preview_speed,
                               mode=path.mode, closed=path.closed))

    def health(self) -> dict[str, Any]:
        return {"rejected_inputs": self.rejected, "no_path": self.empty,
                "plan_ms": round(self.last_ms, 3),
                "global_ready": self.global_path is not None,
                "far_used": self.far_used,
                "far_rejected": self.far_rejected}


def _unroll(xy: np.ndarray, kappa: np.ndarray, st: VehicleState, behind: int = 4,
            short: int = 20):
    """A closed loop as an open path from ``behind`` waypoints before the one nearest the car
    around to ``short`` waypoints before that start: the path's two ends never meet at the car
    (a controller projecting the car on a path whose end lies where it starts would flip
    between the two)."""
    k = int(np.argmin(np.hypot(*(xy - [st.x, st.y]).T)))
    n = len(xy)
    order = np.roll(np.arange(n), behind - k)[: max(n - short, 2)]
    return xy[order], kappa[order]


