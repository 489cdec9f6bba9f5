"""Training data sources for the detector: synthetic renders (a refreshed pool) or a YOLO-format
dataset on disk such as FSOCO (``images/*.jpg|png`` with ``labels/*.txt`` lines
``class cx cy w h``, normalised to the image size)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from fsactors.perception.letterbox import Letterbox
from fsactors.perception.synthetic import NUM_CLASSES, SceneSampler

# FSOCO's YOLO exports list the classes in this order; map them onto ConeColor.
FSOCO_NAMES = ("blue_cone", "yellow_cone", "orange_cone", "large_orange_cone", "unknown_cone")


class SyntheticPool:
    """A pool of ``size`` rendered images; :meth:`refresh` replaces ``n`` random entries with new
    renders, so training sees fresh scenes at a bounded rendering cost."""

    def __init__(self, rng: np.random.Generator, size: int, input_wh: tuple[int, int]):
        self.rng = rng
        self.sampler = SceneSampler(rng, size=(input_wh[0], round(input_wh[0] * 9 / 16)),
                                    pad_to=input_wh)
        self.items = [self.sampler.sample() for _ in range(size)]

    def refresh(self, n: int) -> None:
        for _ in range(n):
            self.items[self.rng.integers(len(self.items))] = self.sampler.sample()

    def pick(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.items[self.rng.integers(len(self.items))]


class YoloFolder:
    """A YOLO-format dataset folder, letterboxed to the network input. Label lines with a class
    outside 0..4 or non-finite/degenerate boxes are skipped and counted in ``rejected``."""

    def __init__(self, root: str | Path, rng: np.random.Generator, input_wh: tuple[int, int]):
        root = Path(root)
        img_dir = root / "images" if (root / "images").is_dir() else root
        self.images = sorted(p for p in img_dir.rglob("*") if p.suffix.lower() in
                             (".jpg", ".jpeg", ".png", ".bmp"))
        if not self.images:
            raise FileNotFoundError(f"no images under {img_dir}")
        self.rng, self.input_wh, self.rejected = rng, input_wh, 0

    def _labels(self, img_path: Path) -> Path:
        parts = list(img_path.parts)
        if "images" in parts:
            parts[len(parts) - 1 - parts[::-1].index("images")] = "labels"
        return Path(*parts).with_suffix(".txt")

    def load(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        img = cv2.imread(str(self.images[i]))
        if img is None:
            raise ValueError(f"unreadable image {self.images[i]}")
        h, w = img.shape[:2]
        boxes, classes = [], []
        lab = self._labels(self.images[i])
        if lab.is_file():
            for line in lab.read_text().splitlines():
                try:
                    c, cx, cy, bw, bh = (float(v) for v in line.split()[:5])
                except ValueError:
                    self.rejected += 1
                    continue
                if not (c == int(c) and 0 <= c < NUM_CLASSES and np.isfinite([cx, cy, bw, bh]).all()
                        and bw > 0 and bh > 0):
                    self.rejected += 1
                    continue
                boxes.append([(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w,
                              (cy + bh / 2) * h])
                classes.append(int(c))
        lb = Letterbox.fit((w, h), self.input_wh)
        return (lb.apply(img), np.array(boxes, float).reshape(-1, 4) * lb.scale,
                np.array(classes, np.int64))

    def refresh(self, n: int) -> None:  # a folder does not change
        pass

    def pick(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.load(int(self.rng.integers(len(self.images))))
