"""Trackdrive: ten laps (the first one discovers the track), then a full stop."""

from dataclasses import dataclass

from fsactors.messages import Ami, MapAwareness
from fsactors.missions.base import Mission


@dataclass(frozen=True)
class Trackdrive(Mission):
    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        return aw is not None and aw.laps_completed >= self.laps


MISSION = Trackdrive("trackdrive", Ami.TRACKDRIVE, laps=10)
