"""Injected faults: what ``--fault NODE:KIND@...`` means, and the NaN outputs of the ``nan`` fault.

The host applies ``crash``, ``hang`` and ``nan`` itself at their time; ``gnss_dropout`` and
``can_burst`` last a while and are handed to the node (``Node.on_fault``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fsactors.messages import Message

HOST_FAULTS = ("crash", "hang", "nan")  # applied by the host at ``at_s``
NODE_FAULTS = ("gnss_dropout", "can_burst")  # last ``duration_s``, handed to ``Node.on_fault``
FAULT_SYNTAX = ("NODE:KIND@SECONDS or NODE:KIND@START+DURATION, "
                "e.g. ekf:crash@12, sim:gnss_dropout@10.5+2")


@dataclass(frozen=True)
class Fault:
    """An injected fault: ``kind`` at run time ``at_s``; a node fault lasts ``duration_s`` (s)."""

    node: str
    kind: str
    at_s: float
    duration_s: float | None = None

    @property
    def on_node(self) -> bool:
        """True for a fault the node itself applies (through ``Node.on_fault``)."""
        return self.duration_s is not None

    @classmethod
    def parse(cls, text: str) -> "Fault":
        """Parse ``NODE:KIND@SECONDS`` (crash | hang | nan) or ``NODE:KIND@START+DURATION``
        (gnss_dropout | can_burst); times in run-clock seconds."""
        try:
            node, rest = text.split(":", 1)
            kind, when = rest.split("@", 1)
            at, plus, dur = when.partition("+")
            fault = cls(node.strip(), kind.strip(), float(at), float(dur) if plus else None)
        except ValueError:
            raise ValueError(f"bad fault {text!r}: expected {FAULT_SYNTAX}") from None
        why = cls._problem(fault)
        if why:
            raise ValueError(f"bad fault {text!r}: {why}")
        return fault

    @staticmethod
    def _problem(f: "Fault") -> str:
        """What is wrong with a parsed fault ("" if nothing)."""
        if not f.node:
            return "no node before ':'"
        if f.kind in HOST_FAULTS and f.on_node:
            return f"{f.kind} takes no duration (NODE:KIND@SECONDS)"
        if f.kind in NODE_FAULTS and not f.on_node:
            return f"{f.kind} needs a duration (NODE:KIND@START+SECONDS)"
        if f.kind not in HOST_FAULTS + NODE_FAULTS:
            return f"kind must be one of {', '.join(HOST_FAULTS + NODE_FAULTS)}"
        if not (math.isfinite(f.at_s) and f.at_s >= 0):
            return "time must be >= 0"
        if f.on_node and not (math.isfinite(f.duration_s) and f.duration_s > 0):
            return "duration must be > 0"
        return ""


def nanify(msg: Message) -> Message:
    """The same message with every float field and float array set to NaN (fault injection)."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(msg):
        if f.name == "stamp":
            continue
        v = getattr(msg, f.name)
        if isinstance(v, float):
            changes[f.name] = float("nan")
        elif isinstance(v, np.ndarray) and v.dtype.kind == "f":
            changes[f.name] = np.full_like(v, np.nan)
    return dataclasses.replace(msg, **changes) if changes else msg
