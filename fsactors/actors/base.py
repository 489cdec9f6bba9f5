"""The node contract: what every dataflow node is, independent of how it is hosted.

A node is plain Python (no Ray import). The runtime hosts it, delivers its inputs and forwards
what it emits; a unit test can drive it directly::

    node = EkfNode("ekf", {"q_pos": 0.01})
    node.configure(NodeContext(seed=1))
    node.activate()
    node.on_input("imu", ImuSample(stamp=0.0), now=0.0)
    for port, msg in node.drain():
        ...
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from fsactors.messages import Lifecycle, Message
from fsactors.vehicle import VehicleParams


class Params(BaseModel):
    """Base of node parameter models: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class Input:
    """Declaration of an input port: the message type it accepts and whether it must be wired.
    ``trigger``: on the wall clock a message on it fires the node's timer (the timer's phase
    follows this input, :class:`fsactors.phaselock.PhaseLock`); in lockstep every timer already
    fires after its step's inputs."""

    type: type
    required: bool = True
    doc: str = ""
    trigger: bool = False


@dataclass
class NodeContext:
    """What the runtime tells a node about the run."""

    seed: int = 0
    mission: str = ""
    run_dir: Path | None = None
    clock: str = "lockstep"  # "lockstep" | "wall"
    # the car: the graph's vehicle file (``vehicle``); geometry, limits and actuators for
    # every node that needs them, so no node carries its own copy
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    extra: dict[str, Any] = field(default_factory=dict)
    # the group's real-time settings on the wall clock (runtime.realtime.RealtimeThreads), for
    # a node's own time-critical threads: ``enter(role)`` from inside one, ``adopt(role, tid)``;
    # None: normal priority
    realtime: Any = None

    def rng(self, node_name: str) -> np.random.Generator:
        """A random generator seeded from the run seed and the node's name (deterministic)."""
        h = hashlib.blake2b(f"{self.seed}:{node_name}".encode(), digest_size=8).digest()
        return np.random.default_rng(int.from_bytes(h, "little"))


class Node:
    """Base class of all nodes.

    Subclasses set ``kind``, ``Params`` (a :class:`Params` model with ranges), ``inputs``
    (name → :class:`Input`) and ``outputs`` (name → message type), and override the callbacks
    they need. The messages waiting for a node reach :meth:`on_input` input by input, in the
    order ``inputs`` declares them (whatever the config's order), then the timer runs.
    ``timer_hz`` (class default, or a ``rate_hz`` parameter) makes the host call
    :meth:`on_timer` periodically. Outputs are sent with :meth:`emit`.
    """

    kind: ClassVar[str] = ""
    Params: ClassVar[type[Params]] = Params
    inputs: ClassVar[dict[str, Input]] = {}
    outputs: ClassVar[dict[str, type]] = {}
    timer_hz: ClassVar[float | None] = None
    autostart: ClassVar[bool] = True  # False: stays inactive until a LifecycleCommand activates it
    fault_kinds: ClassVar[tuple[str, ...]] = ()  # injected faults that :meth:`on_fault` applies

    def __init__(self, name: str, params: Params | dict | None = None):
        self.name = name
        if params is None or isinstance(params, dict):
            params = type(self).Params(**(params or {}))
        self.params = params
        self.ctx = NodeContext()
        self.lifecycle = Lifecycle.CREATED
        self._outbox: list[tuple[str, Message]] = []

    # --- lifecycle (called by the host) --------------------------------------------------------

    def configure(self, ctx: NodeContext | None = None) -> None:
        """Acquire resources; the node becomes inactive. Override :meth:`on_configure`."""
        self.ctx = ctx or NodeContext()
        self.on_configure()
        self.lifecycle = Lifecycle.INACTIVE

    def activate(self) -> None:
        if self.lifecycle is Lifecycle.INACTIVE:
            self.on_activate()
            self.lifecycle = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        if self.lifecycle is Lifecycle.ACTIVE:
            self.on_deactivate()
            self.lifecycle = Lifecycle.INACTIVE

    def shutdown(self) -> None:
        if self.lifecycle is not Lifecycle.SHUTDOWN:
            self.on_shutdown()
            self.lifecycle = Lifecycle.SHUTDOWN

    @property
    def active(self) -> bool:
        return self.lifecycle is Lifecycle.ACTIVE

    # --- callbacks to override -----------------------------------------------------------------

    def on_configure(self) -> None:
        """Open devices, build models. ``self.ctx`` is set."""

    def on_activate(self) -> None:
        """Start producing outputs."""

    def on_deactivate(self) -> None:
        """Stop producing outputs (keep state)."""

    def on_shutdown(self) -> None:
        """Release resources."""

    def on_input(self, port: str, msg: Message, now: float) -> None:
        """A message arrived on input ``port``; ``now`` is the run clock (s)."""

    def on_timer(self, now: float) -> None:
        """Periodic callback at ``timer_hz`` (or the ``rate_hz`` parameter)."""

    def on_params(self, values: dict[str, Any]) -> None:
        """Initial-state parameters sent by the master (:class:`ParamUpdate`)."""

    def health(self) -> dict[str, Any]:
        """Node-specific health fields for the heartbeat (small, JSON-able values)."""
        return {}

    def on_fault(self, kind: str, start_s: float, duration_s: float) -> None:
        """Inject fault ``kind`` (one of ``fault_kinds``) from run time ``start_s`` for
        ``duration_s`` (s); called once after :meth:`configure`. The default refuses: an
        unsupported fault is a configuration error."""
        raise ValueError(f"node {self.name!r} ({self.kind}) does not support fault {kind!r} "
                         f"(supported: {', '.join(self.fault_kinds) or 'none'})")

    # --- outputs -------------------------------------------------------------------------------

    def emit(self, port: str, msg: Message) -> None:
        """Send ``msg`` on output ``port`` (must be declared in ``outputs`` with that type)."""
        expected = type(self).outputs.get(port)
        if expected is None:
            raise KeyError(f"node {self.name!r} ({self.kind}) has no output {port!r}")
        if not isinstance(msg, expected):
            raise TypeError(
                f"node {self.name!r}: output {port!r} takes {expected.__name__}, "
                f"got {type(msg).__name__}"
            )
        self._outbox.append((port, msg))

    def drain(self) -> list[tuple[str, Message]]:
        """Take everything emitted since the last drain, in emission order."""
        out, self._outbox = self._outbox, []
        return out

    # --- helpers -------------------------------------------------------------------------------

    @classmethod
    def period_s(cls, params: Params) -> float | None:
        """The timer period for these parameters, or None if the node has no timer."""
        hz = getattr(params, "rate_hz", None) or cls.timer_hz
        return 1.0 / hz if hz else None


def replace(msg: Message, **changes: Any) -> Message:
    """``dataclasses.replace`` for messages (a new frozen message with some fields changed)."""
    return dataclasses.replace(msg, **changes)
