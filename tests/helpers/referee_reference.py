"""The referee in its numpy formulation (numpy per update, KD-tree queries): the reference that
tests/test_referee_fastpath.py compares fsactors.sim.referee.Referee against, bit for bit. It
follows the referee's rules (a change of rules changes both), never its optimisations: do not
"optimise" it."""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from fsactors.messages import RefereeStatus
from fsactors.sim import tracks as T
from fsactors.sim.tracks import Track
from fsactors.sim.referee import (CONE_RADIUS_M, DNF_AWAY_M, DNF_OFF_S, GATE_MARGIN_M,
                                   HALF_WIDTH_WINDOW_M, LAPS, SKIDPAD_CIRCLES, STOP_SPEED,
                                   TIMEOUT_S)
from fsactors.sim.scoring import run_time_s, time_penalties_s
from fsactors.vehicle import VehicleParams


class ReferenceReferee:
    """Judge one run of ``mission`` on ``track``; call :meth:`update` every simulation step."""

    def __init__(
        self,
        track: Track,
        mission: str | None = None,
        *,
        vehicle: VehicleParams | None = None,
        laps: int | None = None,
        timeout_s: float | None = None,
    ):
        self.track = track
        self.mission = mission or track.kind
        if self.mission not in LAPS:
            raise ValueError(f"unknown mission {self.mission!r}; expected one of {sorted(LAPS)}")
        if not track.gates or (self.mission == "acceleration" and len(track.gates) < 2):
            raise ValueError(f"track {track.name!r} lacks the timekeeping gates {self.mission} needs")
        veh = vehicle or VehicleParams()
        self.wheelbase = veh.wheelbase
        self._half_body = (0.5 * veh.length, 0.5 * veh.width)
        self._wheel_offsets = np.array([[veh.wheelbase, 0.5 * veh.track], [veh.wheelbase, -0.5 * veh.track],
                                        [0.0, 0.5 * veh.track], [0.0, -0.5 * veh.track]])
        self.laps_required = laps if laps is not None else LAPS[self.mission]
        self.timeout_s = timeout_s if timeout_s is not None else TIMEOUT_S[self.mission]
        self._gates = [_extend(g) for g in track.gates]
        self._line = T.resample(track.centerline, 0.25, track.closed)
        self._line_tree = cKDTree(self._line)
        self._tan = T.tangents(self._line, track.closed)
        self._hl, self._hr = _half_widths(self._line, self._tan, track.cones_xy)
        self._cones = track.cones_xy
        self._cone_tree = cKDTree(self._cones) if len(self._cones) else None
        self._hit = np.zeros(len(self._cones), bool)
        self.penalties: list[tuple[str, float, float, float]] = []
        # run state
        self.t0: float | None = None
        self.t = 0.0
        self._prev: np.ndarray | None = None
        self._crossings: list[float] = []
        self._lap_sides: list[float] = []  # skidpad: mean lateral offset from the timing line
        self._side_sum, self._side_n = 0.0, 0
        self.laps: list[dict] = []
        self.off_course = 0
        self._off = False
        self._off_since = 0.0
        self.dnf_reason = ""
        self.stopped = False
        self.stopped_in_zone = False
        self.distance_m = 0.0
        self._finish_time: float | None = None

    # --- per step ---------------------------------------------------------------------------

    def update(self, t: float, x: float, y: float, yaw: float, v: float) -> None:
        """Judge the car at run-clock time ``t`` (s): base_link ``x, y`` (m), ``yaw`` (rad), speed
        ``v`` (m/s). NaN or a time going backwards raises ValueError."""
        vals = (t, x, y, yaw, v)
        if not all(math.isfinite(a) for a in vals):
            raise ValueError(f"referee: non-finite input {vals}")
        if self.t0 is not None and t < self.t:
            raise ValueError(f"referee: time went backwards ({t} < {self.t})")
        c = np.array([x + 0.5 * self.wheelbase * math.cos(yaw), y + 0.5 * self.wheelbase * math.sin(yaw)])
        if self.t0 is None:
            self.t0, self._prev, self.t = t, c, t
        prev, t_prev = self._prev, self.t
        self.t = t
        self._prev = c
        if self.dnf_reason or self.finished:
            return
        self.distance_m += float(np.linalg.norm(c - prev))
        self._gate_crossings(prev, c, t_prev, t)
        self._cones_hit(c, yaw, t)
        self._off_course(x, y, yaw, c, t)
        self.stopped = v < STOP_SPEED
        if self.stopped and self._all_laps_done():
            zone = self.track.stop_zone
            self.stopped_in_zone = zone is None or T.point_in_polygon(c, zone)
            if self.stopped_in_zone:
                self._finish_time = t
        if not self.finished and not self.dnf_reason and t - self.t0 > self.timeout_s:
            self.dnf_reason = f"timeout after {self.timeout_s:.0f} s"

    def _gate_crossings(self, a: np.ndarray, b: np.ndarray, ta: float, tb: float) -> None:
        if np.allclose(a, b):
            return
        if self.mission == "skidpad" and self._crossings:
            g1, g2 = self.track.gates[0]
            self._side_sum += float((b - (g1 + g2) / 2) @ ((g1 - g2) / np.linalg.norm(g1 - g2)))
            self._side_n += 1
        for gi, (p1, p2, fwd) in enumerate(self._gates):
            if self.mission != "acceleration" and gi > 0:
                continue
            u = T.segments_intersect(a, b, p1, p2)
            if u is None or float((b - a) @ fwd) <= 0:
                continue
            tc = ta + u * (tb - ta)
            if self.mission == "acceleration":
                if gi == 0 and not self._crossings:
                    self._crossings.append(tc)
                elif gi == 1 and len(self._crossings) == 1:
                    self._crossings.append(tc)
                    self.laps.append({"index": 0, "time_s": tc - self._crossings[0], "timed": True,
                                      "end_s": tc})
                continue
            self._crossings.append(tc)
            if len(self._crossings) > 1 and len(self.laps) < self.laps_required:
                self._close_lap(tc)

    def _close_lap(self, tc: float) -> None:
        i = len(self.laps)
        lap = {"index": i, "time_s": tc - self._crossings[-2], "timed": True, "end_s": tc}
        if self.mission == "skidpad":
            side = self._side_sum / max(self._side_n, 1)
            circle = "left" if side > 0 else "right"
            lap["circle"] = circle
            lap["timed"] = i in (1, 3)
            expected = SKIDPAD_CIRCLES[i] if i < len(SKIDPAD_CIRCLES) else ""
            if circle != expected:
                self.dnf_reason = f"skidpad lap {i + 1} on the {circle} circle, expected {expected}"
            self._side_sum, self._side_n = 0.0, 0
        self.laps.append(lap)

    def _cones_hit(self, c: np.ndarray, yaw: float, t: float) -> None:
        if self._cone_tree is None:
            return
        a, b = self._half_body
        near = self._cone_tree.query_ball_point(c, math.hypot(a, b) + CONE_RADIUS_M)
        if not near:
            return
        idx = np.asarray(near)
        rel = self._cones[idx] - c
        cs, sn = math.cos(yaw), math.sin(yaw)
        lx = np.abs(rel[:, 0] * cs + rel[:, 1] * sn)
        ly = np.abs(-rel[:, 0] * sn + rel[:, 1] * cs)
        dx, dy = np.maximum(lx - a, 0.0), np.maximum(ly - b, 0.0)
        touched = idx[dx * dx + dy * dy <= CONE_RADIUS_M**2]
        new = np.sort(touched[~self._hit[touched]])
        self._hit[new] = True
        self.penalties += [("cone", t, float(self._cones[i, 0]), float(self._cones[i, 1])) for i in new]

    def _off_course(self, x: float, y: float, yaw: float, c: np.ndarray, t: float) -> None:
        cs, sn = math.cos(yaw), math.sin(yaw)
        ox, oy = self._wheel_offsets[:, 0], self._wheel_offsets[:, 1]
        wheels = np.c_[x + ox * cs - oy * sn, y + ox * sn + oy * cs]
        _, idx = self._line_tree.query(wheels)
        outside = []
        for w, i in zip(wheels, idx):
            rel = w - self._line[i]
            lat = float(rel @ T.rot90(self._tan[i]))
            along = float(rel @ self._tan[i])
            beyond_end = not self.track.closed and i == len(self._line) - 1 and along > 0.0
            outside.append(beyond_end or abs(lat) > (self._hl[i] if lat > 0 else self._hr[i]))
        off = all(outside)
        if off and not self._off:
            self.off_course += 1
            self._off_since = t
            self.penalties.append(("off_course", t, float(c[0]), float(c[1])))
        self._off = off
        if off and (t - self._off_since >= DNF_OFF_S or self._line_tree.query(c)[0] > DNF_AWAY_M):
            self.dnf_reason = "left the track"

    # --- results ----------------------------------------------------------------------------

    def _all_laps_done(self) -> bool:
        return len(self.laps) >= self.laps_required

    @property
    def finished(self) -> bool:
        return self._finish_time is not None and not self.dnf_reason

    @property
    def cones_hit(self) -> int:
        return int(self._hit.sum())

    @property
    def penalties_s(self) -> float:
        return time_penalties_s(self.mission, self.cones_hit, self.off_course)

    def status(self) -> RefereeStatus:
        """The referee's view at the last update."""
        return RefereeStatus(
            stamp=self.t,
            laps=tuple((float(lap["time_s"]), bool(lap["timed"])) for lap in self.laps),
            lap_ends=tuple(float(lap["end_s"]) for lap in self.laps),
            cones_hit=self.cones_hit,
            off_course=self.off_course,
            dnf=bool(self.dnf_reason),
            dnf_reason=self.dnf_reason,
            finished=self.finished,
            stopped=self.stopped,
            distance_m=self.distance_m,
            hit_xy=tuple(map(tuple, self._cones[self._hit].tolist())),
            penalties=tuple(self.penalties),
        )

    def summary(self) -> dict:
        """Results as plain data: laps [{index, time_s, timed[, circle]}], cones_hit,
        cones_hit_idx, off_course, penalties_s, timed_s (the run time), score_time_s
        (timed_s + penalties), dnf, dnf_reason, finished, stopped, stopped_in_zone, distance_m."""
        timed = run_time_s(self.mission, [(lap["time_s"], lap["timed"]) for lap in self.laps])
        return {
            "mission": self.mission,
            "laps": [dict(lap) for lap in self.laps],
            "cones_hit": self.cones_hit,
            "cones_hit_idx": np.flatnonzero(self._hit).tolist(),
            "off_course": self.off_course,
            "penalties": [{"kind": k, "t": tt, "x": px, "y": py} for k, tt, px, py in self.penalties],
            "penalties_s": self.penalties_s,
            "timed_s": timed,
            "score_time_s": timed + self.penalties_s,
            "dnf": bool(self.dnf_reason),
            "dnf_reason": self.dnf_reason,
            "finished": self.finished,
            "stopped": self.stopped,
            "stopped_in_zone": self.stopped_in_zone,
            "distance_m": self.distance_m,
        }


