"""What a mission is: its AMI, its completion rule, the nodes it needs, when a run of it is over
and when a failed node may be restarted. Its limits (the planner's speed cap, the run's time
limit ``max_sim_time_s``) are in its graph file."""

from __future__ import annotations

from dataclasses import dataclass, field

from fsactors.messages import Ami, AsState, MapAwareness


@dataclass(frozen=True)
class Mission:
    """A FS mission. ``complete`` is the mission-geometry part of "finished" (the AS state machine
    adds standstill); ``expected_final`` is the AS state a correct run ends in."""

    name: str
    ami: Ami
    laps: int = 0
    expected_final: AsState = AsState.FINISHED
    needs: tuple[str, ...] = ("ekf", "mapper", "awareness", "planner", "controller")
    # AS states in which a failed actor may be restarted: before AS Driving, never after
    restart_in: frozenset[AsState] = field(default=frozenset({AsState.OFF, AsState.READY}))
    standstill_s: float = 1.0  # s at rest in AS Emergency before the run is over

    def may_restart(self, as_state: AsState) -> bool:
        """Whether a failed actor may be restarted while the master is in ``as_state``."""
        return as_state in self.restart_in

    def run_end(self) -> RunEnd:
        """The rule that ends a run of this mission (one per run: it keeps time)."""
        return RunEnd(self.standstill_s)

    def complete(self, aw: MapAwareness | None, running_s: float) -> bool:
        """True once the mission's driving is done (``running_s``: seconds since motion was
        allowed in AS Driving)."""
        raise NotImplementedError


class RunEnd:
    """When a run is over, from what the car reports: the VCU's AS state (the master's only
    while the VCU has reported none) reached AS Finished; or AS Emergency (the master's or the
    VCU's) with the car at rest for ``standstill_s``; or the ASMS switched off (the team took
    the car out of autonomous mode); or the referee's DNF."""

    def __init__(self, standstill_s: float):
        self.standstill_s = standstill_s
        self.stopped_since: float | None = None  # run s the car first stood in AS Emergency

    def __call__(self, t: float, as_state: AsState, vcu_state: AsState | None,
                 vcu_emergency: bool, speed: float | None, dnf: bool,
                 asms_off: bool = False) -> bool:
        """``t`` run s; ``speed`` m/s of the car (None: not known); ``dnf`` the referee's;
        ``asms_off``: the VCU reports the ASMS off after it had been on."""
        if dnf or asms_off:
            return True
        if vcu_state is AsState.FINISHED or (vcu_state is None and as_state is AsState.FINISHED):
            return True  # the car's own AS state decides (it lags the master by a frame)
        if as_state is AsState.EMERGENCY or vcu_emergency:
            if speed is None or speed < 0.01:
                if self.stopped_since is None:
                    self.stopped_since = t
                return t - self.stopped_since > self.standstill_s
            self.stopped_since = None  # rolling again: the standstill starts over
        return False
