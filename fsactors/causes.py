"""The safety chain's causes, typed: why a node failed (the supervisor), why the AS went to AS
Emergency (the state machine), why the CAN gateway requested the E-stop on its own. Vocabulary
beside :mod:`fsactors.messages`, so nodes, cores and the report all speak it.

Each cause builds the text that travels in messages and reports (``HealthReport.reasons``,
``EmergencyRequest.reason``, ``report.json``'s ``emergency_reason``), and :meth:`of` finds the
cause a text was built from, so code matches on the enum, never on string prefixes.
"""

from __future__ import annotations

import enum

from fsactors.messages import AsState


class _Cause(enum.Enum):
    """A cause whose text is its label, then (for those that carry one) ``sep`` and a detail."""

    def __init__(self, label: str, sep: str | None = None):
        self.label, self.sep = label, sep

    def text(self, detail: str = "") -> str:
        return self.label if self.sep is None else f"{self.label}{self.sep}{detail}"

    @classmethod
    def of(cls, text: str) -> "_Cause | None":
        """The cause ``text`` was built from (its longest matching label), or None."""
        found = None
        for c in cls:
            if (text == c.label if c.sep is None else text.startswith(c.label + c.sep)) and (
                    found is None or len(c.label) > len(found.label)):
                found = c
        return found


class NodeFailure(_Cause):
    """Why the supervisor marks a node ``fail`` (the text after ``"<node>: "`` in
    ``HealthReport.reasons``)."""

    NO_HEARTBEAT = ("no heartbeat",)
    MISSED_HEARTBEAT = ("missed heartbeat", " ")  # detail: "(<age> ms)"
    NAN_OUTPUT = ("NaN output", ": ")  # detail: the node's last error
    STALE_INPUT = ("stale input", " ")  # detail: the inputs, comma-separated
    ERROR = ("error", ": ")  # detail: the node's last error


class EmergencyCause(_Cause):
    """Why the AS state machine went to AS Emergency (the first cause wins)."""

    RES_ESTOP = ("res_estop",)
    ASMS_OFF = ("asms_off",)
    TS_INACTIVE = ("ts_inactive",)
    GO_OFF = ("go_off",)
    CRITICAL_FAILURE = ("critical_failure",)  # the supervisor's, in AS Driving
    EBS_UNAVAILABLE = ("ebs_unavailable",)
    VCU_MISMATCH = ("vcu_mismatch", ":")  # detail: the VCU's AS state

    @property
    def ai_side(self) -> bool:
        """Caused on the AI's side: the AI then requests the E-stop itself."""
        return self in (EmergencyCause.CRITICAL_FAILURE, EmergencyCause.VCU_MISMATCH)

    @staticmethod
    def vcu_mismatch(vcu_state: AsState) -> str:
        return EmergencyCause.VCU_MISMATCH.text(vcu_state.name)


class GatewayEstop(_Cause):
    """Why the CAN gateway requested the E-stop by itself (its watchdog, its encoder)."""

    COMMAND_TIMEOUT = ("command timeout",)
    MASTER_LOST = ("master heartbeat lost",)
    BUS_DOWN = ("CAN bus down",)
    VCU_LINK_LOST = ("VCU link lost",)
    NOT_ENCODABLE = ("frame not encodable", ": ")  # detail: the encoder's error


def emergency_reason(cause_text: str, failures: tuple[str, ...] = ()) -> str:
    """The master's ``EmergencyRequest.reason``: the cause's text, then the supervisor's
    ``"<node>: <failure>"`` reasons (``HealthReport.reasons``)."""
    return cause_text + (": " + "; ".join(failures) if failures else "")


def parse_emergency_reason(text: str) -> tuple[EmergencyCause | None,
                                               tuple[tuple[str, NodeFailure | None], ...]]:
    """The cause and the (node, failure) pairs an :func:`emergency_reason` text was built from."""
    head, _, rest = text.partition(": ")
    failures = []
    for item in filter(None, rest.split("; ")):
        node, _, why = item.partition(": ")
        failures.append((node, NodeFailure.of(why)))
    return EmergencyCause.of(head), tuple(failures)
