"""Probes of a running Ray cluster from the driver: each node's clock against the driver's
(:mod:`fsactors.runtime.clock_check`) and where a task asking for each custom resource lands.

``python -m fsactors.runtime.cluster_probe HOST:PORT`` joins the cluster (token and interface
from the environment, as ``fsactors cluster status`` sets them) and prints one JSON line.
"""

from __future__ import annotations

import json
import re
import sys
import time
from typing import Any, Callable

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from fsactors.runtime.clock_check import SAMPLES, clock_problems, node_clock, sample

PROBE_TIMEOUT_S = 60.0  # a probe actor's start (a new worker process) on a loaded machine


@ray.remote(num_cpus=0, max_restarts=0)
class ClockProbe:
    """Reads its node's clock; ``clock`` replaces ``time.time`` (tests: a node whose clock is
    off)."""

    def __init__(self, clock: Callable[[], float] | None = None):
        self.clock = clock or time.time

    def now(self) -> float:
        return self.clock()


def _last_line(e: Exception) -> str:
    """What went wrong, in one line: the last line of Ray's error (the cause), no colours."""
    lines = [ln.strip() for ln in re.sub(r"\x1b\[[0-9;]*m", "", str(e)).splitlines() if ln.strip()]
    return f"{type(e).__name__}: {lines[-1] if lines else ''}"


def alive_nodes() -> list[dict[str, Any]]:
    return [n for n in ray.nodes() if n["Alive"]]


def measure_clocks(samples: int = SAMPLES, clock: Callable[[], float] | None = None
                   ) -> dict[str, dict[str, Any]]:
    """Per alive node (by node id): its ``ip`` and ``clock`` (clock_check.node_clock) against
    this process's ``time.time``, or ``clock`` None and the ``error`` where its probe did not
    answer; ``clock`` is the probes' clock (None: their ``time.time``)."""
    nodes = alive_nodes()
    probes = [ClockProbe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
        n["NodeID"], soft=False)).remote(clock) for n in nodes]
    warm = [p.now.remote() for p in probes]  # each probe started (a new worker process)
    out = {}
    try:
        for n, p, first in zip(nodes, probes, warm):
            entry: dict[str, Any] = {"ip": n["NodeManagerAddress"], "clock": None}
            try:
                ray.get(first, timeout=PROBE_TIMEOUT_S)
                entry["clock"] = node_clock([
                    sample(lambda: ray.get(p.now.remote(), timeout=PROBE_TIMEOUT_S))
                    for _ in range(samples)])
            except ray.exceptions.RayError as e:  # a node that does not answer has no clock
                entry["error"] = _last_line(e)
            out[n["NodeID"]] = entry
        return out
    finally:
        for p in probes:
            ray.kill(p)


def check_run_clocks(bound_ms: float, clock: Callable[[], float] | None = None,
                     min_nodes: int = 2) -> dict[str, Any] | None:
    """For a run: each node's clock when the cluster has ``min_nodes`` or more, with the
    ``problems`` (nodes off by more than ``bound_ms``); None on fewer nodes (one clock)."""
    if len(alive_nodes()) < min_nodes:
        return None
    nodes = measure_clocks(clock=clock)
    return {"bound_ms": bound_ms, "nodes": nodes, "problems": clock_problems(nodes, bound_ms)}


@ray.remote(num_cpus=0)
def _where() -> str:
    return ray.get_runtime_context().get_node_id()


def placement_check() -> dict[str, str | None]:
    """Custom resource -> the node a task asking for a sliver of it ran on (None: it did not
    run within the timeout)."""
    names = sorted({k for n in alive_nodes() for k in n["Resources"]
                    if k not in ("CPU", "GPU", "memory", "object_store_memory")
                    and not k.startswith("node:") and not k.startswith("accelerator_type")})
    refs = {k: _where.options(resources={k: 0.001}).remote() for k in names}
    out: dict[str, str | None] = {}
    for k, ref in refs.items():
        try:
            out[k] = ray.get(ref, timeout=PROBE_TIMEOUT_S)
        except ray.exceptions.GetTimeoutError:
            ray.cancel(ref, force=True)
            out[k] = None
    return out


def report(address: str) -> dict[str, Any]:
    """The cluster's nodes (id, ip, resources), where each custom resource's task ran and each
    node's clock against this computer's."""
    from fsactors.runtime.ray_host import init_ray

    init_ray(address=address, namespace="fsactors-cluster-status")
    nodes = {n["NodeID"]: {"ip": n["NodeManagerAddress"],
                           "resources": {k: v for k, v in n["Resources"].items()
                                         if not k.startswith("node:")}}
             for n in alive_nodes()}
    clocks = measure_clocks()
    for nid, c in clocks.items():
        nodes.setdefault(nid, {}).update({k: v for k, v in c.items() if k != "ip"})
    return {"address": address, "driver_node": ray.get_runtime_context().get_node_id(),
            "nodes": nodes, "placement": placement_check()}


if __name__ == "__main__":
    print(json.dumps(report(sys.argv[1])), flush=True)
