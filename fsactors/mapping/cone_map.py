"""Global cone map (the paper's "Mapping"): observations in base_link are placed in the map
frame with the current vehicle state, associated to a mapped cone inside an oval gate, and
averaged.

* Gate: an ellipse centred on the observation, elongated along the viewing ray (range is the
  uncertain direction), semi-axes ``radial = r0 + kr·d`` and ``lateral = l0 + kl·d`` growing
  with the observation distance ``d`` (m), widened by ``cone_per_m`` times the nearest distance
  the mapped cone was seen from (its own range-bias allowance). Observations of one frame are
  matched one-to-one, closest (normalised) first; an unmatched observation starts a new cone.
* Position: weighted mean of the observations made within ``near_window_m`` of the nearest
  distance the cone was seen from (range error grows about exponentially with distance, so far
  looks only help until near ones arrive). Weights ``1/d`` as in the paper
  (``weight_power = 1``); with ``use_cov`` an observation's inverse covariance trace instead.
  Measured over one lap of six random circuits with the paper's error model
  (``tests/test_mapping.py``): all observations with ``1/d``: 0.27 m RMSE; with a 1.5 m near
  window: 0.117–0.122 m (``1/d``), 0.109–0.118 m (inverse variance). Default: the paper's
  ``1/d`` with the window.
* Duplicates: a cone updated in a frame absorbs any same-coloured cone closer than ``merge_m``
  plus both cones' range allowance (duplicates start from far, badly ranged looks), unless the
  two were matched in this frame or in ``apart_frames`` (3) earlier ones: two observations in
  one frame are two cones, then and later (the pairs of big orange cones 1 m apart at the
  timing line were folded into one midway, 0.4 m from either, first in any frame that saw
  both, then, once that was ruled out, in any later frame that missed one of them; one frame
  is not enough, as a far look can match a duplicate and its cone to two neighbours). This
  assumes one observation per cone and frame; the vision pipeline sometimes
  reports a cone twice (0.1 m apart), and such doubles stay duplicates (still open: merging
  them within ``merge_m`` broke the modelled perception's trackdrive on Ray).
* Colour: vote over the observed classes (UNKNOWN votes only when nothing else was seen).
* Ghosts: a cone mapped from far looks only (range errors grow with distance: a 1.5 m short
  range at 8 m starts a second cone that near looks never join) is removed after
  ``prune_misses`` frames in a row in which it lay in the near view (``prune_range_m``, within
  ``prune_half_fov_deg`` of the heading) and nothing matched it. Cones seen from near are kept.
* Neighbours: which cones are near a point (the gate's candidates, the cones seen together, the
  merge and prune candidates) is decided on a grid of ``cell_m`` cells: the cones whose cell is
  within ``ceil(radius / cell_m)`` cells of the point's, as the hash grid this map used as its
  index had it (the maps are the same as with it). A KD-tree (``scipy.spatial.cKDTree``) over
  the cones finds them, and the gate, the merge test and the prune test run on arrays.
* Clutter (detectors can emit hundreds of boxes a frame, most of them no cone): a frame's
  observations are cut to the ``max_obs`` nearest, an observation's gate to its
  ``max_candidates`` nearest cones, its new cones to the ``max_new`` nearest unmatched
  observations, a cone's looks to its ``max_looks`` nearest (34 s of a car standing still at
  30 Hz), and the map to ``max_cones`` slots; once they are taken, a removed cone's slot (and
  id) is reused, then the weakest unconfirmed cone (fewest observations, oldest first) not
  matched in the frame is evicted (with ``min_obs = 1`` none is unconfirmed: new cones wait).
  What a cap drops is counted (``capped``, ``evicted``). The caps bound a frame's cost and the
  map's size; normal frames (a handful of observations in range, fewer new cones and cones near
  an observation; bench/estimation.py's lap, bench/README.md) are far below them, so their maps
  are those of the algorithm above.

The first vehicle state is kept as ``reference`` (the paper's world reference); positions are
published in the map frame of :class:`VehicleState`.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fsactors.messages import ConeColor

N_CLASSES = len(ConeColor)
PAIR_KEY = 1 << 32  # a pair of cone indices j < k as one integer j * PAIR_KEY + k
NO_OBS = np.zeros((0, 4))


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


class ConeMapper:
    """Incremental cone map. ``insert`` one frame at a time; ``snapshot`` to read it."""

    def __init__(self, radial0: float = 0.4, radial_per_m: float = 0.1, lateral0: float = 0.3,
                 lateral_per_m: float = 0.03, cone_per_m: float = 0.08, max_range: float = 8.0,
                 weight_power: float = 1.0, use_cov: bool = False,
                 near_window_m: float | None = 1.5, min_obs: int = 2,
                 merge_m: float = 0.8, cell_m: float = 2.0, capacity: int = 256,
                 prune_range_m: tuple[float, float] = (1.5, 5.0), prune_half_fov_deg: float = 50.0,
                 prune_misses: int = 6, apart_frames: int = 3, max_obs: int = 300,
                 max_new: int = 32, max_candidates: int = 16, max_cones: int = 2000,
                 max_looks: int = 1024):
        for name, cap in (("max_obs", max_obs), ("max_new", max_new),
                          ("max_candidates", max_candidates), ("max_cones", max_cones),
                          ("max_looks", max_looks)):
            if cap < 1:
                raise ValueError(f"{name} must be at least 1, got {cap}")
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
        self.max_obs, self.max_new = max_obs, max_new
        self.max_candidates, self.max_cones = max_candidates, max_cones
        self.max_looks = max_looks
        self.capped = 0  # observations dropped by a cap (max_obs, max_new, a full map)
        self.evicted = 0  # unconfirmed cones removed to make room in a full map
        capacity = min(capacity, max_cones)
        self._obs: list[np.ndarray] = []  # per cone (M,4): d, x, y, w of its observations
        self._wsum = np.zeros(capacity)
        self._wxy = np.zeros((capacity, 2))
        self._votes = np.zeros((capacity, N_CLASSES), np.int64)
        self._dmin = np.full(capacity, np.inf)
        self._miss = np.zeros(capacity, np.int64)
        self._n = 0
        # the frames in which two cones (a pair key) were matched together, sorted by key; the
        # pairs of a removed cone are dropped at the next count (``_dead``)
        self._pairs = np.zeros(0, np.int64)
        self._pair_n = np.zeros(0, np.int64)
        self._dead: list[int] = []
        self._apart: dict[int, set[int]] = defaultdict(set)  # cones seen apart (never merged)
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
        cone index of each observation (−1 where rejected or dropped by a cap)."""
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
        ok = self._nearest(ok, d, self.max_obs)
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        pts = np.column_stack([x + c * xy_base[:, 0] - s * xy_base[:, 1],
                               y + s * xy_base[:, 0] + c * xy_base[:, 1]])
        assigned = self._associate(pts, d, ok, (x, y))
        looks = np.column_stack([d, pts, weights])  # what a cone keeps of each observation
        matched = np.flatnonzero(assigned >= 0)
        for i in matched.tolist():
            j = int(assigned[i])
            self._add_observation(j, looks[i: i + 1])
            self._votes[j, color[i]] += 1
            self._dmin[j] = min(self._dmin[j], d[i])
        new = np.flatnonzero(self._nearest(ok & (assigned < 0), d, self.max_new))
        slots = self._slots(len(new), assigned[matched])
        self.capped += len(new) - len(slots)
        new = new[np.argsort(d[new], kind="stable")[: len(slots)]]
        new.sort()  # new cones are numbered in observation order
        self._start_cones(slots, looks[new], color[new])
        assigned[new] = slots
        self._visible = assigned[assigned >= 0]
        seen = np.sort(self._visible)  # one observation per cone
        pos, merged = self.xy, self.merged
        self._note_apart(seen, pos)
        self._merge_near(seen, pos)
        self._prune((x, y, c, s), self._visible, pos if self.merged == merged else self.xy)
        return assigned

    def _nearest(self, mask: np.ndarray, d: np.ndarray, cap: int) -> np.ndarray:
        """``mask`` cut to its ``cap`` nearest observations (by range ``d``); counts the rest
        in ``capped``."""
        if np.count_nonzero(mask) <= cap:
            return mask
        idx = np.flatnonzero(mask)
        self.capped += len(idx) - cap
        out = np.zeros_like(mask)
        out[idx[np.argsort(d[idx], kind="stable")[:cap]]] = True
        return out

    def _associate(self, pts: np.ndarray, d: np.ndarray, ok: np.ndarray,
                   origin: tuple[float, float]) -> np.ndarray:
        """The mapped cone of each observation (−1: none): the pairs inside the oval gate,
        one-to-one, closest (normalised) first."""
        assigned = np.full(len(pts), -1, np.int64)
        obs = np.flatnonzero(ok)
        e_max = self.cone_per_m * self.max_range  # a mapped cone is seen from max_range at most
        # the farthest point of the widest gate bounds the search: only cones that close to an
        # observation (and so within max_range + reach of the car) can be in its gate
        reach = math.hypot(self.radial0 + self.radial_per_m * self.max_range + e_max,
                           self.lateral0 + self.lateral_per_m * self.max_range + e_max)
        pos = self.xy
        cones = np.flatnonzero(np.hypot(*(pos - origin).T) <= (self.max_range + reach) * (1 + 1e-9))
        pos = pos[cones]
        if not len(obs) or not len(cones):
            return assigned
        a = self.radial0 + self.radial_per_m * d[obs]
        b = self.lateral0 + self.lateral_per_m * d[obs]
        k = min(self.max_candidates, len(cones))
        dist, nb = cKDTree(pos).query(pts[obs], k=k, distance_upper_bound=reach * (1 + 1e-9))
        row, col = np.nonzero(np.isfinite(dist.reshape(len(obs), k)))
        j = nb.reshape(len(obs), k)[row, col]
        near = self._within_cells(pos[j], pts[obs[row]], np.ceil((a + e_max) / self.cell_m)[row])
        row, j = row[near], j[near]
        i = obs[row]
        u = (pts[i] - origin) / d[i, None]
        e = self.cone_per_m * self._dmin[cones[j]]  # the mapped cone's own error allowance
        dv = pos[j] - pts[i]
        along = dv[:, 0] * u[:, 0] + dv[:, 1] * u[:, 1]
        across = dv[:, 0] * -u[:, 1] + dv[:, 1] * u[:, 0]
        q = (along / (a[row] + e)) ** 2 + (across / (b[row] + e)) ** 2
        inside = q <= 1.0
        q, i, j = q[inside], i[inside], cones[j[inside]]
        order = np.lexsort((j, i, q))
        used: set[int] = set()
        for ii, jj in zip(i[order].tolist(), j[order].tolist()):
            if assigned[ii] < 0 and jj not in used:
                assigned[ii] = jj
                used.add(jj)
        return assigned

    def _within_cells(self, p: np.ndarray, centre: np.ndarray, cells) -> np.ndarray:
        """Whether each point ``p`` (M,2) lies within ``cells`` grid cells of ``centre``'s
        cell (per axis)."""
        dc = np.abs(np.floor(p / self.cell_m) - np.floor(centre / self.cell_m))
        return np.max(dc, axis=1) <= cells

    def _slots(self, want: int, keep: np.ndarray) -> np.ndarray:
        """Up to ``want`` indices for new cones: fresh ones while the map has fewer than
        ``max_cones``, then those of removed cones, then those of evicted weak cones
        (unconfirmed, fewest observations, oldest first; never one in ``keep``)."""
        fresh = min(want, self.max_cones - self._n)
        free = np.flatnonzero(self._wsum[: self._n] <= 0)[: want - fresh]
        out = [self._new() for _ in range(fresh)] + free.tolist()
        short = want - len(out)
        if short > 0:
            n_obs = self._votes[: self._n].sum(axis=1)
            weak = np.flatnonzero((n_obs > 0) & (n_obs < self.min_obs))
            weak = np.setdiff1d(weak, keep)
            weak = weak[np.argsort(n_obs[weak], kind="stable")[:short]]
            for j in weak.tolist():
                self._remove(j)
            self.evicted += len(weak)
            out += weak.tolist()
        self._miss[out[fresh:]] = 0
        return np.sort(np.array(out, np.int64))

    def _start_cones(self, slots: np.ndarray, looks: np.ndarray, color: np.ndarray) -> None:
        """Start one cone per look (M,4: d, x, y, w) in ``slots`` (its weighted mean is that
        one look)."""
        self._wsum[slots] = looks[:, 3]
        self._wxy[slots] = looks[:, 3:] * looks[:, 1:3]
        self._votes[slots, color] += 1
        self._dmin[slots] = looks[:, 0]
        for r, j in enumerate(slots.tolist()):
            self._obs[j] = looks[r: r + 1]

    def _prune(self, pose: tuple[float, float, float, float], seen: np.ndarray,
               pos: np.ndarray) -> None:
        """Count a miss for each cone only ever seen from far that lies in the near view of
        ``pose`` = (x, y, cos yaw, sin yaw) and was not matched; remove it at ``prune_misses``.
        ``pos``: the cones' positions (N,2)."""
        if self.prune_misses <= 0:
            return
        x, y, c, s = pose
        lo, hi = self.prune_range_m
        self._miss[seen] = 0
        candidate = self._wsum[: self._n] > 0
        candidate[seen] = False
        j = np.flatnonzero(candidate & (self._dmin[: self._n] > hi))
        dx, dy = (pos[j] - (x, y)).T
        d = np.hypot(dx, dy)
        j = j[(lo <= d) & (d <= hi) & ((c * dx + s * dy) >= self.prune_cos * d)]
        self._miss[j] += 1
        for k in j[self._miss[j] >= self.prune_misses].tolist():
            self._remove(k)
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

    def _note_apart(self, seen: np.ndarray, pos: np.ndarray) -> None:
        """Count, for each pair of cones matched in this frame within merging distance of each
        other, the frames that saw both; at ``apart_frames`` they are two cones for good (one
        such frame can be a far look's wrong association)."""
        if self._dead:
            dead = np.array(self._dead, np.int64)
            keep = ~(np.isin(self._pairs // PAIR_KEY, dead) | np.isin(self._pairs % PAIR_KEY, dead))
            self._pairs, self._pair_n = self._pairs[keep], self._pair_n[keep]
            self._dead.clear()
        if len(seen) < 2:
            return
        cells = np.floor(pos[seen] / self.cell_m)
        reach = math.ceil((self.merge_m + self.cone_per_m * self.max_range) / self.cell_m)
        j, k = np.nonzero(np.abs(cells[:, None, :] - cells[None, :, :]).max(axis=2) <= reach)
        keys = seen[j[j < k]] * PAIR_KEY + seen[k[j < k]]  # ascending: seen is sorted
        at = np.searchsorted(self._pairs, keys)
        found = at < len(self._pairs)
        found[found] = self._pairs[at[found]] == keys[found]
        before = np.zeros(len(keys), np.int64)
        before[found] = self._pair_n[at[found]]
        n = np.minimum(before + 1, max(self.apart_frames, 1))
        self._pair_n[at[found]] = n[found]
        if not found.all():
            keys_all = np.concatenate([self._pairs, keys[~found]])
            order = np.argsort(keys_all, kind="stable")
            self._pairs = keys_all[order]
            self._pair_n = np.concatenate([self._pair_n, n[~found]])[order]
        for key in keys[(n >= self.apart_frames) & (before < n)].tolist():
            j, k = divmod(key, PAIR_KEY)
            self._apart[j].add(k)
            self._apart[k].add(j)

    def _merge_near(self, seen: np.ndarray, pos: np.ndarray) -> None:
        """Fold any other cone of the same colour closer than ``merge_m`` (plus both cones'
        range allowance) into each cone of ``seen`` (a duplicate started by a far, badly ranged
        observation), unless the two were matched in this frame or kept apart by
        :meth:`_note_apart`: then each is a cone of its own. The absorbed cone keeps no
        observations. The cones of ``seen`` take their turns in index order. ``pos``: the cones'
        positions (N,2)."""
        if not len(seen):
            return
        # a fold needs the two within ``radius`` (which the grid's cell square holds whole)
        radius = self.merge_m + self.cone_per_m * self.max_range
        search = radius * (1 + 1e-9)  # rounding must not lose a cone at the limit
        ps = pos[seen]
        unseen = self._wsum[: self._n] > 0
        unseen[seen] = False
        cones = np.flatnonzero(unseen)
        pc = pos[cones]
        box = np.all((pc >= ps.min(axis=0) - search) & (pc <= ps.max(axis=0) + search), axis=1)
        cones, pc = cones[box], pc[box]
        if not len(cones):
            return
        near = cKDTree(pc).query_ball_point(ps, search)
        j = np.repeat(seen, [len(n) for n in near])
        k = cones[np.concatenate(near).astype(np.int64)]
        limit = self.merge_m + self.cone_per_m * np.maximum(self._dmin[j], self._dmin[k])
        fold = (np.hypot(*(pos[k] - pos[j]).T) <= limit) & self._same_colors(j, k)
        if not fold.any():
            return
        cells = math.ceil(radius / self.cell_m)
        for jj in np.unique(j[fold]).tolist():
            if any(kk not in self._apart[jj] for kk in k[fold & (j == jj)].tolist()):
                self._fold_into(jj, pos, cells, unseen)

    def _fold_into(self, j: int, pos: np.ndarray, cells: int, unseen: np.ndarray) -> None:
        """:meth:`_merge_near` for cone ``j``: its unseen neighbours (mask ``unseen`` (N,)) in
        grid order (cell by cell, as the hash grid listed them), each tested against ``j`` as it
        is after the folds before it. ``pos``: the cones' positions (N,2) before the folds."""
        p = pos[j]
        cand = np.flatnonzero(unseen & (self._wsum[: self._n] > 0))  # not folded already
        cand = cand[self._within_cells(pos[cand], p, cells)]
        cp = np.floor(pos[cand] / self.cell_m)
        cand = cand[np.lexsort((cand, cp[:, 1], cp[:, 0]))]
        pk, dk = pos[cand], self._dmin[cand]
        known = self._votes[cand, : ConeColor.UNKNOWN]
        k_any, k_arg = known.any(axis=1), known.argmax(axis=1)
        start = 0
        while start < len(cand):
            vj = self._votes[j, : ConeColor.UNKNOWN]
            limit = self.merge_m + self.cone_per_m * np.maximum(self._dmin[j], dk[start:])
            fits = ((np.hypot(*(pk[start:] - p).T) <= limit)
                    & (~vj.any() | ~k_any[start:] | (k_arg[start:] == vj.argmax())))
            hit = next((start + n for n in np.flatnonzero(fits).tolist()
                        if int(cand[start + n]) not in self._apart[j]), None)
            if hit is None:
                return
            k, start = int(cand[hit]), hit + 1
            self._obs[j] = np.vstack([self._obs[j], self._obs[k]])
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

    def _remove(self, k: int) -> None:
        """Take cone ``k`` out of the map (it keeps its index, with no observations)."""
        self._obs[k], self._votes[k], self._wsum[k], self._wxy[k] = NO_OBS, 0, 0.0, 0.0
        for other in self._apart.pop(k, set()):
            self._apart[other].discard(k)
        self._dead.append(k)

    def _same_colors(self, j: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Whether the colour votes of cones ``j`` and ``k`` (pairwise) agree (UNKNOWN agrees
        with anything)."""
        vj, vk = self._votes[j, : ConeColor.UNKNOWN], self._votes[k, : ConeColor.UNKNOWN]
        return ~vj.any(axis=1) | ~vk.any(axis=1) | (vj.argmax(axis=1) == vk.argmax(axis=1))

    def _refresh(self, j: int) -> None:
        """Recompute cone ``j``'s weighted mean from its stored observations (those it keeps:
        within the window, the ``max_looks`` nearest)."""
        a = self._obs[j]
        if self.near_window_m is not None:
            # the nearest distance only shrinks: a look outside the window never comes back in
            a = self._obs[j] = a[a[:, 0] <= a[:, 0].min() + self.near_window_m]
        if len(a) > self.max_looks:
            a = self._obs[j] = a[np.sort(np.argsort(a[:, 0], kind="stable")[: self.max_looks])]
        self._wsum[j] = a[:, 3].sum()
        self._wxy[j] = a[:, 3] @ a[:, 1:3]

    def _add_observation(self, j: int, look: np.ndarray) -> None:
        """Fold one observation (1,4: d, x, y, w) into cone ``j``: the weighted mean over its
        observations within ``near_window_m`` of the nearest one (all observations when None),
        at most its ``max_looks`` nearest."""
        self._obs[j] = np.concatenate([self._obs[j], look])
        if self.near_window_m is None and len(self._obs[j]) <= self.max_looks:
            self._wsum[j] += look[0, 3]
            self._wxy[j] += look[0, 3] * look[0, 1:3]
        else:
            self._refresh(j)

    def _new(self) -> int:
        if self._n == len(self._wsum):
            grow = min(len(self._wsum), self.max_cones - self._n)
            self._wsum = np.concatenate([self._wsum, np.zeros(grow)])
            self._wxy = np.concatenate([self._wxy, np.zeros((grow, 2))])
            self._votes = np.concatenate([self._votes, np.zeros((grow, N_CLASSES), np.int64)])
            self._dmin = np.concatenate([self._dmin, np.full(grow, np.inf)])
            self._miss = np.concatenate([self._miss, np.zeros(grow, np.int64)])
        self._obs.append(NO_OBS)
        self._n += 1
        return self._n - 1
