"""The AS state machine of FS Rules T14.8 and the ADS-DV VCU, as a pure core (no I/O, no Ray).

The master node feeds :meth:`AsStateMachine.update` what it knows (an :class:`AsInputs`) on its
own clock (seconds); the machine returns the transitions it took and exposes the state, the
DRIVING sub-state, whether motion is allowed, whether the AI must request the E-stop and the
MISSION_STATUS to send. Built on ``transitions``' :class:`HierarchicalMachine`: DRIVING has the
children ``waiting`` (first ``r2d_hold_s``, R2D siren), ``running`` and ``stopping`` (mission
complete, not yet at standstill).

Rules (``reference/ads-dv/README.md`` §2.5, §3; DESIGN.md §5), in evaluation order each update:

1. To EMERGENCY (first cause wins, kept in :attr:`AsStateMachine.emergency_cause`, its text in
   :attr:`AsStateMachine.emergency_reason`; :class:`~fsactors.causes.EmergencyCause`):

   * ``res_estop``: RES E-stop / SDC open, from READY, DRIVING or FINISHED;
   * in DRIVING only: ``asms_off``, ``ts_inactive``, ``go_off`` (Go level dropped),
     ``critical_failure`` (from the supervisor);
   * ``vcu_mismatch:EMERGENCY``: the VCU reports EMERGENCY while we are not in EMERGENCY (we
     follow it at once, from any state);
   * in DRIVING: ``ebs_unavailable`` (EBS not armed; ranked after the VCU's EMERGENCY, in which
     the EBS reads as triggered);
   * ``vcu_mismatch:<STATE>``: the VCU reports DRIVING while we are not ready to
     drive (OFF, or READY with nodes not ready or a critical failure: at once); any other
     disagreement that matters (DRIVING while the VCU reports another state; READY or FINISHED
     while the VCU reports DRIVING) lasting longer than ``vcu_mismatch_s``.

2. Progress: OFF → READY (mission selected, ASMS on, TS active, EBS armed, all nodes ready, no
   RES E-stop);
   READY → OFF and FINISHED → OFF (ASMS off); READY → DRIVING on a Go *rising edge* at least
   ``ready_hold_s`` after entering READY, with all nodes ready and no critical failure (any other
   Go edge in READY is ignored and counted in :attr:`counters`: ``go_early``,
   ``go_not_ready``); DRIVING.waiting → running after ``r2d_hold_s``; running → stopping
   when the mission is complete; DRIVING → FINISHED when the mission is complete AND at
   standstill; EMERGENCY → OFF after ``ebs_hold_s`` with ASMS off (and the VCU, when known, no
   longer in EMERGENCY).

Transitions chain within one update until the state settles (e.g. waiting → running → stopping).

Choices where the rules leave room:

* A critical failure in OFF/READY does not cause EMERGENCY (the runtime restarts the node). READY
  is kept when ``all_nodes_ready`` drops (the VCU decides READY), but Go is not accepted then. If
  the VCU enters DRIVING on that Go anyway, that is a ``vcu_mismatch:DRIVING`` fault.
* We enter READY on our own conditions, without waiting for the VCU, which only enters READY
  once it sees our SELECTED: our READY timer therefore never starts after the VCU's, so a Go the
  VCU accepts after its 5 s is never too early for us.
* Rejoining: entering READY while the VCU already reports READY (the master restarted in
  Ready) cannot know how long the car has been ready; the VCU enforces its own 5 s before it
  accepts Go, so our hold counts as elapsed (else the VCU's Go would become a mismatch).
* ``mission_status`` in EMERGENCY is NOT_SELECTED (the mission is aborted).

Times are seconds on the caller's clock, which must not run backwards. Hold comparisons allow
``1e-9`` s of float slack ("≥ 5 s" holds for a stepped clock that lands on 5 s exactly).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from transitions.extensions import HierarchicalMachine

from fsactors.messages import AsState, MissionStatusCode
from fsactors.causes import EmergencyCause

_EPS = 1e-9  # float slack for time comparisons on a stepped clock
_MAX_CHAIN = 8  # transitions per update; the longest legal chain is 3

_STATES = [
    "off",
    "ready",
    {"name": "driving", "children": ["waiting", "running", "stopping"], "initial": "waiting"},
    "finished",
    "emergency",
]
_DRIVING = ["driving_waiting", "driving_running", "driving_stopping"]
_TOP = {"off": AsState.OFF, "ready": AsState.READY, "driving": AsState.DRIVING,
        "finished": AsState.FINISHED, "emergency": AsState.EMERGENCY}


@dataclass(frozen=True)
class AsInputs:
    """What the master knows at time ``now``; every flag is a plain bool (numpy bools accepted).

    ``vcu_as_state`` is the VCU's reported AS_STATE (an :class:`AsState` or its integer value), or
    None while unknown (no VCU checks are made then).
    """

    mission_selected: bool  # AMI mission chosen (VCU AMI_STATE != 0) and matches ours
    asms_on: bool
    ts_active: bool  # TSMS on / tractive system active
    ebs_armed: bool
    go: bool  # RES Go signal level (VCU GO_SIGNAL); its rising edge matters
    res_estop: bool  # RES E-stop / SDC opened
    mission_complete: bool  # the mission's completion rule says done
    standstill: bool  # all wheels < 10 rpm
    critical_failure: bool  # supervisor: actor death, missed heartbeat, stale input, NaN, ...
    all_nodes_ready: bool  # supervisor: every node configured and healthy
    vcu_as_state: AsState | None = None

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "vcu_as_state":
                if v is not None:
                    try:
                        object.__setattr__(self, f.name, AsState(v))
                    except ValueError:
                        raise ValueError(f"AsInputs.vcu_as_state: unknown AS state {v!r}") from None
            elif isinstance(v, np.bool_):
                object.__setattr__(self, f.name, bool(v))
            elif not isinstance(v, bool):
                raise TypeError(f"AsInputs.{f.name} must be a bool, got {v!r}")


class AsStateMachine:
    """FS T14.8 / ADS-DV AS state machine; see the module docstring for the rules."""

    def __init__(self, ready_hold_s: float = 5.0, r2d_hold_s: float = 3.0,
                 ebs_hold_s: float = 15.0, vcu_mismatch_s: float = 0.1):
        for name, v in (("ready_hold_s", ready_hold_s), ("r2d_hold_s", r2d_hold_s),
                        ("ebs_hold_s", ebs_hold_s), ("vcu_mismatch_s", vcu_mismatch_s)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"AsStateMachine: {name} must be finite and >= 0, got {v!r}")
        self.ready_hold_s = float(ready_hold_s)
        self.r2d_hold_s = float(r2d_hold_s)
        self.ebs_hold_s = float(ebs_hold_s)
        self.vcu_mismatch_s = float(vcu_mismatch_s)
        self.entered_at: float = math.nan  # set to the first update's time for the initial OFF
        self.emergency_cause: EmergencyCause | None = None
        self.emergency_reason: str = ""  # its text
        self.counters: dict[str, int] = {"go_early": 0, "go_not_ready": 0}
        self.fsm_state: str = "off"  # the HierarchicalMachine's state, e.g. "driving_running"
        self._inp: AsInputs | None = None
        self._now = -math.inf
        self._go_prev: bool | None = None  # None before the first update: no edge yet
        self._go_edge = False
        self._mismatch_since: float | None = None
        self._machine = HierarchicalMachine(
            model=self, states=_STATES, initial="off", auto_transitions=False,
            model_attribute="fsm_state")
        self._add_transitions()

    # --- wiring ----------------------------------------------------------------------------------

    def _add_transitions(self) -> None:
        """One trigger, ``evaluate``. Transitions are declared per leaf state and tried in the
        order added, so every cause of EMERGENCY outranks the nominal progress."""
        add = self._machine.add_transition
        for source, guard, reason in [
            (["ready", *_DRIVING, "finished"], "_res_estop", EmergencyCause.RES_ESTOP),
            (_DRIVING, "_asms_off", EmergencyCause.ASMS_OFF),
            (_DRIVING, "_ts_inactive", EmergencyCause.TS_INACTIVE),
            (_DRIVING, "_go_off", EmergencyCause.GO_OFF),
            (_DRIVING, "_critical_failure", EmergencyCause.CRITICAL_FAILURE),
            (["off", "ready", *_DRIVING, "finished"], "_vcu_in_emergency", EmergencyCause.VCU_MISMATCH),
            # after: EBS triggered by the VCU
            (_DRIVING, "_ebs_unavailable", EmergencyCause.EBS_UNAVAILABLE),
            (["off", "ready"], "_vcu_drives_unready", EmergencyCause.VCU_MISMATCH),
            (["ready", *_DRIVING, "finished"], "_vcu_mismatch_timed_out", EmergencyCause.VCU_MISMATCH),
        ]:
            add("evaluate", source, "emergency", conditions=guard,
                before=partial(self._set_reason, reason))
        add("evaluate", "off", "ready", conditions=["_selected", "_asms_on", "_ts_active",
                                                    "_ebs_armed", "_nodes_ready"],
            unless="_res_estop")
        add("evaluate", ["ready", "finished"], "off", unless="_asms_on")
        add("evaluate", "ready", "driving",
            conditions=["_go_edge_now", "_ready_hold_elapsed", "_nodes_ready"],
            unless="_critical_failure", after="_consume_go")
        add("evaluate", "ready", None, conditions="_go_edge_now", unless="_ready_hold_elapsed",
            after=partial(self._ignore_go, "go_early"))
        add("evaluate", "ready", None, conditions="_go_edge_now",
            after=partial(self._ignore_go, "go_not_ready"))
        add("evaluate", "driving_waiting", "driving_running", conditions="_r2d_hold_elapsed")
        add("evaluate", "driving_running", "driving_stopping", conditions="_complete")
        add("evaluate", "driving_stopping", "finished", conditions=["_complete", "_standstill"])
        add("evaluate", "emergency", "off", conditions="_ebs_hold_elapsed",
            unless=["_asms_on", "_vcu_in_emergency"])

    # --- public API ------------------------------------------------------------------------------

    @property
    def state(self) -> AsState:
        return _TOP[self.fsm_state.split("_", 1)[0]]

    @property
    def substate(self) -> str:
        """In DRIVING: ``"waiting"``, ``"running"`` or ``"stopping"``; ``""`` elsewhere."""
        parts = self.fsm_state.split("_", 1)
        return parts[1] if len(parts) == 2 else ""

    def update(self, now: float, inp: AsInputs) -> list[str]:
        """Evaluate the rules at ``now`` (s) with ``inp``; returns the transitions taken, as
        ``"<from>-><to>"`` with lower-case state names (``"off->ready"``, ``"ready->driving"``)
        or DRIVING sub-state names (``"waiting->running"``).

        Raises ValueError for a non-finite ``now`` or one earlier than the previous update, and
        TypeError if ``inp`` is not an :class:`AsInputs`.
        """
        if not isinstance(inp, AsInputs):
            raise TypeError(f"AsStateMachine.update: expected AsInputs, got {type(inp).__name__}")
        now = float(now)
        if not math.isfinite(now):
            raise ValueError(f"AsStateMachine.update: non-finite time {now!r}")
        if now < self._now:
            raise ValueError(f"AsStateMachine.update: time went backwards ({now} < {self._now})")
        if math.isnan(self.entered_at):
            self.entered_at = now
        self._now, self._inp = now, inp
        self._go_edge = inp.go and self._go_prev is False
        self._go_prev = inp.go
        self._track_vcu()
        taken: list[str] = []
        for _ in range(_MAX_CHAIN):
            before = self.fsm_state
            self.evaluate()
            if self.fsm_state == before:
                break
            taken.append(self._label(before, self.fsm_state))
            if self.state is not _TOP[before.split("_", 1)[0]]:
                self.entered_at = now
                if self.state is AsState.READY and inp.vcu_as_state is AsState.READY:
                    self.entered_at = now - self.ready_hold_s  # rejoining (see the module doc)
                self._mismatch_since = None
                if self.state is not AsState.EMERGENCY:
                    self.emergency_cause, self.emergency_reason = None, ""
            self._track_vcu()
        return taken

    def motion_allowed(self, now: float) -> bool:
        """True only in DRIVING and at least ``r2d_hold_s`` after entering it."""
        return (self.state is AsState.DRIVING
                and now - self.entered_at >= self.r2d_hold_s - _EPS)

    def request_estop(self) -> bool:
        """True while the AI must request the E-stop: EMERGENCY caused on the AI side (a critical
        failure in DRIVING, or a disagreement with the VCU)."""
        return (self.state is AsState.EMERGENCY
                and self.emergency_cause is not None and self.emergency_cause.ai_side)

    def mission_status(self) -> MissionStatusCode:
        """MISSION_STATUS to send: SELECTED in OFF/READY when the mission is selected and every
        node is ready (NOT_SELECTED otherwise), RUNNING in DRIVING, FINISHED in FINISHED,
        NOT_SELECTED in EMERGENCY."""
        st, inp = self.state, self._inp
        if st is AsState.DRIVING:
            return MissionStatusCode.RUNNING
        if st is AsState.FINISHED:
            return MissionStatusCode.FINISHED
        if (st in (AsState.OFF, AsState.READY) and inp is not None
                and inp.mission_selected and inp.all_nodes_ready):
            return MissionStatusCode.SELECTED
        return MissionStatusCode.NOT_SELECTED

    # --- bookkeeping -----------------------------------------------------------------------------

    @staticmethod
    def _label(before: str, after: str) -> str:
        top_b, _, sub_b = before.partition("_")
        top_a, _, sub_a = after.partition("_")
        return f"{sub_b}->{sub_a}" if top_a == top_b else f"{top_b}->{top_a}"

    def _set_reason(self, cause: EmergencyCause) -> None:
        self.emergency_cause = cause
        self.emergency_reason = (EmergencyCause.vcu_mismatch(self._inp.vcu_as_state)
                                 if cause is EmergencyCause.VCU_MISMATCH else cause.text())

    def _consume_go(self) -> None:
        self._go_edge = False

    def _ignore_go(self, counter: str) -> None:
        self.counters[counter] += 1
        self._go_edge = False

    def _vcu_disagrees(self) -> bool:
        """A disagreement with the VCU that becomes a fault after ``vcu_mismatch_s``."""
        vcu = self._inp.vcu_as_state
        if vcu is None:
            return False
        if self.state is AsState.DRIVING:
            return vcu is not AsState.DRIVING
        return self.state in (AsState.READY, AsState.FINISHED) and vcu is AsState.DRIVING

    def _track_vcu(self) -> None:
        if not self._vcu_disagrees():
            self._mismatch_since = None
        elif self._mismatch_since is None:
            self._mismatch_since = self._now

    # --- guards ----------------------------------------------------------------------------------

    def _selected(self) -> bool:
        return self._inp.mission_selected

    def _asms_on(self) -> bool:
        return self._inp.asms_on

    def _ts_active(self) -> bool:
        return self._inp.ts_active

    def _ebs_armed(self) -> bool:
        return self._inp.ebs_armed

    def _nodes_ready(self) -> bool:
        return self._inp.all_nodes_ready

    def _complete(self) -> bool:
        return self._inp.mission_complete

    def _standstill(self) -> bool:
        return self._inp.standstill

    def _critical_failure(self) -> bool:
        return self._inp.critical_failure

    def _res_estop(self) -> bool:
        return self._inp.res_estop

    def _asms_off(self) -> bool:
        return not self._inp.asms_on

    def _ts_inactive(self) -> bool:
        return not self._inp.ts_active

    def _ebs_unavailable(self) -> bool:
        return not self._inp.ebs_armed

    def _go_off(self) -> bool:
        return not self._inp.go

    def _go_edge_now(self) -> bool:
        return self._go_edge

    def _held(self, hold_s: float) -> bool:
        return self._now - self.entered_at >= hold_s - _EPS

    def _ready_hold_elapsed(self) -> bool:
        return self._held(self.ready_hold_s)

    def _r2d_hold_elapsed(self) -> bool:
        return self._held(self.r2d_hold_s)

    def _ebs_hold_elapsed(self) -> bool:
        return self._held(self.ebs_hold_s)

    def _vcu_in_emergency(self) -> bool:
        return self._inp.vcu_as_state is AsState.EMERGENCY

    def _vcu_drives_unready(self) -> bool:
        """The VCU reports DRIVING while we cannot drive (OFF, or nodes not ready / failed)."""
        inp = self._inp
        return inp.vcu_as_state is AsState.DRIVING and (
            self.state is AsState.OFF or not inp.all_nodes_ready or inp.critical_failure)

    def _vcu_mismatch_timed_out(self) -> bool:
        return (self._mismatch_since is not None
                and self._now - self._mismatch_since > self.vcu_mismatch_s)
