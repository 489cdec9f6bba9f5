"""The graph's schema: pydantic models of a graph file's fields, and :class:`Graph`, a validated
graph (see :mod:`fsactors.graph` for the file format)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from fsactors.actors import Input, node_class
from fsactors.messages import LifecycleCommand, ParamUpdate
from fsactors.vehicle import VehicleParams, VehicleRef

HEARTBEAT_INPUT = "heartbeat"
# Inputs every node has, handled by the host: activate/deactivate, initial-state parameters.
CONTROL_INPUTS: dict[str, Input] = {
    "lifecycle": Input(LifecycleCommand, required=False),
    "params": Input(ParamUpdate, required=False),
}


class ConfigError(Exception):
    """A graph that failed validation; ``problems`` holds one line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class InputSpec(_Strict):
    """Where an input comes from and how it is buffered."""

    source: str = Field(alias="from")
    policy: Literal["latest", "queue"] = "latest"
    depth: int = Field(16, ge=1, le=100_000)
    deadline_s: float | None = Field(None, gt=0)
    feedback: bool = False  # crosses a step boundary (breaks a cycle, e.g. controller -> sim)

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    @field_validator("source")
    @classmethod
    def _topic(cls, v: str) -> str:
        node, sep, out = v.partition("/")
        if not sep or not node or not out or "/" in out:
            raise ValueError(f"must be 'node/output', got {v!r}")
        return v

    @property
    def node(self) -> str:
        return self.source.partition("/")[0]

    @property
    def output(self) -> str:
        return self.source.partition("/")[2]


class NodeSpec(_Strict):
    kind: str
    group: str | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    inputs: dict[str, InputSpec] = Field(default_factory=dict)
    critical: bool = True  # a failure in AS Driving triggers the EBS
    heartbeat_timeout_s: float = Field(0.03, gt=0, le=10)
    autostart: bool | None = None

    @field_validator("inputs", mode="before")
    @classmethod
    def _shorthand(cls, v: Any) -> Any:
        if isinstance(v, dict):
            return {k: ({"from": s} if isinstance(s, str) else s) for k, s in v.items()}
        return v


CPU_SETSIZE = 1024  # glibc's cpu_set_t: the highest CPU index sched_setaffinity takes, + 1


class RealtimeSpec(_Strict):
    """Real-time settings of a group's time-critical threads on the wall clock (Linux): the
    host's loop and the threads its nodes mark time-critical (the CAN gateway's TX and RX).

    ``policy``/``priority``: SCHED_FIFO or SCHED_RR at 1..99; ``cpus``: the CPUs those threads
    may run on (None: any); ``lock_memory``: ``mlockall`` of the host's process, so a page-out
    never stalls them. A thread that keeps more than ``max_duty`` of a core busy over
    ``duty_window_s`` (a spin) drops to normal priority with a warning; a period busier than
    ``budget_s`` (thread CPU time) counts as an overrun. ``fallback_nice``: the nice value every
    thread of the host's process takes where the policy is refused (no right to real time): a
    bulk group then yields the CPU to the control path's hosts at nice 0 (a process may raise
    its own nice without any right)."""

    policy: Literal["fifo", "rr"] = "fifo"
    priority: int = Field(50, ge=1, le=99)
    cpus: list[int] | None = None
    lock_memory: bool = True
    budget_s: float = Field(0.005, gt=0.0, le=1.0)
    # a spin keeps a core fully busy; the default leaves room for a heavy loop (core, autocross)
    max_duty: float = Field(0.9, gt=0.0, lt=1.0)
    duty_window_s: float = Field(0.5, ge=0.1, le=10.0)
    fallback_nice: int = Field(0, ge=0, le=19)

    @field_validator("cpus")
    @classmethod
    def _cpus(cls, v: list[int] | None) -> list[int] | None:
        if v is None:
            return v
        if not v:
            raise ValueError("must name at least one CPU (or leave cpus out: any CPU)")
        bad = [c for c in v if not 0 <= c < CPU_SETSIZE]
        if bad:
            raise ValueError(f"CPU index out of range 0..{CPU_SETSIZE - 1}: {bad}")
        if len(set(v)) != len(v):
            raise ValueError(f"a CPU listed twice: {v}")
        return v


class GroupSpec(_Strict):
    resources: dict[str, float] = Field(default_factory=dict)
    max_restarts: int = Field(3, ge=0, le=100)
    realtime: RealtimeSpec | None = None  # wall clock only (runtime.realtime)


class ClockSpec(_Strict):
    mode: Literal["lockstep", "wall"] = "lockstep"
    step_s: float = Field(0.01, gt=0.0, le=0.1)
    # wall clock over several computers: the most a node's clock may differ from the driver's
    # (ms) before the run refuses to drive (runtime.clock_check)
    max_offset_ms: float = Field(5.0, gt=0.0, le=1000.0)


class GraphSpec(_Strict):
    name: str = ""
    mission: str = ""
    description: str = ""
    vehicle: VehicleRef = "ads-dv"  # the car: a vehicles/ name on the config search path, or a file
    clock: ClockSpec = Field(default_factory=ClockSpec)
    default_resources: dict[str, float] = Field(default_factory=lambda: {"onboard": 1})
    groups: dict[str, GroupSpec] = Field(default_factory=dict)
    nodes: dict[str, NodeSpec]
    max_sim_time_s: float = Field(300.0, gt=0)


@dataclass
class Graph:
    """A validated graph: the spec, each node's parameters as its model, and the order."""

    spec: GraphSpec
    path: Path
    params: dict[str, Any]  # node name -> validated Params instance
    order: list[str]  # topological order over forward edges
    groups: dict[str, list[str]]  # group -> node names in topological order
    subscribers: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    # topic -> [(node, input)]
    vehicle: VehicleParams = field(default_factory=VehicleParams)  # spec.vehicle, loaded

    def group_of(self, node: str) -> str:
        return self.spec.nodes[node].group or node

    def resources(self, group: str) -> dict[str, float]:
        g = self.spec.groups.get(group)
        return dict(g.resources) if g and g.resources else dict(self.spec.default_resources)

    def realtime(self, group: str) -> RealtimeSpec | None:
        g = self.spec.groups.get(group)
        return g.realtime if g else None

    def node_class(self, node: str):
        return node_class(self.spec.nodes[node].kind)