def _extend(gate) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p1, p2 = np.asarray(gate[0], float), np.asarray(gate[1], float)
    u = (p2 - p1) / np.linalg.norm(p2 - p1)
    return p1 - GATE_MARGIN_M * u, p2 + GATE_MARGIN_M * u, T.gate_forward(gate)


def _half_widths(line: np.ndarray, tan: np.ndarray, cones: np.ndarray):
    """Per driving-line point, the lateral distance (m) to the nearest cone on the left and on the
    right within ± HALF_WIDTH_WINDOW_M along the line (gaps filled from neighbours)."""
    n = len(line)
    hl, hr = np.full(n, np.nan), np.full(n, np.nan)
    if len(cones):
        tree = cKDTree(cones)
        for i, near in enumerate(tree.query_ball_point(line, 8.0)):
            if not near:
                continue
            rel = cones[near] - line[i]
            along = rel @ tan[i]
            lat = rel @ T.rot90(tan[i])
            ok = np.abs(along) <= HALF_WIDTH_WINDOW_M
            if (ok & (lat > 0)).any():
                hl[i] = lat[ok & (lat > 0)].min()
            if (ok & (lat < 0)).any():
                hr[i] = -lat[ok & (lat < 0)].max()
    out = []
    for h in (hl, hr):
        good = np.isfinite(h)
        if not good.any():
            h = np.full(n, 1.5)
        else:
            idx = np.arange(n)
            h = np.interp(idx, idx[good], h[good])
        out.append(np.clip(h, 1.0, 6.0))
    return out
