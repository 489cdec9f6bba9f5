"""Mapper node: builds the cone map from cone observations and the vehicle state, and orders it
into track boundaries (cores: :class:`ConeMapper`, :func:`order_cones`)."""

from __future__ import annotations

import bisect
import collections
import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from fsactors.actors.base import Input, Node, Params
from fsactors.configs import data_file
from fsactors.mapping.alignment import (LINE_SEEN_WITHIN_M, Alignment, LayoutLines,
                                        align_from_prior, align_layout, align_to_lines,
                                        cones_from_looks, skidpad_lines)
from fsactors.mapping.cone_map import ConeMapper
from fsactors.mapping.ordering import SEARCH_AREAS, SearchArea, order_cones
from fsactors.mapping.range_calibration import RangeCalibration
from fsactors.messages import (ConeMap, ConeObservations, ParamUpdate, TrackBoundaries,
                               VehicleState, merge_traces)
from fsactors.missions import PathMode, path_modes

# The FS skidpad layout file's own frame: timing line at x = 0, entry along +x, circle centres
# at (0, -R) (right) and (0, +R) (left) with R = 9.125 m (fsactors.sim.tracks.skidpad).
SKIDPAD_CENTRES = np.array([[0.0, -9.125], [0.0, 9.125]])


POSE_HISTORY = 200  # vehicle states kept to place late frames (2 s of the 100 Hz EKF)
LOOK_FRAMES = 1200  # frames of single looks kept for the layout's line fit (40 s at 30 Hz)
LOOK_MARGIN_M = 1.0  # m: looks kept from beyond the fit's range (it cuts by the cone's range)

class MapperParams(Params):
    path_mode: path_modes(*(m for m in PathMode if m is not PathMode.INSPECTION)) = PathMode.TRACKDRIVE
    max_range: float = Field(8.0, gt=0.5, le=50.0)  # m, farther observations are not mapped
    radial0: float = Field(0.4, gt=0.0, le=3.0)  # m, gate semi-axis along the ray at 0 m
    radial_per_m: float = Field(0.1, ge=0.0, le=1.0)
    lateral0: float = Field(0.3, gt=0.0, le=3.0)
    lateral_per_m: float = Field(0.03, ge=0.0, le=1.0)
    near_window_m: float = Field(1.5, gt=0.0, le=50.0)
    use_cov: bool = False
    min_obs: int = Field(2, ge=1, le=100)
    # caps that bound a frame's cost in clutter (see fsactors.mapping.cone_map): observations
    # mapped per frame (the nearest), new cones per frame (the nearest), cones in the map
    max_obs: int = Field(300, ge=1, le=10000)
    max_new: int = Field(32, ge=1, le=1000)
    max_cones: int = Field(2000, ge=10, le=100000)
    # m: once the loop is closed, the boundaries are ordered from the cones seen from within
    # this distance (every cone of a closed lap has been passed; one seen only from farther is a
    # range-biased ghost or duplicate, and a single one kinks the global line); all cones while
    # that ordering does not close the loop. None: always all cones
    confirm_range_m: float | None = Field(4.0, gt=0.0, le=50.0)
    # m: a second map of the observations up to this range, ordered into output
    # ``far_boundaries`` until the loop is closed. Far looks are range-biased (the paper's error
    # model: ~2.5 m short at 14 m) and spoil positions and associations, so they stay out of
    # ``map`` and ``boundaries``; the planner takes only the extent of the track they show (its
    # discovery line may run faster when it knows the track goes on past the mapped cones).
    # None: off
    far_range_m: float | None = Field(None, gt=0.5, le=50.0)
    # known layouts (skidpad, acceleration): a track file for fsactors.sim.track_formats.load_track
    # (a path, or one on the config search path such as tracks/skidpad.csv)
    layout_path: str | None = None
    # prior: the layout's start pose against the car's start pose, refined by ICP (default:
    # settles the skidpad's mirror symmetry; needs a layout file with a start pose, else kabsch;
    # the skidpad's file, when it is the rule skidpad, by its circles and lane edges, whatever
    # cone placement the simulator's or the venue's file has);
    # kabsch / paper: from the orange cones alone
    align_method: Literal["prior", "kabsch", "paper"] = "prior"
    realign_every: int = Field(10, ge=1, le=10000)  # frames between alignments
    # the aligned layout is handed to awareness and planner (output ``layout``) until the car
    # has moved this far from where mapping started; after that it is frozen for the run
    layout_freeze_m: float = Field(1.0, ge=0.0, le=1000.0)
    # the cone source's calibrated range error (fsactors.mapping.range_calibration): colour name
    # or "default" -> rows (range m, mean error m, sd m), ranges from ``camera_xy`` (base_link,
    # m). With it the skidpad's line fit takes the single looks seen from within its range,
    # corrected by it, per cone (see alignment.cones_from_looks); {}: the map's cones
    range_calibration: dict[str, tuple[tuple[float, float, float], ...]] = {}
    camera_xy: tuple[float, float] = (0.75, 0.0)

    @field_validator("range_calibration")
    @classmethod
    def _calibration_valid(cls, v):
        if v:
            RangeCalibration.of(dict(v))  # ValueError: one clear line at the graph's load
        return v


