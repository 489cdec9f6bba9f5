"""EBS test: a straight run at speed, the RES E-stop is pressed, the car stops on the EBS.
The run ends in AS Emergency, which is the expected outcome; it never completes by itself."""

from dataclasses import dataclass

from fsactors.messages import Ami, AsState, MapAwareness
from fsactors.missions.base import Mission


@dataclass(frozen=True)
class EbsTest(Mission):
    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        return False


MISSION = EbsTest("ebs_test", Ami.AUTONOMOUS_DEMO, laps=0,
                  expected_final=AsState.EMERGENCY)
