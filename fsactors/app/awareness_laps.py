"""Laps as the car itself counts them (map awareness), for a run without a referee: a lap ends
where the awareness's lap count goes up; it starts where the previous one ended, the first one
where the awareness first placed the car on a counted lap (skidpad: the first crossing of the
central line; acceleration: the start line) or, for a lap count that starts with the motion
(autocross, trackdrive), where the car first moved. ``timed`` is the lap kind the awareness
reported while the lap was driven."""

from __future__ import annotations

from typing import Any

from fsactors.messages import MapAwareness

MOVING_MPS = 0.5  # speed (m/s, the car's estimate) from which it counts as moving


class AwarenessLaps:
    """Feed it the awareness messages and the car's speed estimates, in stamp order."""

    def __init__(self) -> None:
        self.moved_t: float | None = None  # run s the car first moved
        self._count = 0
        self._start_t: float | None = None  # run s the lap in progress started
        self._timed = False  # the lap in progress, as the awareness calls it
        self._laps: list[dict[str, Any]] = []

    def on_speed(self, stamp: float, v: float) -> None:
        if self.moved_t is None and v >= MOVING_MPS:
            self.moved_t = stamp

    def on_awareness(self, msg: MapAwareness) -> None:
        if not self._count and not msg.central_crossings and msg.lap_kind != "timed":
            self._start_t = None  # (again) before the first counted lap: a layout moved the line
        if self._start_t is None and msg.laps_completed == self._count and (
                msg.central_crossings >= 1 or msg.lap_kind == "timed"):
            self._start_t = msg.stamp  # on the first counted lap
        while msg.laps_completed > self._count:
            self._count += 1
            start = self._start_t if self._start_t is not None else self.moved_t
            self._laps.append({"index": self._count,
                               "time_s": round(msg.stamp - start, 3) if start is not None else None,
                               "timed": self._timed, "end_s": round(msg.stamp, 3)})
            self._start_t = msg.stamp
        self._timed = msg.lap_kind == "timed"

    def laps(self) -> list[dict[str, Any]]:
        """One dict a completed lap: ``index``, ``time_s``, ``timed``, ``end_s`` (run s)."""
        return [dict(lap) for lap in self._laps]
