"""Map awareness (the paper's "Map Awareness"): where the car is in its mission.

Laps are counted by crossing the start/finish gate (the line between the big orange cones) in
the driving direction; the car starts behind the line, so the first crossing starts lap 1, the
first lap is the recon (discovery) lap and the later ones are timed. Without orange cones (many
real layouts have none; a real car may miss them) laps close on the car's own track: once it has
driven ``lap_line_m`` from the start with no orange gate crossed, a start line is laid across the
mapped lane where the car is (past the rules' staging distance, so on or after the timekeeping
line), and a lap is counted at each forward crossing of it after the car has driven round the
loop (``min_lap_m``, or half the mapped loop once the mapper closed it). Acceleration has a start
and a finish gate (finish assumed 75 m down the lane until its cones are mapped). Skidpad
counts crossings of the central section (the segment between the two circle centres, near its
midpoint, in the entry direction): 1–2 → right circle, 3–4 → left circle, 5 → exit; laps 2 and 4
are timed. Out of track: the car is on the wrong side of the left (blue) or right (yellow)
boundary polyline by more than a margin, or on a skidpad circle phase outside that circle's
ring. Map frame, metres, yaw CCW from +x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fsactors.messages import ConeColor

LAPS = {"trackdrive": 10, "autocross": 1, "acceleration": 1, "skidpad": 4}
ACCEL_LENGTH_M = 75.0
SKIDPAD_RING = (7.625, 10.625)  # inner and outer radius of a skidpad circle, m


@dataclass(frozen=True)
class Gate:
    """A timing line between p1 and p2 (map frame) crossed along ``forward`` (unit vector)."""

    p1: np.ndarray
    p2: np.ndarray
    forward: np.ndarray

    def crossed(self, a: np.ndarray, b: np.ndarray, margin: float = 1.0) -> bool:
        """Whether the move a → b crosses the line (extended by ``margin`` m each end) in the
        forward direction."""
        if (b - a) @ self.forward <= 0:
            return False
        d = self.p2 - self.p1
        n = float(np.hypot(*d))
        e = d / n
        p1, p2 = self.p1 - margin * e, self.p2 + margin * e
        return _segments_intersect(a, b, p1, p2)

    def distance_ahead(self, p: np.ndarray) -> float:
        """Distance (m) from p to the line along ``forward`` (negative once past it)."""
        return float((0.5 * (self.p1 + self.p2) - p) @ self.forward)


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _segments_intersect(a, b, c, d) -> bool:
    """Whether the move a → b meets segment c–d; half-open in the move (a point exactly on the
    line counts for the move that ends there, not for the next one)."""
    r, s = b - a, d - c
    den = _cross(r, s)
    if abs(den) < 1e-12:
        return False
    t, u = _cross(c - a, s) / den, _cross(c - a, r) / den
    return 0.0 < t <= 1.0 and 0.0 <= u <= 1.0


def gates_from_cones(xy: np.ndarray, color: np.ndarray, start_pose: tuple[float, float, float],
                     split_m: float = 10.0) -> list[Gate]:
    """Gates from the big orange cones: grouped by distance along the start heading (groups more
    than ``split_m`` apart are different lines), each group split into left and right of the
    line from the start to the group (so a heading error does not move a far line's cones to one
    side); a gate joins the left and right group centroids and is crossed along its normal.
    Ordered along the heading."""
    x0, y0, yaw = start_pose
    f = np.array([math.cos(yaw), math.sin(yaw)])
    big = np.asarray(xy, float)[np.asarray(color) == ConeColor.LARGE_ORANGE]
    if len(big) < 2:
        return []
    rel = big - (x0, y0)
    along = rel @ f
    order = np.argsort(along)
    groups, cur = [], [order[0]]
    for i, j in zip(order, order[1:]):
        if along[j] - along[i] > split_m:
            groups.append(cur)
            cur = []
        cur.append(j)
    groups.append(cur)
    gates = []
    for g in groups:
        g = np.asarray(g)
        centre = rel[g].mean(axis=0)
        axis = centre / np.hypot(*centre) if np.hypot(*centre) > split_m else f
        lat = rel[g, 0] * -axis[1] + rel[g, 1] * axis[0]
        left, right = g[lat > 0], g[lat <= 0]
        if len(left) and len(right):
            p1, p2 = big[left].mean(axis=0), big[right].mean(axis=0)
            d = p2 - p1
            normal = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
            gates.append(Gate(p1, p2, normal if normal @ f >= 0 else -normal))
    return gates


def _polyline_side(p: np.ndarray, line: np.ndarray, closed: bool) -> tuple[float, float]:
    """(distance to the nearest segment, signed side: > 0 left of its direction)."""
    a, b = (line, np.roll(line, -1, axis=0)) if closed else (line[:-1], line[1:])
    seg = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", p - a, seg) / L2, 0.0, 1.0)
    foot = a + t[:, None] * seg
    d = np.hypot(*(p - foot).T)
    k = int(np.argmin(d))
    return float(d[k]), _cross(seg[k], p - a[k])


START_STILL_M = 0.3  # the start pose follows the estimate until the car has moved this far (m)
LAP_LINE_HALF_M = (1.5, 4.0)  # the laid start line reaches this far each side of the car (m)


def _loop_length(line: np.ndarray) -> float:
    """Perimeter (m) of a closed polyline."""
    return float(np.hypot(*(np.roll(line, -1, axis=0) - line).T).sum())


@dataclass
class AwarenessState:
    """The fields of :class:`MapAwareness`."""

    laps_completed: int = 0
    lap_kind: str = "recon"
    finish_reached: bool = False
    near_finish: bool = False
    out_of_track: bool = False
    skidpad_circle: str = ""
    central_crossings: int = 0
    distance_m: float = 0.0


class MapAwarenessTracker:
    """Feed poses with :meth:`update`; give it the geometry with :meth:`set_cones` (derives the
    gates from the big orange cones), :meth:`set_gates`, :meth:`set_boundaries` and, for
    skidpad, :meth:`set_skidpad`."""

    def __init__(self, mission: str = "trackdrive", laps: int | None = None,
                 near_finish_m: float = 10.0, track_margin_m: float = 0.5,
                 central_halfwidth_m: float = 3.0, lap_line_m: float = 10.0,
                 min_lap_m: float = 100.0):
        self.mission = mission
        self.laps_total = laps if laps is not None else LAPS.get(mission, 1)
        self.near_finish_m, self.track_margin_m = near_finish_m, track_margin_m
        self.central_halfwidth_m = central_halfwidth_m
        self.lap_line_m, self.min_lap_m = lap_line_m, min_lap_m
        # how laps are counted: "" until decided, "gate" (orange gate) or "loop" (laid line)
        self.lap_mode = ""
        self.lap_line: Gate | None = None
        self._loop_laps = 0
        self._line_at_m = 0.0  # distance driven when the laid line was last counted (or laid)
        self._line_due = False
        self.state = AwarenessState()
        self.start_pose: tuple[float, float, float] | None = None
        self.start_gate: Gate | None = None
        self.finish_gate: Gate | None = None
        self._bounds: tuple[np.ndarray, np.ndarray, bool] | None = None
        self._skid: tuple[np.ndarray, np.ndarray] | None = None
        self._prev: np.ndarray | None = None
        self._crossings = 0
        self._skid_path: list[np.ndarray] = []  # skidpad: every pose since the start (map, m)

    # --- geometry --------------------------------------------------------------------------------

    def set_gates(self, start: Gate, finish: Gate | None = None) -> None:
        self.start_gate, self.finish_gate = start, finish

    def set_cones(self, xy: np.ndarray, color: np.ndarray) -> None:
        """Derive the timing gates from the map's big orange cones (needs a first pose)."""
        if self.start_pose is None:
            return
        gates = gates_from_cones(xy, color, self.start_pose)
        if not gates or self._crossings and self.mission != "acceleration":
            return  # keep the gate a lap was counted on
        if self.mission == "acceleration":
            self.start_gate = self.start_gate if self._crossings else gates[0]
            if len(gates) > 1:
                self.finish_gate = gates[-1]
        else:
            self.start_gate = gates[0]

    def set_boundaries(self, left: np.ndarray, right: np.ndarray, closed: bool) -> None:
        if len(left) >= 2 and len(right) >= 2:
            self._bounds = (np.asarray(left, float), np.asarray(right, float), closed)

    def set_skidpad(self, right_center, left_center) -> None:
        """The circle centres (map, m). The central crossings are counted again on the path
        driven so far: a layout that comes (or moves) after the car passed the line counts
        the crossings that the car made of the line as the layout now places it, not those of
        a line it no longer has."""
        self._skid = (np.asarray(right_center, float), np.asarray(left_center, float))
        if self.start_pose is not None and len(self._skid_path) > 1:
            self._crossings = self._central_crossings(np.asarray(self._skid_path))
            self._skidpad_state(self._skid_path[-1])

    # --- update ----------------------------------------------------------------------------------

    def update(self, x: float, y: float, yaw: float) -> AwarenessState:
        p = np.array([x, y], float)
        if self.start_pose is None or self.state.distance_m < START_STILL_M:
            self.start_pose = (x, y, yaw)  # the heading estimate settles while the car waits
        st = self.state
        if self._prev is not None:
            st.distance_m += float(np.hypot(*(p - self._prev)))
            if self.mission == "skidpad":
                self._skidpad_step(self._prev, p)
            else:
                self._circuit_step(self._prev, p)
        self._prev = p
        st.out_of_track = self._out_of_track(p)
        return st

    def _finish(self) -> Gate | None:
        if self.mission != "acceleration":
            return self.start_gate
        if self.finish_gate is None and self.start_gate is not None:
            g = self.start_gate
            off = ACCEL_LENGTH_M * g.forward
            return Gate(g.p1 + off, g.p2 + off, g.forward)
        return self.finish_gate

    def _circuit_step(self, a: np.ndarray, b: np.ndarray) -> None:
        st, g = self.state, self.start_gate
        if self.mission == "acceleration":
            if g is None:
                return
            fin = self._finish()
            if self._crossings == 0 and g.crossed(a, b):
                self._crossings = 1
            if self._crossings >= 1 and fin is not None and fin.crossed(a, b):
                self._crossings = 2
            st.laps_completed = max(0, self._crossings - 1)
            st.lap_kind = "timed" if self._crossings >= 1 else "recon"
            st.finish_reached = self._crossings >= 2
            st.near_finish = st.finish_reached or (
                fin is not None and self._crossings >= 1
                and fin.distance_ahead(b) < self.near_finish_m)
            return
        if g is not None and self.lap_mode != "loop" and g.crossed(a, b):
            if self._crossings == 0 and st.distance_m >= self.min_lap_m:
                self._crossings = 1  # mapped only after the car had passed it at the start
            self._crossings += 1
            self.lap_mode = "gate"
        if self.lap_mode != "gate":
            self._loop_step(a, b)
        if self.lap_mode == "loop":
            st.laps_completed, g = self._loop_laps, self.lap_line
        else:
            st.laps_completed, g = max(0, self._crossings - 1), g or self.lap_line
        st.lap_kind = "recon" if st.laps_completed == 0 else "timed"
        st.finish_reached = st.laps_completed >= self.laps_total
        started = self._crossings >= 1 or self._line_due
        last_lap = st.laps_completed == self.laps_total - 1 and started
        st.near_finish = st.finish_reached or (
            last_lap and g is not None and 0.0 < g.distance_ahead(b) < self.near_finish_m
            and np.hypot(*(b - 0.5 * (g.p1 + g.p2))) < self.near_finish_m + 3.0)

    def _loop_step(self, a: np.ndarray, b: np.ndarray) -> None:
        """Lap counting on the car's own track (no orange gate crossed): lay the start line
        across the lane once the car has driven ``lap_line_m``; count a lap at each forward
        crossing after the car has driven round the loop."""
        st = self.state
        if self.lap_line is None:
            if st.distance_m >= self.lap_line_m:
                self.lap_line = self._lay_line(a, b)
                self._line_at_m = st.distance_m
            return
        driven = st.distance_m - self._line_at_m
        loop_m = self.min_lap_m
        if self._bounds is not None and self._bounds[2]:
            loop_m = min(loop_m, 0.5 * _loop_length(self._bounds[0]))
        self._line_due = driven >= loop_m - self.near_finish_m  # the line may be near ahead
        if driven >= loop_m and self.lap_line.crossed(a, b):
            self._loop_laps += 1
            self._line_at_m = st.distance_m
            self.lap_mode = "loop"

    def _lay_line(self, a: np.ndarray, b: np.ndarray) -> Gate:
        """The lane's lateral line at ``b`` across the move a → b: to the mapped boundaries on
        each side (clamped to ``LAP_LINE_HALF_M``), crossed along the move."""
        f = (b - a) / max(float(np.hypot(*(b - a))), 1e-9)
        n = np.array([-f[1], f[0]])  # left
        lo, hi = LAP_LINE_HALF_M
        reach = [0.5 * (lo + hi)] * 2
        if self._bounds is not None:
            left, right, closed = self._bounds
            reach = [float(np.clip(_polyline_side(b, line, closed)[0], lo, hi))
                     for line in (left, right)]
        return Gate(b + reach[0] * n, b - reach[1] * n, f)

    def _central_line(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(end, end, entry direction) of the central section the crossings are counted on."""
        rc, lc = self._skid
        yaw = self.start_pose[2]
        mid, e = 0.5 * (rc + lc), (lc - rc) / np.hypot(*(lc - rc))
        w = self.central_halfwidth_m
        return mid - w * e, mid + w * e, np.array([math.cos(yaw), math.sin(yaw)])

    def _central_crossings(self, path: np.ndarray) -> int:
        """Forward crossings of the central section by the moves of ``path`` (N,2)."""
        c, d, entry = self._central_line()
        a, r = path[:-1], np.diff(path, axis=0)
        s = d - c
        den = r[:, 0] * s[1] - r[:, 1] * s[0]
        ok = np.abs(den) >= 1e-12
        den = np.where(ok, den, 1.0)
        q = c - a
        t = (q[:, 0] * s[1] - q[:, 1] * s[0]) / den
        u = (q[:, 0] * r[:, 1] - q[:, 1] * r[:, 0]) / den
        return int(np.count_nonzero(ok & (t > 0.0) & (t <= 1.0) & (u >= 0.0) & (u <= 1.0)
                                    & (r @ entry > 0)))

    def _skidpad_step(self, a: np.ndarray, b: np.ndarray) -> None:
        if self.start_pose is None:
            return
        if not self._skid_path:
            self._skid_path.append(a)
        self._skid_path.append(b)
        if self._skid is None:
            return
        c, d, entry = self._central_line()
        if (b - a) @ entry > 0 and _segments_intersect(a, b, c, d):
            self._crossings += 1
        self._skidpad_state(b)

    def _skidpad_state(self, b: np.ndarray) -> None:
        st, mid = self.state, 0.5 * sum(self._skid)
        entry = self._central_line()[2]
        n = self._crossings
        st.central_crossings = n
        st.skidpad_circle = "" if n == 0 else "right" if n <= 2 else "left" if n <= 4 else "exit"
        st.laps_completed = min(max(n - 1, 0), 4)
        st.lap_kind = "timed" if n in (2, 4) else "recon"
        st.finish_reached = n >= 5
        st.near_finish = n >= 5 or (n == 4 and np.hypot(*(b - mid)) < self.near_finish_m
                                    and (mid - b) @ entry > 0)

    def _out_of_track(self, p: np.ndarray) -> bool:
        m = self.track_margin_m
        if self.mission == "skidpad":
            if self._skid is None or self.state.skidpad_circle not in ("right", "left"):
                return False
            c = self._skid[0] if self.state.skidpad_circle == "right" else self._skid[1]
            r = float(np.hypot(*(p - c)))
            near_mid = np.hypot(*(p - 0.5 * sum(self._skid))) < self.central_halfwidth_m
            return not near_mid and not (SKIDPAD_RING[0] - m <= r <= SKIDPAD_RING[1] + m)
        if self._bounds is None:
            return False
        left, right, closed = self._bounds
        dl, sl = _polyline_side(p, left, closed)
        dr, sr = _polyline_side(p, right, closed)
        return (sl > 0 and dl > m) or (sr < 0 and dr > m)
