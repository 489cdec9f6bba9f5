"""Garbage collection off the control path of a wall-clock loop.

After start-up :meth:`GcPacer.install` collects once, ``gc.freeze()``s what was built (never
scanned again, so a full collection stays short) and turns automatic collection off; the loop
then calls :meth:`GcPacer.idle` with the time left before its next deadline, and a collection
runs only there, of the generation the interpreter's thresholds ask for, and only when the idle
time is long enough (or the young generation has grown far past its threshold: memory must not
grow without bound). ``gc.callbacks`` time every collection, wherever it ran, for the report.
"""

from __future__ import annotations

import collections
import gc
import time
from typing import Any

MIN_IDLE_S = 0.002  # idle time that a young collection fits in with a wide margin
FORCE_FACTOR = 20  # young objects x threshold after which a collection runs in any case
PAUSES_KEPT = 10_000  # the latest pauses, for the percentiles


class GcPacer:
    """Collections in the idle part of one loop's periods; pauses measured."""

    def __init__(self, min_idle_s: float = MIN_IDLE_S):
        self.min_idle_s = min_idle_s
        self.thresholds = gc.get_threshold()
        self.installed = False
        self.pauses_s: collections.deque[float] = collections.deque(maxlen=PAUSES_KEPT)
        self.collections = 0
        self.pause_max_s = 0.0
        self.by_generation = [0, 0, 0]
        self.paced = 0  # collections run from idle()
        self.forced = 0  # of those, run with too little idle time (the young generation overflowed)
        self._t0: float | None = None
        self._in_idle = False
        self.outside = 0  # collections not run from idle() (someone called gc.collect)

    def install(self) -> None:
        """Collect, freeze what survives, and turn automatic collection off."""
        if self.installed:
            return
        gc.collect()
        gc.freeze()
        gc.disable()
        gc.callbacks.append(self._callback)
        self.installed = True

    def uninstall(self) -> None:
        """Automatic collection back on (the loop has ended)."""
        if not self.installed:
            return
        gc.callbacks.remove(self._callback)
        gc.enable()
        self.installed = False

    def idle(self, free_s: float) -> bool:
        """The loop has ``free_s`` before its next deadline: collect if a generation is due.
        True if it collected."""
        count = gc.get_count()
        t = self.thresholds
        if not self.installed or count[0] < t[0]:
            return False
        force = count[0] >= FORCE_FACTOR * t[0]
        if free_s < self.min_idle_s and not force:
            return False
        gen = 2 if count[2] >= t[2] else 1 if count[1] >= t[1] else 0
        self._in_idle = True
        try:
            gc.collect(gen)
        finally:
            self._in_idle = False
        self.paced += 1
        self.forced += free_s < self.min_idle_s
        return True

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        if self._t0 is None:
            return
        pause = time.perf_counter() - self._t0
        self._t0 = None
        self.pauses_s.append(pause)
        self.collections += 1
        self.pause_max_s = max(self.pause_max_s, pause)
        self.by_generation[info.get("generation", 0)] += 1
        if not self._in_idle:
            self.outside += 1

    def report(self) -> dict[str, Any]:
        p = sorted(self.pauses_s)

        def ms(q: float) -> float | None:
            return round(p[min(len(p) - 1, int(q * len(p)))] * 1e3, 3) if p else None

        return {"collections": self.collections, "by_generation": list(self.by_generation),
                "paced": self.paced, "forced": self.forced, "outside_idle": self.outside,
                "pause_p50_ms": ms(0.5), "pause_p99_ms": ms(0.99),
                "pause_max_ms": round(self.pause_max_s * 1e3, 3) if p else None,
                "frozen": gc.get_freeze_count()}