class MapperNode(Node):
    """Inputs ``cones`` (base_link observations) and ``state``; outputs ``map`` (whole map, the
    latest frame's cones marked visible) and ``boundaries`` (ordered blue = left, yellow =
    right, from the first state's pose), both after each observation frame. With a known layout
    (``layout_path`` or :meth:`set_layout`) the boundaries are the layout's, placed by global map
    alignment once two orange cones are mapped (re-aligned every ``realign_every`` frames).
    With ``far_range_m``, output ``far_boundaries`` carries the boundaries of a second map of
    the observations up to that range, after each frame until the loop is closed."""

    kind = "mapper"
    Params = MapperParams
    inputs = {"cones": Input(ConeObservations), "state": Input(VehicleState)}
    outputs = {"map": ConeMap, "boundaries": TrackBoundaries, "layout": ParamUpdate,
               "far_boundaries": TrackBoundaries}

    def on_configure(self) -> None:
        p = self.params
        self.mapper = self._new_map(p.max_range)
        self.far = self._new_map(p.far_range_m) if p.far_range_m else None
        self.area: SearchArea = SEARCH_AREAS.get(p.path_mode, SearchArea())
        self._state: VehicleState | None = None
        self._poses: collections.deque = collections.deque(maxlen=POSE_HISTORY)
        self._loop_closed = False
        self.frames_without_state = 0
        self.bad_frames = 0
        self.alignment: Alignment | None = None
        self._layout: tuple[np.ndarray, ...] | None = None
        self._layout_start: tuple[float, float, float] | None = None
        self._start_pose: tuple[float, float, float] | None = None
        self._frames = 0
        self._layout_frozen = False
        self._layout_sent = False
        self.failed_alignments = 0
        self.alignment_error: str | None = None  # why the latest alignment failed
        self._lines: LayoutLines | None = None
        self._calibration = (RangeCalibration.of(dict(p.range_calibration), p.camera_xy)
                             if p.range_calibration else None)
        self._looks: collections.deque = collections.deque(maxlen=LOOK_FRAMES)
        self.unconfirmed_orderings = 0  # closed-loop frames ordered from all cones (see _ordered)
        if p.layout_path:
            try:
                from fsactors.sim.track_formats import load_track
            except ImportError as e:
                raise RuntimeError(f"mapper {self.name!r}: layout_path needs "
                                   f"fsactors.sim.track_formats.load_track ({e})") from e
            path = data_file(p.layout_path)
            tr = load_track(path)
            self.set_layout(tr.cones_xy, tr.cones_color, tr.left, tr.right)
            self._layout_start = tr.start_pose
            if p.path_mode == "skidpad":  # aligned by the rule's lines (any file's cone placement)
                try:
                    self._lines = skidpad_lines(tr.cones_xy, tr.start_pose)
                except ValueError as e:  # not the rule skidpad: its own cones, as other layouts
                    self.alignment_error = f"{path}: {e}"

    def _new_map(self, max_range: float) -> ConeMapper:
        p = self.params
        return ConeMapper(p.radial0, p.radial_per_m, p.lateral0, p.lateral_per_m,
                          max_range=max_range, use_cov=p.use_cov,
                          near_window_m=p.near_window_m, min_obs=p.min_obs, max_obs=p.max_obs,
                          max_new=p.max_new, max_cones=p.max_cones)

    def set_layout(self, xy: np.ndarray, color: np.ndarray, left: np.ndarray,
                   right: np.ndarray) -> None:
        """A known layout (its own frame): boundaries then come from the aligned layout."""
        self._layout = tuple(np.asarray(a) for a in (xy, color, left, right))

    def on_input(self, port: str, msg: Any, now: float) -> None:
        if port == "state":
            self._state = msg
            self._poses.append((msg.stamp, msg.x, msg.y, msg.yaw))
            return
        st = self._state
        if st is None:
            self.frames_without_state += 1
            return
        pose, cov = self._pose_at(msg.stamp), msg.cov if len(msg.cov) == len(msg.xy) else None
        try:
            self.mapper.insert(msg.xy, msg.color, pose, cov)
        except ValueError:
            self.bad_frames += 1
            return
        if self._lines is not None and self._calibration is not None and not self._layout_frozen:
            self._keep_looks(msg, pose)
        snap = self.mapper.snapshot()
        trace = merge_traces(msg, st)
        self.emit("map", ConeMap(stamp=msg.stamp, trace=trace, xy=snap.xy, color=snap.color,
                                 ids=snap.ids, n_obs=snap.n_obs, visible=snap.visible))
        self._frames += 1
        if self._layout is not None:
            self._align(snap, trace, msg.stamp)
        if self.alignment is not None:
            _, _, left, right = self._layout
            self.emit("boundaries", TrackBoundaries(
                stamp=msg.stamp, trace=trace, left=self.alignment.to_map(left),
                right=self.alignment.to_map(right), loop_closed=True))
            return
        left, right = self._ordered(snap)
        self.emit("boundaries", TrackBoundaries(stamp=msg.stamp, trace=trace, left=left,
                                                right=right, loop_closed=self._loop_closed))
        if self.far is not None and not self._loop_closed:
            self.far.insert(msg.xy, msg.color, pose, cov)  # the same frame: valid if it got here
            far = self.far.snapshot()
            order = order_cones(far.xy, far.color, self.far.reference, self.area,
                                include_start=True)
            self.emit("far_boundaries", TrackBoundaries(
                stamp=msg.stamp, trace=trace, left=far.xy[order.left], right=far.xy[order.right]))

    def _ordered(self, snap) -> tuple[np.ndarray, np.ndarray]:
        """The left and right boundaries (N,2 each, map frame): after loop closure from the
        confirmed cones (see ``confirm_range_m``) when they close the loop, else from all."""
        ref, confirm = self.mapper.reference, self.params.confirm_range_m
        if self._loop_closed and confirm is not None:
            near = np.flatnonzero(snap.nearest <= confirm)
            order = order_cones(snap.xy[near], snap.color[near], ref, self.area,
                                include_start=True)
            if order.loop_closed:
                return snap.xy[near[order.left]], snap.xy[near[order.right]]
            self.unconfirmed_orderings += 1
        order = order_cones(snap.xy, snap.color, ref, self.area, include_start=True)
        self._loop_closed |= order.loop_closed
        return snap.xy[order.left], snap.xy[order.right]

    def _keep_looks(self, msg: ConeObservations, pose: tuple[float, float, float]) -> None:
        """The frame's looks corrected for the range bias, in the map frame, with the camera's
        position and the colours, for the layout's line fit (those seen from near it: the fit
        cuts them by the range they were taken from, see alignment.cones_from_looks)."""
        cal = self._calibration
        xy = cal.correct(msg.xy, msg.color)
        near = np.hypot(*(xy - cal.camera_xy).T) <= LINE_SEEN_WITHIN_M + LOOK_MARGIN_M
        if not near.any():
            return
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        b = np.vstack([xy[near], cal.camera_xy])
        m = np.c_[x + c * b[:, 0] - s * b[:, 1], y + s * b[:, 0] + c * b[:, 1]]
        self._looks.append((m[:-1], np.repeat(m[-1:], len(m) - 1, axis=0), msg.color[near]))

    def _line_cones(self, snap) -> tuple[np.ndarray, np.ndarray | None]:
        """The cones for the line fit and the ranges they were seen from: with a range
        calibration each cone placed again from its corrected looks (cones without a look from
        near left out), else the map's cones and their nearest ranges."""
        if self._calibration is None:
            return snap.xy, snap.nearest
        if not self._looks:
            return snap.xy[:0], None
        looks, cams, color = (np.concatenate(a) for a in zip(*self._looks))
        xy, has = cones_from_looks(snap.xy, looks, cams, color, self._calibration.variance)
        return xy[has], None

    def _pose_at(self, t: float) -> tuple[float, float, float]:
        """The vehicle pose (x, y, yaw) at stamp ``t`` (s): interpolated between the states
        around it, so a frame that arrives late (perception latency: 0.1 s is 1.5 m at 15 m/s,
        6 deg at 1 rad/s) is placed where it was seen; the nearest state outside the history."""
        poses = self._poses
        k = bisect.bisect_left(poses, (t,))
        if k == 0 or k == len(poses):
            _, x, y, yaw = poses[min(k, len(poses) - 1)]
            return x, y, yaw
        (t0, x0, y0, a0), (t1, x1, y1, a1) = poses[k - 1], poses[k]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        da = math.remainder(a1 - a0, math.tau)
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0), a0 + w * da

    def _align(self, snap, trace, stamp: float) -> None:
        if self.alignment is not None and self._frames % self.params.realign_every:
            return
        xy, color, _, _ = self._layout
        try:
            if self.params.align_method == "prior" and self._lines is not None:
                xy, seen_from = self._line_cones(snap)
                self.alignment = align_to_lines(xy, self._lines, *self._prior(), seen_from)
            elif self.params.align_method == "prior" and self._layout_start is not None:
                A0, t0 = self._prior()
                self.alignment = align_from_prior(snap.xy, snap.color, xy, color, A0, t0)
            else:
                method = "kabsch" if self.params.align_method == "prior" else self.params.align_method
                self.alignment = align_layout(snap.xy, snap.color, xy, color, method=method,
                                              seed=self.ctx.seed)
        except ValueError as e:
            self.failed_alignments += 1
            self.alignment_error = str(e)
            return
        ref, st = self.mapper.reference, self._state
        # frozen once the car is far enough down the entry, but only after a first alignment was
        # handed on (one that comes late beats none: the start pose alone guesses the circles)
        if ref is not None and np.hypot(st.x - ref[0], st.y - ref[1]) > self.params.layout_freeze_m:
            self._layout_frozen = self._layout_sent
        if not self._layout_frozen:
            self.emit("layout", ParamUpdate(stamp=stamp, trace=trace, values=self._layout_values()))
            self._layout_sent = True

    def _prior(self) -> tuple[np.ndarray, np.ndarray]:
        """``layout = A0 @ map + t0`` putting the car's start pose (its latest state while it has
        not moved: the heading estimate settles while the car waits) on the layout's."""
        st, ref = self._state, self.mapper.reference
        if self._start_pose is None or np.hypot(st.x - ref[0], st.y - ref[1]) < 0.3:
            self._start_pose = (st.x, st.y, st.yaw)
        (mx, my, myaw), (lx, ly, lyaw) = self._start_pose, self._layout_start
        a = lyaw - myaw
        A0 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return A0, np.array([lx, ly]) - A0 @ np.array([mx, my])

    def _layout_values(self) -> tuple[tuple[str, Any], ...]:
        """The aligned layout for awareness and planner: [R | t] (2x3) taking layout coordinates
        into the map frame, and on skidpad the circle centres (map) and entry direction (rad)."""
        a = self.alignment
        a_inv = np.linalg.inv(a.A)
        t_inv = -a_inv @ np.asarray(a.t, float)
        values: list[tuple[str, Any]] = [("layout_transform", np.hstack([a_inv, t_inv[:, None]]).tolist())]
        if self.params.path_mode == "skidpad":
            lines = self._lines  # the circles as fitted to the layout file, else its rule frame's
            centres, entry = ((SKIDPAD_CENTRES, (1.0, 0.0)) if lines is None
                              else (lines.centres, lines.entry))
            right, left = (tuple(map(float, c)) for c in a.to_map(centres))
            entry = a_inv @ np.asarray(entry, float)
            values += [("right_center", right), ("left_center", left),
                       ("skidpad_centers", (right, left)),
                       ("entry_yaw", float(np.arctan2(entry[1], entry[0])))]
        return tuple(values)

    def health(self) -> dict[str, Any]:
        return {"cones": self.mapper.count(),
                "rejected_obs": self.mapper.rejected, "merged": self.mapper.merged,
                "pruned": self.mapper.pruned, "capped_obs": self.mapper.capped,
                "evicted": self.mapper.evicted,
                "frames_without_state": self.frames_without_state, "bad_frames": self.bad_frames,
                "loop_closed": self._loop_closed, "aligned": self.alignment is not None,
                "failed_alignments": self.failed_alignments,
                "alignment_method": self.alignment.method if self.alignment else None,
                "alignment_error": self.alignment_error,
                "unconfirmed_orderings": self.unconfirmed_orderings}
