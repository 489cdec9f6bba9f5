"""Skidpad: right circle twice (second timed), left twice (second timed), exit and stop."""

from dataclasses import dataclass

from fsactors.messages import Ami, MapAwareness
from fsactors.missions.base import Mission

SEQUENCE = ("right", "right", "left", "left")


@dataclass(frozen=True)
class Skidpad(Mission):
    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        return aw is not None and (aw.finish_reached or aw.laps_completed >= self.laps
                                   and aw.skidpad_circle == "exit")


MISSION = Skidpad("skidpad", Ami.SKIDPAD, laps=4)
