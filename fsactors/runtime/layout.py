"""Lockstep placement on Ray: which groups of a graph share a host (one actor, one process).

A graph's groups are the car's processes. In lockstep a step cannot finish before every group
on a cycle of the graph (``sim(k)`` → estimation → control → master → gateway → ``sim(k+1)``
over a feedback edge) has run in turn, so each group of such a cycle in a process of its own
costs the step a wake-up of that process, and on a loaded machine a trip through the scheduler
(bench/README.md, simspeed.py). The lockstep protocol delivers the same messages in the same
order whatever the layout (the in-process runtime, every group in one host, gives the actor
layout's trace), so in simulation the groups of each cycle (a strongly connected component of
the groups' dependencies) may share a host, where:

- the merged host can be placed: one Ray node offers the resources of all of them (on two
  computers the gateway's ``incar`` pins it apart; the groups of a cycle that ask for the same
  resources still share a host);
- no process-level fault (``crash``, ``hang``) is injected into one of them: such a fault is
  about that process dying alone, so its group keeps its own host.

Groups outside every cycle (a camera and detector feeding the loop, a sink behind it) keep their
own hosts, which run ahead or behind within the driver's window. Pure data: no Ray.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Collection
from typing import Any

from fsactors.graph.spec import HEARTBEAT_INPUT, Graph, GroupSpec
from fsactors.runtime.faults import Fault

PROCESS_FAULTS = ("crash", "hang")  # faults that end or stop the whole host's process
SEPARATOR = "+"  # a merged host's name: its groups' names joined by this


def group_edges(graph: Graph) -> dict[str, set[str]]:
    """Group → the other groups that take something of it within a run: its nodes' outputs
    over forward or feedback edges, and its heartbeats (every group's go to the groups of the
    heartbeat collectors)."""
    edges: dict[str, set[str]] = {g: set() for g in graph.groups}
    for node, spec in graph.spec.nodes.items():
        consumer = graph.group_of(node)
        for ispec in spec.inputs.values():
            producer = graph.group_of(ispec.node)
            if producer != consumer:
                edges[producer].add(consumer)
    collectors = {graph.group_of(n) for n in graph.order
                  if HEARTBEAT_INPUT in graph.node_class(n).inputs}
    for g in graph.groups:
        edges[g] |= collectors - {g}
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of ``edges`` with more than one member (Tarjan's
    algorithm, iterative), each in the order of ``edges``'s keys."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(comp)
    order = list(edges)
    return sorted(([g for g in order if g in comp] for comp in found), key=lambda c: order.index(c[0]))


def loop_hosts(graph: Graph, faults: Collection[Fault] = (),
               fits: Callable[[dict[str, float]], bool] = lambda resources: True,
               ) -> dict[str, tuple[str, ...]]:
    """Host name → the groups it runs, every group in exactly one host, in the graph's group
    order: the groups of each cycle in one host (named by its groups, sorted, joined by
    :data:`SEPARATOR`) where ``fits`` says one Ray node offers their resources together (else
    those that ask for the same resources), a group with a process fault alone."""
    pinned = {graph.group_of(f.node) for f in faults
              if f.kind in PROCESS_FAULTS and f.node in graph.spec.nodes}
    edges = {g: out - pinned for g, out in group_edges(graph).items() if g not in pinned}
    host_of = {g: g for g in graph.groups}
    for cycle in cycles(edges):
        parts = [cycle]
        if not fits(union_resources(graph, cycle)):
            by_res: dict[tuple, list[str]] = {}
            for g in cycle:
                by_res.setdefault(tuple(sorted(graph.resources(g).items())), []).append(g)
            parts = list(by_res.values())
        for part in parts:
            if len(part) > 1:
                name = SEPARATOR.join(sorted(part))
                host_of.update((g, name) for g in part)
    hosts: dict[str, list[str]] = {}
    for g in graph.groups:
        hosts.setdefault(host_of[g], []).append(g)
    return {h: tuple(gs) for h, gs in hosts.items()}


def union_resources(graph: Graph, groups: Collection[str]) -> dict[str, float]:
    """What a host of ``groups`` asks of its Ray node: each resource any of them asks for, the
    most any of them asks."""
    out: dict[str, float] = {}
    for g in groups:
        for k, v in graph.resources(g).items():
            out[k] = max(out.get(k, 0.0), v)
    return out


def hosted_data(graph_data: dict[str, Any], graph: Graph,
                hosts: dict[str, tuple[str, ...]]) -> dict[str, Any]:
    """A copy of ``graph_data`` in which each host is a group: a merged host's nodes in it, its
    spec the union of its groups' resources and the fewest restarts any of them allows (no
    real-time settings: the lockstep clock has none). Unmerged groups are as they were."""
    data = copy.deepcopy(graph_data)
    host_of = {g: h for h, gs in hosts.items() for g in gs}
    for name, spec in data["nodes"].items():
        spec["group"] = host_of[graph.group_of(name)]
    specs = data.get("groups") or {}
    merged = {h: gs for h, gs in hosts.items() if len(gs) > 1}
    for h, gs in merged.items():
        for g in gs:
            specs.pop(g, None)
        specs[h] = {"resources": union_resources(graph, gs),
                    "max_restarts": min(graph.spec.groups[g].max_restarts
                                        if g in graph.spec.groups else GroupSpec().max_restarts
                                        for g in gs)}
    if specs:
        data["groups"] = specs
    return data
