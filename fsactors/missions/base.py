"""What a mission is: its AMI, its completion rule, its limits and the nodes it needs."""

from __future__ import annotations

from dataclasses import dataclass

from fsactors.messages import Ami, AsState, MapAwareness


@dataclass(frozen=True)
class Mission:
    """A FS mission. ``complete`` is the mission-geometry part of "finished" (the AS state machine
    adds standstill); ``expected_final`` is the AS state a correct run ends in."""

    name: str
    ami: Ami
    laps: int = 0
    max_time_s: float = 300.0  # simulated seconds before the run is a DNF
    expected_final: AsState = AsState.FINISHED
    needs: tuple[str, ...] = ("ekf", "mapper", "awareness", "planner", "controller")

    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        """True once the mission's driving is done (``running_s``: seconds since motion was
        allowed in AS Driving)."""
        raise NotImplementedError
