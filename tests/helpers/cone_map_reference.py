"""The cone map as it was before the spatial index and the caps (commit 7e9765f: a hash grid,
one Python loop per observation and cone pair): the reference that tests/test_mapper_clutter.py
compares fsactors.mapping.cone_map.ConeMapper against on normal inputs. Kept verbatim apart from
this docstring and the class name; do not "optimise" it."""
from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from fsactors.messages import ConeColor

N_CLASSES = len(ConeColor)


@dataclass(frozen=True)
class MapSnapshot:
    """The map as arrays: xy (N,2) m, color (N,), ids (N,), n_obs (N,), visible (N,) bool,
    nearest (N,) the nearest distance each cone was seen from (m)."""

    xy: np.ndarray
    color: np.ndarray
    ids: np.ndarray
    n_obs: np.ndarray
    visible: np.ndarray
    nearest: np.ndarray


class ReferenceConeMapper:
    """Incremental cone map. ``insert`` one frame at a time; ``snapshot`` to read it."""

    def __init__(self, radial0: float = 0.4, radial_per_m: float = 0.1, lateral0: float = 0.3,
                 lateral_per_m: float = 0.03, cone_per_m: float = 0.08, max_range: float = 8.0,
                 weight_power: float = 1.0, use_cov: bool = False,
                 near_window_m: float | None = 1.5, min_obs: int = 2,
                 merge_m: float = 0.8, cell_m: float = 2.0, capacity: int = 256,
                 prune_range_m: tuple[float, float] = (1.5, 5.0), prune_half_fov_deg: float = 50.0,
                 prune_misses: int = 6, apart_frames: int = 3):
        self.radial0, self.radial_per_m = radial0, radial_per_m
        self.lateral0, self.lateral_per_m = lateral0, lateral_per_m
        self.cone_per_m = cone_per_m
        self.max_range, self.weight_power, self.use_cov = max_range, weight_power, use_cov
        self.min_obs, self.merge_m = min_obs, merge_m
        self.merged = 0  # duplicate cones folded into another
        self.prune_range_m, self.prune_misses = prune_range_m, prune_misses
        self.prune_cos = math.cos(math.radians(prune_half_fov_deg))
        self.pruned = 0  # ghost cones removed
        self.cell_m = cell_m
        self.near_window_m = near_window_m
        self._obs: list[list[tuple[float, float, float, float]]] = []  # per cone: (d, x, y, w)
        self._wsum = np.zeros(capacity)
        self._wxy = np.zeros((capacity, 2))
        self._votes = np.zeros((capacity, N_CLASSES), np.int64)
        self._dmin = np.full(capacity, np.inf)
        self._miss = np.zeros(capacity, np.int64)
        self._n = 0
        self._grid: dict[tuple[int, int], list[int]] = defaultdict(list)
        self._apart: dict[int, set[int]] = defaultdict(set)  # cones seen apart (never merged)
        self._together: dict[tuple[int, int], int] = {}  # (j < k) -> frames that matched both
        self.apart_frames = apart_frames
        self._visible: np.ndarray = np.zeros(0, np.int64)
        self.reference: tuple[float, float, float] | None = None
        self.rejected = 0  # observations dropped (non-finite, out of range)

    def __len__(self) -> int:
        return self._n

    @property
    def xy(self) -> np.ndarray:
        """Cone positions (N,2), map frame, m."""
        w = self._wsum[: self._n, None]
        return np.divide(self._wxy[: self._n], w, out=np.full((self._n, 2), np.nan), where=w > 0)

    def insert(self, xy_base: np.ndarray, color: np.ndarray, pose: tuple[float, float, float],
               cov: np.ndarray | None = None) -> np.ndarray:
        """Add one frame of observations (base_link xy (N,2), colours (N,), optional covariance
        (N,2,2)) seen from ``pose`` = (x, y, yaw) of base_link in the map frame. Returns the
        cone index of each observation (−1 where rejected)."""
        xy_base = np.asarray(xy_base, float).reshape(-1, 2)
        color = np.asarray(color, np.int64).reshape(-1)
        if len(color) != len(xy_base):
            raise ValueError(f"{len(xy_base)} cone positions but {len(color)} colours")
        if not all(math.isfinite(p) for p in pose):
            raise ValueError(f"non-finite pose {pose}")
        if self.reference is None:
            self.reference = tuple(float(p) for p in pose)
        d = np.hypot(xy_base[:, 0], xy_base[:, 1])
        ok = np.isfinite(d) & (d <= self.max_range) & (d > 1e-3)
        ok &= (color >= 0) & (color < N_CLASSES)
        weights = np.where(ok, np.maximum(d, 0.5) ** -self.weight_power, 0.0)
        if cov is not None and self.use_cov:
            tr = np.trace(np.asarray(cov, float).reshape(-1, 2, 2), axis1=1, axis2=2)
            has = ok & np.isfinite(tr) & (tr > 0)
            weights[has] = 1.0 / tr[has]
        self.rejected += int((~ok).sum())
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        pts = np.column_stack([x + c * xy_base[:, 0] - s * xy_base[:, 1],
                               y + s * xy_base[:, 0] + c * xy_base[:, 1]])
        assigned = np.full(len(pts), -1, np.int64)
        pairs = []
        for i in np.flatnonzero(ok):
            u = (pts[i] - (x, y)) / d[i]
            a = self.radial0 + self.radial_per_m * d[i]
            b = self.lateral0 + self.lateral_per_m * d[i]
            for j in self._near(pts[i], a + self.cone_per_m * self.max_range):
                e = self.cone_per_m * self._dmin[j]  # the mapped cone's own error allowance
                dv = self._wxy[j] / self._wsum[j] - pts[i]
                along, across = dv @ u, dv[0] * -u[1] + dv[1] * u[0]
                q = (along / (a + e)) ** 2 + (across / (b + e)) ** 2
                if q <= 1.0:
                    pairs.append((q, i, j))
        used: set[int] = set()
        for _, i, j in sorted(pairs):
            if assigned[i] < 0 and j not in used:
                assigned[i] = j
                used.add(j)
        for i in np.flatnonzero(ok):
            j = assigned[i] if assigned[i] >= 0 else self._new()
            assigned[i] = j
            old_cell = self._cell(self._wxy[j] / self._wsum[j]) if self._wsum[j] > 0 else None
            self._add_observation(j, d[i], pts[i], weights[i])
            self._votes[j, color[i]] += 1
            self._dmin[j] = min(self._dmin[j], d[i])
            new_cell = self._cell(self._wxy[j] / self._wsum[j])
            if new_cell != old_cell:
                if old_cell is not None:
                    self._grid[old_cell].remove(j)
                self._grid[new_cell].append(j)
        self._visible = assigned[assigned >= 0]
        matched = set(self._visible.tolist())
        self._note_apart(matched)
        for j in sorted(matched):
            self._merge_near(j, matched)
        self._prune((x, y, c, s), self._visible)
        return assigned

    def _prune(self, pose: tuple[float, float, float, float], seen: np.ndarray) -> None:
        """Count a miss for each cone only ever seen from far that lies in the near view of
        ``pose`` = (x, y, cos yaw, sin yaw) and was not matched; remove it at ``prune_misses``."""
        if self.prune_misses <= 0:
            return
        x, y, c, s = pose
        lo, hi = self.prune_range_m
        self._miss[seen] = 0
        seen_set = set(seen.tolist())
        for j in self._near(np.array([x, y]), hi):
            if j in seen_set or self._wsum[j] <= 0 or self._dmin[j] <= hi:
                continue
            dx, dy = self._wxy[j] / self._wsum[j] - (x, y)
            d = math.hypot(dx, dy)
            if lo <= d <= hi and (c * dx + s * dy) >= self.prune_cos * d:
                self._miss[j] += 1
                if self._miss[j] >= self.prune_misses:
                    self._remove(j)
                    self.pruned += 1

    def _kept(self) -> np.ndarray:
        """Mask (N,) of the cones seen at least ``min_obs`` times."""
        return self._votes[: self._n].sum(axis=1) >= self.min_obs

    def count(self) -> int:
        """How many cones :meth:`snapshot` would return (cheap: for health at every step)."""
        return int(self._kept().sum())

    def snapshot(self) -> MapSnapshot:
        """The cones seen at least ``min_obs`` times, with those matched in the latest frame
        marked visible."""
        n = self._n
        votes = self._votes[:n]
        known = votes[:, : ConeColor.UNKNOWN]
        color = np.where(known.sum(axis=1) > 0, known.argmax(axis=1), ConeColor.UNKNOWN)
        visible = np.zeros(n, bool)
        visible[self._visible] = True
        keep = self._kept()
        return MapSnapshot(self.xy[keep], color[keep].astype(np.int64),
                           np.flatnonzero(keep).astype(np.int64), votes.sum(axis=1)[keep],
                           visible[keep], self._dmin[:n][keep].copy())

    def _note_apart(self, matched: set[int]) -> None:
        """Count, for each pair of cones matched in this frame within merging distance of each
        other, the frames that saw both; at ``apart_frames`` they are two cones for good (one
        such frame can be a far look's wrong association)."""
        reach = self.merge_m + self.cone_per_m * self.max_range
        for j in matched:
            for k in self._near(self._wxy[j] / self._wsum[j], reach):
                if j < k and k in matched and k not in self._apart[j]:
                    n = self._together[j, k] = self._together.get((j, k), 0) + 1
                    if n >= self.apart_frames:
                        self._apart[j].add(k)
                        self._apart[k].add(j)

    def _merge_near(self, j: int, matched: set[int]) -> None:
        """Fold any other cone of the same colour closer than ``merge_m`` (plus both cones'
        range allowance) into cone ``j`` (a duplicate started by a far, badly ranged
        observation), unless the two were matched in this frame or kept apart by
        :meth:`_note_apart`: then each is a cone of its own. The absorbed cone keeps no
        observations."""
        if self._wsum[j] <= 0:
            return
        p = self._wxy[j] / self._wsum[j]
        for k in self._near(p, self.merge_m + self.cone_per_m * self.max_range):
            if (k == j or k in matched or k in self._apart[j] or self._wsum[k] <= 0
                    or not self._same_color(j, k)):
                continue
            limit = self.merge_m + self.cone_per_m * max(self._dmin[j], self._dmin[k])
            if np.hypot(*(self._wxy[k] / self._wsum[k] - p)) > limit:
                continue
            self._grid[self._cell(p)].remove(j)
            self._obs[j].extend(self._obs[k])
            self._votes[j] += self._votes[k]
            self._dmin[j] = min(self._dmin[j], self._dmin[k])
            for other in self._apart[k]:  # j is now the cone k was apart from
                self._apart[other].discard(k)
                self._apart[other].add(j)
                self._apart[j].add(other)
            self._remove(k)
            self.merged += 1
            self._refresh(j)
            p = self._wxy[j] / self._wsum[j]
            self._grid[self._cell(p)].append(j)

    def _remove(self, k: int) -> None:
        """Take cone ``k`` out of the map (it keeps its index, with no observations)."""
        self._grid[self._cell(self._wxy[k] / self._wsum[k])].remove(k)
        self._obs[k], self._votes[k], self._wsum[k], self._wxy[k] = [], 0, 0.0, 0.0
        for other in self._apart.pop(k, set()):
            self._apart[other].discard(k)

    def _same_color(self, j: int, k: int) -> bool:
        """Whether the colour votes of two cones agree (UNKNOWN agrees with anything)."""
        vj, vk = self._votes[j, : ConeColor.UNKNOWN], self._votes[k, : ConeColor.UNKNOWN]
        return not vj.any() or not vk.any() or vj.argmax() == vk.argmax()

    def _refresh(self, j: int) -> None:
        """Recompute cone ``j``'s weighted mean from its stored observations."""
        a = np.asarray(self._obs[j])
        if self.near_window_m is not None:
            a = a[a[:, 0] <= a[:, 0].min() + self.near_window_m]
        self._wsum[j] = a[:, 3].sum()
        self._wxy[j] = a[:, 3] @ a[:, 1:3]

    def _add_observation(self, j: int, d: float, p: np.ndarray, w: float) -> None:
        """Fold one observation into cone ``j``: the weighted mean over its observations within
        ``near_window_m`` of the nearest one (all observations when None)."""
        self._obs[j].append((d, p[0], p[1], w))
        if self.near_window_m is None:
            self._wsum[j] += w
            self._wxy[j] += w * p
        else:
            self._refresh(j)

    # --- index ---------------------------------------------------------------------------------

    def _cell(self, p: np.ndarray) -> tuple[int, int]:
        return int(math.floor(p[0] / self.cell_m)), int(math.floor(p[1] / self.cell_m))

    def _near(self, p: np.ndarray, radius: float) -> list[int]:
        k = int(math.ceil(radius / self.cell_m))
        cx, cy = self._cell(p)
        return [j for gx in range(cx - k, cx + k + 1) for gy in range(cy - k, cy + k + 1)
                for j in self._grid.get((gx, gy), ())]

    def _new(self) -> int:
        if self._n == len(self._wsum):
            grow = len(self._wsum)
            self._wsum = np.concatenate([self._wsum, np.zeros(grow)])
            self._wxy = np.concatenate([self._wxy, np.zeros((grow, 2))])
            self._votes = np.concatenate([self._votes, np.zeros((grow, N_CLASSES), np.int64)])
            self._dmin = np.concatenate([self._dmin, np.full(grow, np.inf)])
            self._miss = np.concatenate([self._miss, np.zeros(grow, np.int64)])
        self._obs.append([])
        self._n += 1
        return self._n - 1
