"""Competition logic for simulated runs (after PacSim's referee): lap times from gate crossings,
cones hit, off-course events, DNF, standstill and the stop zone.

The car is judged by its footprint from the vehicle parameters: the body rectangle (``length`` x
``width``, centred on the wheelbase midpoint; that centre's path crosses the timing lines) and
the four wheels (rear axle at base_link, front axle ``wheelbase`` ahead, ``track`` apart); poses
are base_link in the map frame (m, rad).

* Laps: a crossing of a timekeeping gate counts only in the driving direction (``gate_forward``);
  its time is interpolated between updates. Circuits: the first crossing of ``gates[0]`` starts
  lap 1, each later one ends a lap (trackdrive 10 laps, autocross 1). Acceleration: the start
  gate starts the clock, the finish gate ends the run. Skidpad: five crossings of the central
  timing line make four laps: right, right (timed), left, left (timed); the circle is judged from
  the side of the line the car drove on, and a wrong circle is a DNF.
* Cones: a cone within ``CONE_RADIUS_M`` of the body rectangle is hit, once per cone
  (a DOO: its seconds and the points are :mod:`fsactors.sim.scoring`'s).
* Off-course (FS rules: all four wheels outside the track boundary): every wheel beyond the lane
  edge at its nearest driving-line point (the nearest cones either side of the line), or past
  the end of an open line; each excursion is one penalty. Staying off for ``DNF_OFF_S`` or the
  body centre going ``DNF_AWAY_M`` from the line is a DNF, as is the timeout.
* Each penalty is kept with where and when (:attr:`Referee.penalties`: kind ``cone`` at the
  cone's position, ``off_course`` where the body centre was as the last wheel left).
* Finished: every lap done, then stopped (v < ``STOP_SPEED``) inside the stop zone if the track
  has one (else after the finish).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from fsactors.messages import RefereeStatus
from fsactors.sim import tracks as T
from fsactors.sim.scoring import run_time_s, time_penalties_s
from fsactors.sim.tracks import Track
from fsactors.vehicle import VehicleParams

CONE_RADIUS_M = 0.11
STOP_SPEED = 0.05  # m/s
DNF_OFF_S = 5.0
DNF_AWAY_M = 15.0
GATE_MARGIN_M = 1.0  # gates are extended by this much beyond each post for crossing detection
HALF_WIDTH_WINDOW_M = 3.0  # cones within ± this along the line set the local half-width
LAPS = {"skidpad": 4, "acceleration": 1, "autocross": 1, "trackdrive": 10}
TIMEOUT_S = {"skidpad": 120.0, "acceleration": 60.0, "autocross": 300.0, "trackdrive": 900.0}
SKIDPAD_CIRCLES = ("right", "right", "left", "left")


class Referee:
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
        # wheel contact points in base_link (m), in the order they are checked
        self._wheels = ((veh.wheelbase, 0.5 * veh.track), (veh.wheelbase, -0.5 * veh.track),
                        (0.0, 0.5 * veh.track), (0.0, -0.5 * veh.track))
        self.laps_required = laps if laps is not None else LAPS[self.mission]
        self.timeout_s = timeout_s if timeout_s is not None else TIMEOUT_S[self.mission]
        self._gates = [_extend(g) for g in track.gates]
        self._line = T.resample(track.centerline, 0.25, track.closed)
        self._line_tree = cKDTree(self._line)
        self._tan = T.tangents(self._line, track.closed)
        self._hl, self._hr = _half_widths(self._line, self._tan, track.cones_xy)
        self._cones = track.cones_xy
        self._hit = np.zeros(len(self._cones), bool)
        self._hit_xy: tuple[tuple[float, float], ...] = ()  # of the hit cones, in index order
        self.penalties: list[tuple[str, float, float, float]] = []  # (kind, t, x, y)
        self._penalties: tuple[tuple[str, float, float, float], ...] = ()
        # fast-path tables (see the per-step section): 2-vector scratch for BLAS dots, the gates
        # this mission checks, the skidpad timing axis, the line points with their tangent and
        # half-widths, a cone grid and a lazily filled line-candidate grid
        self._dot_u, self._dot_w = np.zeros(2), np.zeros(2)
        self._gate_segs = [
            (gi, float(p1[0]), float(p1[1]), float((p2 - p1)[0]), float((p2 - p1)[1]),
             float(fwd[0]), float(fwd[1]))
            for gi, (p1, p2, fwd) in enumerate(self._gates)
            if self.mission == "acceleration" or gi == 0
        ]
        g1, g2 = track.gates[0]
        mid, axis = (g1 + g2) / 2, (g1 - g2) / np.linalg.norm(g1 - g2)
        self._skid_axis = (float(mid[0]), float(mid[1]), float(axis[0]), float(axis[1]))
        self._line_pt = [
            (float(p[0]), float(p[1]), float(tn[0]), float(tn[1]), float(hl), float(hr))
            for p, tn, hl, hr in zip(self._line, self._tan, self._hl, self._hr)
        ]
        self._line_cell = 0.5  # m
        self._line_cells: dict[tuple[int, int], list[tuple[int, float, float]]] = {}
        self._cone_cell = 1.05 * (math.hypot(*self._half_body) + CONE_RADIUS_M)
        self._cone_grid: dict[tuple[int, int], list[tuple[int, float, float]]] | None = None
        if len(self._cones):
            self._cone_grid = {}
            for i, (qx, qy) in enumerate(self._cones.tolist()):
                key = (math.floor(qx / self._cone_cell), math.floor(qy / self._cone_cell))
                self._cone_grid.setdefault(key, []).append((i, qx, qy))
        self._cone_key: tuple[int, int] | None = None
        self._cone_cand: list[tuple[int, float, float]] = []
        # run state
        self.t0: float | None = None
        self.t = 0.0
        self._prev: tuple[float, float] | None = None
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
    #
    # The per-update path is plain Python on floats (numpy on 2-vectors costs microseconds per
    # call, and this runs at the physics rate). It reproduces the numpy formulation bit for bit
    # (tests/test_referee_fastpath.py runs both side by side): elementwise numpy arithmetic is
    # IEEE arithmetic on the same operands, so it is written out as is; a 2-vector dot product
    # goes through BLAS (which may fuse a multiply-add), so every dot whose value is kept or sits
    # near a decision threshold is still taken with numpy (:meth:`_dot`); the KD-tree queries are
    # replaced by exact grid prefilters that fall back to the tree on (near) ties.

    def _dot(self, a0: float, a1: float, b0: float, b1: float) -> float:
        """``float(np.array([a0, a1]) @ np.array([b0, b1]))``, the same BLAS call as before."""
        u, w = self._dot_u, self._dot_w
        u[0], u[1], w[0], w[1] = a0, a1, b0, b1
        return float(u.dot(w))

    def update(self, t: float, x: float, y: float, yaw: float, v: float) -> None:
        """Judge the car at run-clock time ``t`` (s): base_link ``x, y`` (m), ``yaw`` (rad), speed
        ``v`` (m/s). NaN or a time going backwards raises ValueError."""
        isfinite = math.isfinite
        if not (isfinite(t) and isfinite(x) and isfinite(y) and isfinite(yaw) and isfinite(v)):
            raise ValueError(f"referee: non-finite input {(t, x, y, yaw, v)}")
        if self.t0 is not None and t < self.t:
            raise ValueError(f"referee: time went backwards ({t} < {self.t})")
        cs, sn = math.cos(yaw), math.sin(yaw)
        c = (x + 0.5 * self.wheelbase * cs, y + 0.5 * self.wheelbase * sn)
        if self.t0 is None:
            self.t0, self._prev, self.t = t, c, t
        prev, t_prev = self._prev, self.t
        self.t = t
        self._prev = c
        if self.dnf_reason or self._finish_time is not None:
            return
        dx, dy = c[0] - prev[0], c[1] - prev[1]
        if dx != 0.0 or dy != 0.0:  # np.linalg.norm(c - prev): sqrt of the BLAS dot
            u = self._dot_u
            u[0], u[1] = dx, dy
            self.distance_m += math.sqrt(float(u.dot(u)))
        else:
            self.distance_m += 0.0
        self._gate_crossings(prev, c, t_prev, t)
        self._cones_hit(c, cs, sn, t)
        self._off_course(x, y, cs, sn, c, t)
        self.stopped = v < STOP_SPEED
        if self.stopped and self._all_laps_done():
            zone = self.track.stop_zone
            self.stopped_in_zone = zone is None or T.point_in_polygon(c, zone)
            if self.stopped_in_zone:
                self._finish_time = t
        if not self.finished and not self.dnf_reason and t - self.t0 > self.timeout_s:
            self.dnf_reason = f"timeout after {self.timeout_s:.0f} s"

    def _gate_crossings(self, a: tuple[float, float], b: tuple[float, float], ta: float,
                        tb: float) -> None:
        ax, ay = a
        bx, by = b
        # np.allclose(a, b): |a - b| <= atol + rtol |b| per component
        if abs(ax - bx) <= 1e-08 + 1e-05 * abs(bx) and abs(ay - by) <= 1e-08 + 1e-05 * abs(by):
            return
        if self.mission == "skidpad" and self._crossings:
            mx, my, ux, uy = self._skid_axis
            self._side_sum += self._dot(bx - mx, by - my, ux, uy)
            self._side_n += 1
        rx, ry = bx - ax, by - ay
        for gi, p1x, p1y, sx, sy, fx, fy in self._gate_segs:
            # T.segments_intersect(a, b, p1, p2), written out on floats
            den = rx * sy - ry * sx
            if abs(den) < 1e-12:
                continue
            wx, wy = p1x - ax, p1y - ay
            u = (wx * sy - wy * sx) / den
            if not 0.0 <= u <= 1.0:
                continue
            tt = (wx * ry - wy * rx) / den
            if not 0.0 <= tt <= 1.0 or self._dot(rx, ry, fx, fy) <= 0:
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

    def _cones_hit(self, c: tuple[float, float], cs: float, sn: float, t: float) -> None:
        """Cones within CONE_RADIUS_M of the body rectangle. Candidates come from a grid whose
        cells are wider than the reach of the body (half-diagonal + cone radius), so the 3x3
        cells around the body centre hold every cone the exact test below can accept."""
        if self._cone_grid is None:
            return
        cx, cy = c
        key = (math.floor(cx / self._cone_cell), math.floor(cy / self._cone_cell))
        if key != self._cone_key:
            g = self._cone_grid
            ix, iy = key
            self._cone_key = key
            self._cone_cand = [e for kx in (ix - 1, ix, ix + 1) for ky in (iy - 1, iy, iy + 1)
                               for e in g.get((kx, ky), ())]
        if not self._cone_cand:
            return
        a, b = self._half_body
        r2 = CONE_RADIUS_M**2
        hit = self._hit
        new = None
        for i, qx, qy in self._cone_cand:
            rx, ry = qx - cx, qy - cy
            dx = abs(rx * cs + ry * sn) - a
            dy = abs(-rx * sn + ry * cs) - b
            dx = dx if dx > 0.0 else 0.0
            dy = dy if dy > 0.0 else 0.0
            if dx * dx + dy * dy <= r2 and not hit[i]:
                hit[i] = True
                new = (new or []) + [(i, qx, qy)]
        if new:
            self._hit_xy = tuple(map(tuple, self._cones[hit].tolist()))
            self._penalize([("cone", t, qx, qy) for _, qx, qy in sorted(new)])

    def _penalize(self, entries: list[tuple[str, float, float, float]]) -> None:
        self.penalties.extend(entries)
        self._penalties = tuple(self.penalties)

    def _line_candidates(self, key: tuple[int, int]) -> list[tuple[int, float, float]]:
        """Driving-line points that can be nearest to a point of grid cell ``key``: those whose
        distance to the cell is at most the smallest farthest-distance of any point to it."""
        g, eps = self._line_cell, 1e-6
        x0, y0 = key[0] * g - eps, key[1] * g - eps
        x1, y1 = x0 + g + 2 * eps, y0 + g + 2 * eps
        px, py = self._line[:, 0], self._line[:, 1]
        far = np.hypot(np.maximum(np.abs(px - x0), np.abs(px - x1)),
                       np.maximum(np.abs(py - y0), np.abs(py - y1)))
        near = np.hypot(np.maximum(np.maximum(x0 - px, px - x1), 0.0),
                        np.maximum(np.maximum(y0 - py, py - y1), 0.0))
        bound = float(far.min()) * (1 + 1e-9) + 1e-9
        idx = np.flatnonzero(near <= bound)
        cand = [(int(i), float(px[i]), float(py[i])) for i in idx]
        if len(self._line_cells) > 100_000:
            self._line_cells.clear()
        self._line_cells[key] = cand
        return cand

    def _nearest_line(self, cx: float, cy: float) -> tuple[float, int]:
        """``self._line_tree.query((cx, cy))``: distance to and index of the nearest line point.
        Exact (near-)ties and the DNF distance are left to the tree, so the answer is its."""
        g = self._line_cell
        key = (math.floor(cx / g), math.floor(cy / g))
        cand = self._line_cells.get(key)
        if cand is None:
            cand = self._line_candidates(key)
        best = second = math.inf
        bi = -1
        for i, px, py in cand:
            dx, dy = cx - px, cy - py
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, second, bi = d2, best, i
            elif d2 < second:
                second = d2
        d = math.sqrt(best)
        if second <= best * (1 + 1e-9) + 1e-300 or abs(d - DNF_AWAY_M) < 1e-6:
            d, i = self._line_tree.query((cx, cy))
            return float(d), int(i)
        return d, bi

    def _wheel_outside(self, wx: float, wy: float) -> bool:
        """Whether a wheel at (wx, wy) is beyond the lane edge at its nearest line point, or past
        the end of an open line."""
        _, i = self._nearest_line(wx, wy)
        lx, ly, t0, t1, hl, hr = self._line_pt[i]
        rx, ry = wx - lx, wy - ly
        # lat = rel @ rot90(tan[i]); the BLAS dot only where rounding could flip a decision
        lat = rx * -t1 + ry * t0
        eps = 1e-9 * (1.0 + abs(rx) + abs(ry))
        if abs(lat) <= eps or abs(abs(lat) - hl) <= eps or abs(abs(lat) - hr) <= eps:
            lat = self._dot(rx, ry, -t1, t0)
        if not self.track.closed and i == len(self._line) - 1:
            along = rx * t0 + ry * t1
            if abs(along) <= eps:
                along = self._dot(rx, ry, t0, t1)
            if along > 0.0:
                return True
        return abs(lat) > (hl if lat > 0 else hr)

    def _off_course(self, x: float, y: float, cs: float, sn: float, c: tuple[float, float],
                    t: float) -> None:
        """``cs``, ``sn``: cosine and sine of the heading."""
        off = True
        for ox, oy in self._wheels:  # off only if every wheel is: stop at the first inside
            if not self._wheel_outside(x + ox * cs - oy * sn, y + ox * sn + oy * cs):
                off = False
                break
        if off and not self._off:
            self.off_course += 1
            self._off_since = t
            self._penalize([("off_course", t, c[0], c[1])])
        self._off = off
        if off and (t - self._off_since >= DNF_OFF_S or self._nearest_line(*c)[0] > DNF_AWAY_M):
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
        """Time penalties (s) by the rules of :mod:`fsactors.sim.scoring` (an excursion that is
        a DQ in this mission adds none)."""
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
            hit_xy=self._hit_xy,
            penalties=self._penalties,
        )

    def summary(self) -> dict:
        """Results as plain data: laps [{index, time_s, timed, end_s[, circle]}] (end_s: run
        time the lap ended), cones_hit, cones_hit_idx, off_course, penalties [{kind, t, x, y}],
        penalties_s, timed_s (the run time: skidpad the mean of its timed laps, else their sum),
        score_time_s (timed_s + penalties), dnf, dnf_reason, finished, stopped, stopped_in_zone,
        distance_m."""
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
