"""Inspection: car on stands; steering sine sweep and a slow drivetrain spin, then brake the
wheels to rest and go to AS Finished (~25 s). No perception or planning is needed: the controller
plays :class:`fsactors.planning.missions.InspectionSequence`, whose length is ``DURATION_S``."""

from dataclasses import dataclass

from fsactors.messages import Ami, MapAwareness
from fsactors.missions.base import Mission

DURATION_S = 25.0  # sweep 12 s + spin 10 s + brake 3 s


@dataclass(frozen=True)
class Inspection(Mission):
    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        return running_s >= DURATION_S


MISSION = Inspection("inspection", Ami.STATIC_INSPECTION_A, laps=0,
                     needs=("controller",))
