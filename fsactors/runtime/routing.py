"""The routing tables of one host, built from the graph: who gets each topic, whose END markers
each node waits for, where heartbeats go. Pure data, no sockets: testable from a graph alone."""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

from fsactors.graph.spec import CONTROL_INPUTS, Graph, HEARTBEAT_INPUT, InputSpec
from fsactors.runtime.run_info import DRIVER, HB_PREFIX


@dataclass(frozen=True)
class InputPlan:
    """One input of a hosted node: ``spec`` None for the control inputs (``lifecycle``,
    ``params``) and the heartbeat collector's input, which no edge of the graph declares;
    ``feedback`` None: as the spec says."""

    name: str
    spec: InputSpec | None
    control: bool = False
    feedback: bool | None = None


@dataclass
class Routes:
    """The tables of the host of ``group``. Topics are ``node/port``; hosts are group names or
    :data:`DRIVER`; heartbeat producers are ``HB_PREFIX + group``."""

    group: str
    nodes: list[str]  # the group's nodes, in the graph's order
    inputs: dict[str, list[InputPlan]] = field(default_factory=dict)  # node -> delivery order
    fwd_remote: dict[str, set[str]] = field(default_factory=dict)  # node -> producers elsewhere
    fb_remote: dict[str, set[str]] = field(default_factory=dict)  # ... over feedback edges
    collectors: list[str] = field(default_factory=list)  # local nodes that take heartbeats
    local_subs: dict[str, list[tuple[str, str]]] = field(default_factory=dict)  # topic -> (node, input)
    remote_hosts: dict[str, set[str]] = field(default_factory=dict)  # topic -> hosts that want it
    end_targets: dict[str, set[str]] = field(default_factory=dict)  # node -> hosts to send END to
    # lockstep: node -> hosts to send what is pending for them after its turn, in name order
    # (see flush_points)
    flush_after: dict[str, tuple[str, ...]] = field(default_factory=dict)
    hb_targets: set[str] = field(default_factory=set)  # hosts collecting this one's heartbeats

    @classmethod
    def build(cls, graph: Graph, group: str, record: Collection[str] | str = (),
              driver_topics: Collection[str] = (), heartbeats_to_driver: bool = False) -> "Routes":
        """The tables for ``group`` of a validated ``graph``; the driver gets the topics in
        ``record`` ("all": every topic, and the heartbeats) and ``driver_topics`` (those it
        records itself), and the heartbeats with ``heartbeats_to_driver``."""
        names = list(graph.groups[group])
        local = set(names)
        r = cls(group, names)
        every_collector = [n for n in graph.order if HEARTBEAT_INPUT in graph.node_class(n).inputs]
        for name in names:
            spec, kind = graph.spec.nodes[name], graph.node_class(name)
            fwd, fb = r.fwd_remote.setdefault(name, set()), r.fb_remote.setdefault(name, set())
            # delivery order: as the node class declares its inputs (Node's doc), then the
            # control inputs (lifecycle, params)
            rank = {n: i for i, n in enumerate(kind.inputs)}
            plans = []
            for inp, ispec in sorted(spec.inputs.items(), key=lambda kv: rank.get(kv[0], len(rank))):
                plans.append(InputPlan(inp, ispec, control=inp in CONTROL_INPUTS))
                if ispec.node not in local:
                    (fb if ispec.feedback else fwd).add(ispec.node)
            declared = {p.name for p in plans}
            plans += [InputPlan(inp, None, control=True) for inp in CONTROL_INPUTS if inp not in declared]
            if name in every_collector:
                plans.append(InputPlan(HEARTBEAT_INPUT, None, feedback=True))
                r.collectors.append(name)
                fb.update(HB_PREFIX + other for other in graph.groups if other != group)
            r.inputs[name] = plans
        for topic, subs in graph.subscribers.items():
            producer = topic.partition("/")[0]
            for sub_node, inp in subs:
                if sub_node in local:
                    r.local_subs.setdefault(topic, []).append((sub_node, inp))
                if producer in local and sub_node not in local:
                    r.remote_hosts.setdefault(topic, set()).add(graph.group_of(sub_node))
                    r.end_targets.setdefault(producer, set()).add(graph.group_of(sub_node))
        r.hb_targets.update(graph.group_of(c) for c in every_collector if c not in local)
        r.flush_after = flush_points(graph, group)
        if record == "all" or heartbeats_to_driver:
            r.hb_targets.add(DRIVER)
        for name in names:
            for port in graph.node_class(name).outputs:
                topic = f"{name}/{port}"
                if record == "all" or topic in record or topic in driver_topics:
                    r.remote_hosts.setdefault(topic, set()).add(DRIVER)
        return r


def flush_points(graph: Graph, group: str) -> dict[str, tuple[str, ...]]:
    """Node of ``group`` → the other hosts that can run a node more of a step once it has run:
    a lockstep host sends a peer its pending records only then (and at the end of the step,
    and before it waits), one batch instead of one per node turn.

    A host runs its nodes in order, so its node ``b_i`` runs step k once ``b_1 .. b_i`` have
    their forward inputs of k: the producers here that ``b_1 .. b_i`` take over forward edges
    must all have run, the last of them (in this host's order) being the point. Feedback inputs
    (step k - 1) and heartbeats are needed next step: the end-of-step batch carries them."""
    names = list(graph.groups[group])
    pos = {n: i for i, n in enumerate(names)}
    out: dict[str, set[str]] = {}
    for other, nodes in graph.groups.items():
        if other == group:
            continue
        reach = -1  # the last producer here that the nodes so far wait on
        for node in nodes:
            for ispec in graph.spec.nodes[node].inputs.values():
                if not ispec.feedback and ispec.node in pos:
                    reach = max(reach, pos[ispec.node])
            if reach >= 0:
                out.setdefault(names[reach], set()).add(other)
    return {node: tuple(sorted(hosts)) for node, hosts in out.items()}
