"""IOU tracker (Bochinski, Eiselein, Sikora, AVSS 2017), online.

Each frame: detections below ``score_min`` (σ_l) are ignored; every active track is continued by
the unmatched detection of highest IoU with its last box if that IoU ≥ ``iou_min`` (σ_IOU),
assigning pairs greedily from the highest IoU down; unmatched detections start new tracks;
unmatched tracks end. Extensions: a track may survive ``max_missed`` frames without a match
(cones are static: a far cone the detector misses for a few frames keeps its identity); with
``predict``, a track is matched against its last box moved by its per-frame box change (constant
velocity in the image, a running average), because from a moving car near cones shift by half
their width per frame at 30 fps; and IoUs are computed on boxes grown by ``pad_px`` on each side,
so the one-pixel jitter of a far cone's 5-px box does not end its track (``predict=False,
pad_px=0, max_missed=0``: the original tracker). A track's class is the majority vote of its
detections' classes; it is ``confirmed`` once it has ``min_hits`` detections and reached
``score_confirm`` (σ_h) once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fsactors.perception.yolo import box_iou


@dataclass
class Track:
    id: int
    box: np.ndarray
    votes: np.ndarray  # per-class vote counts
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(4))  # box change per frame
    hits: int = 1
    missed: int = 0
    max_score: float = 0.0

    @property
    def cls(self) -> int:
        return int(np.argmax(self.votes))


@dataclass
class TrackerOutput:
    """Per input detection (N,): track id (-1 if ignored), the track's class, confirmed flag."""

    ids: np.ndarray
    classes: np.ndarray
    confirmed: np.ndarray


@dataclass
class IouTracker:
    iou_min: float = 0.3
    score_min: float = 0.3
    score_confirm: float = 0.5
    min_hits: int = 2
    max_missed: int = 10
    predict: bool = True
    velocity_smoothing: float = 0.5  # weight of the previous velocity in its running average
    pad_px: float = 4.0  # boxes are grown by this margin (px, each side) for the IoU
    num_classes: int = 5
    tracks: list[Track] = field(default_factory=list)
    next_id: int = 1

    def reset(self) -> None:
        self.tracks, self.next_id = [], 1

    def update(self, boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray) -> TrackerOutput:
        """Advance one frame with detections boxes (N,4 px), scores (N,), classes (N,)."""
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        scores = np.asarray(scores, float).reshape(-1)
        classes = np.asarray(classes, np.int64).reshape(-1)
        n = len(boxes)
        if not (len(scores) == len(classes) == n):
            raise ValueError(f"{n} boxes, {len(scores)} scores, {len(classes)} classes")
        valid = np.isfinite(boxes).all(axis=1) & np.isfinite(scores) & (scores >= self.score_min) \
            & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1]) \
            & (classes >= 0) & (classes < self.num_classes)
        ids = np.full(n, -1, np.int64)
        det_idx = np.flatnonzero(valid)
        matched_tracks: set[int] = set()
        if self.tracks and det_idx.size:
            ahead = np.array([t.box + (t.missed + 1) * t.velocity * self.predict
                              for t in self.tracks])
            pad = np.array([-1.0, -1.0, 1.0, 1.0]) * self.pad_px
            iou = box_iou(ahead + pad, boxes[det_idx] + pad)
            ti, di = np.nonzero(iou >= self.iou_min)
            used_d: set[int] = set()
            for k in np.argsort(-iou[ti, di], kind="stable"):
                t, d = int(ti[k]), int(det_idx[di[k]])
                if t in matched_tracks or d in used_d:
                    continue
                matched_tracks.add(t), used_d.add(d)
                tr = self.tracks[t]
                step = (boxes[d] - tr.box) / (tr.missed + 1)
                a = self.velocity_smoothing if tr.hits > 1 else 0.0
                tr.velocity = a * tr.velocity + (1.0 - a) * step
                tr.box, tr.hits, tr.missed = boxes[d].copy(), tr.hits + 1, 0
                tr.votes[classes[d]] += 1
                tr.max_score = max(tr.max_score, float(scores[d]))
                ids[d] = tr.id
        survivors = []
        for k, tr in enumerate(self.tracks):
            if k not in matched_tracks:
                tr.missed += 1
                if tr.missed > self.max_missed:
                    continue
            survivors.append(tr)
        self.tracks = survivors
        for d in det_idx:
            if ids[d] < 0:
                votes = np.zeros(self.num_classes, np.int64)
                votes[classes[d]] = 1
                self.tracks.append(Track(self.next_id, boxes[d].copy(), votes,
                                         max_score=float(scores[d])))
                ids[d] = self.next_id
                self.next_id += 1
        by_id = {t.id: t for t in self.tracks}
        out_cls = classes.copy()
        confirmed = np.zeros(n, bool)
        for d in det_idx:
            t = by_id[int(ids[d])]
            out_cls[d] = t.cls
            confirmed[d] = t.hits >= self.min_hits and t.max_score >= self.score_confirm
        return TrackerOutput(ids, out_cls, confirmed)
