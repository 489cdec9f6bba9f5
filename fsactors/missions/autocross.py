"""Autocross: one lap of an unknown track, then a full stop after the finish line."""

from dataclasses import dataclass

from fsactors.messages import Ami, MapAwareness
from fsactors.missions.base import Mission


@dataclass(frozen=True)
class Autocross(Mission):
    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        return aw is not None and aw.laps_completed >= self.laps


MISSION = Autocross("autocross", Ami.AUTOCROSS, laps=1)
