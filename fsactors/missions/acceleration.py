"""Acceleration: 75 m from a standing start, then stop inside the exit lane."""

from dataclasses import dataclass

from fsactors.messages import Ami, MapAwareness
from fsactors.missions.base import Mission


@dataclass(frozen=True)
class Acceleration(Mission):
    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        return aw is not None and aw.finish_reached


MISSION = Acceleration("acceleration", Ami.ACCELERATION, laps=1)
