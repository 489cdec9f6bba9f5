"""Run a whole graph in this process, every node in one host, on the lockstep clock.

No Ray, no second process: the same NodeHost and delivery rules as on Ray, so the node logic,
the dependency order and the determinism can be tested (and profiled) in isolation. The data
plane is still bound (the host's inbox, and the driver's, which takes the host's reports of steps
done) but no message between nodes crosses it.

:class:`InProcess` steps a graph for a test or a benchmark; :class:`InProcessDriver` stands in for
the Ray :class:`~fsactors.runtime.driver.Driver` of a mission run (``RunOptions.runtime``), with
the driver's view of the run: the recorded topics, the recording's records and the trace, in the
same order as the actor layout gives them, so the two runtimes' ``trace.json`` compare equal.
"""

from __future__ import annotations

import copy
import math
import os
import pickle
import time
from pathlib import Path
from typing import Any, Callable

from fsactors.graph.spec import Graph
from fsactors.graph.validate import validate_graph
from fsactors.messages import Message
from fsactors import dataplane as dp
from fsactors.runtime.runs import cleanup_run, make_run
from fsactors.runtime.host import NodeHost
from fsactors.runtime.inbox import DriverInbox
from fsactors.runtime.run_info import DRIVER, RunInfo

GROUP = "all"


def one_group(graph_data: dict[str, Any]) -> dict[str, Any]:
    """A copy of a graph's data with every node in the group :data:`GROUP` (and no groups'
    placement, which one process has no use for)."""
    data = copy.deepcopy(graph_data)
    for spec in data["nodes"].values():
        spec["group"] = GROUP
    data.pop("groups", None)
    return data


class InProcess:
    """One host with every node of the graph. ``on_message(topic, msg)`` sees every output."""

    def __init__(self, graph_data: dict[str, Any], path: Path, on_message: Callable[[str, Message], None] | None = None,
                 **run_kw: Any):
        self.graph = validate_graph(one_group(graph_data), path)
        self.run = make_run(self.graph, **run_kw)
        self.host = NodeHost(self.graph, GROUP, self.run)
        self.host.configure()
        self._driver_inbox = dp.open_inbox(self.run.transport, self.run.ipc_dir, DRIVER)
        if on_message is not None:  # every message, as it is published
            self.host.hooks.on_publish.append(lambda topic, msg, step, payload: on_message(topic, msg))
        self.step = 0

    @property
    def nodes(self) -> dict[str, Any]:
        return {s.name: s.node for s in self.host.slots}

    def run_for(self, sim_time_s: float, until: Callable[["InProcess"], bool] | None = None) -> None:
        end = self.step + round(sim_time_s / self.run.step_s)
        while self.step <= end:
            self.host.do_step(self.step, self.step * self.run.step_s)
            while self._driver_inbox.recv(0) is not None:
                pass
            self.step += 1
            if until is not None and until(self):
                break

    def close(self) -> None:
        self.host.shutdown()
        self._driver_inbox.close()
        cleanup_run(self.run)


class _Stats:
    """What a run's report reads of the driver's counters (as ``driver.DriverStats``)."""

    def __init__(self) -> None:
        self.steps = 0
        self.wall_s = 0.0
        self.events: list[Any] = []  # no host dies apart from the run itself


class InProcessDriver(DriverInbox):
    """The driver of a mission run whose graph is hosted in this process (lockstep only).

    The same constructor and the parts of the Ray driver a mission run uses: ``start``,
    ``run_lockstep``, ``latest``, ``counts``, ``trace``, ``stats``, ``last_raw``,
    ``host_stats``, ``placement``, ``dataplane``, ``lifecycle``, ``shutdown``. The host sends
    the driver what it sends the Ray driver (the recorded topics, MCAP records, steps done with
    their trace) over the same data plane. A ``crash`` or ``hang`` fault takes this process with
    it, as it takes a host's actor: a campaign runs such faults on the actor runtime."""

    def __init__(self, graph: Graph, graph_data: dict[str, Any], run: RunInfo,
                 restart_policy: Callable[[str, float], bool] | None = None,
                 on_message: Callable[[str, int, Message], None] | None = None,
                 on_drained: Callable[[bool], None] | None = None,
                 on_records: Callable[[bytes, bytes], None] | None = None, **_: Any):
        if run.clock != "lockstep":
            raise ValueError("the in-process runtime runs the lockstep clock only")
        self.graph = graph  # the graph as laid out for the actors: the trace's groups
        self.one = validate_graph(one_group(graph_data), graph.path)
        self.run = run
        self.on_message = on_message
        self.on_drained = on_drained
        self.on_records = on_records
        self.latest: dict[str, Message] = {}
        self.counts: dict[str, int] = {}
        self.last_raw: bytes | None = None
        self.heartbeats: dict[str, Any] = {}
        self.last_realtime: dict[str, Any] = {}  # the latest realtime(), for the report
        self.trace: list[tuple[int, str, str, float, str]] = []
        self.stats = _Stats()
        self.step = 0
        self.t = 0.0
        self.host: NodeHost | None = None
        self.inbox = dp.open_inbox(run.transport, run.ipc_dir, DRIVER, run.token.encode())
        self.codec = dp.Codec()
        self._step_trace: dict[int, list[tuple[str, float, str]]] = {}

    def start(self) -> None:
        run = self.run
        if run.record_mcap:
            if self.on_records is None:
                raise ValueError("run.record_mcap needs an on_records to take the records")
            from fsactors.recording.mcap_records import encoder_ids

            run.record_first_id = encoder_ids(0)  # the one host's MCAP ids
        self.host = NodeHost(self.one, GROUP, run)
        info = self.host.configure()
        here = dp.PeerAddress(dp.machine_id(), None)
        self.host.set_peers({DRIVER: here, GROUP: info["address"]})

    # --- what the host sends the driver ---------------------------------------------------------

    def _dispatch(self, parts: list[bytes]) -> None:
        kind = parts[0]
        if kind == b"B":  # (topic, step, payload) triples
            for i in range(1, len(parts), 3):
                self.on_data(parts[i], parts[i + 1], parts[i + 2])
        elif kind == b"M":  # MCAP records (summary, records)
            self.on_records(parts[1], parts[2])
        elif kind == b"K":  # steps done: [(step, info)], then (topic, step, payload) triples
            for i in range(3, len(parts), 3):
                self.on_data(parts[i], parts[i + 1], parts[i + 2])
            for step, info in pickle.loads(parts[2]):
                self._step_trace[step] = list(info.get("trace", ()))

    def _drain(self, step: int | None = None) -> None:
        """Dispatch what the host has sent; with ``step``, until its report of that step done
        is in (its outlets may hold a send back for a retry, e.g. before the first connect)."""
        while True:
            parts = dp.recv_sending(self.inbox, self.host.out, 0 if step is None else 10)
            while parts is not None:
                self._dispatch(parts)
                parts = self.inbox.recv(0)
            if (step is None or step in self._step_trace) and self.host.out.retry_in_ms() is None:
                break
        if self.on_drained is not None:
            self.on_drained(False)

    def _actor_order(self, entries: list[tuple[str, float, str]], k: int) -> list[tuple]:
        """A step's trace as the Ray driver assembles it: by the group that hosts the publisher
        in the actor layout (sorted by name), each group's in its publishing order."""
        group_of = self.graph.group_of
        keyed = sorted(enumerate(entries), key=lambda e: (group_of(e[1][0].partition("/")[0]), e[0]))
        return [(k, group_of(e[0].partition("/")[0]), *e) for _, e in keyed]

    # --- lockstep -------------------------------------------------------------------------------

    def step_once(self) -> None:
        k = self.step
        self.t = k * self.run.step_s
        self.host.do_step(k, self.t)
        self._drain(k)
        entries = self._step_trace.pop(k)
        if entries:
            self.trace.extend(self._actor_order(entries, k))
        self.stats.steps += 1
        self.step += 1

    def run_lockstep(self, until: Callable[["InProcessDriver"], bool], max_sim_time_s: float,
                     progress: Callable[["InProcessDriver"], None] | None = None) -> None:
        t0 = time.perf_counter()
        last = math.floor(max_sim_time_s / self.run.step_s + 1e-9)
        while self.step <= last:
            self.step_once()
            if progress is not None and self.step % 25 == 0:
                progress(self)
            if until(self):
                break
        self.stats.wall_s += time.perf_counter() - t0

    def run_wall(self, *args: Any, **kw: Any) -> None:
        raise ValueError("the in-process runtime runs the lockstep clock only")

    # --- what a report reads ---------------------------------------------------------------------

    def realtime(self, wait_s: float = 0.0) -> dict[str, Any]:
        """The one host's ``realtime_report`` under :data:`GROUP` (as the Ray driver's, per
        group; the lockstep clock asks for no real-time threads); kept in ``last_realtime``."""
        if self.host is not None:
            self.last_realtime = {GROUP: self.host.realtime_report()}
        return self.last_realtime

    def lifecycle(self, node: str, action: str) -> None:
        self.host.request_lifecycle(node, action)

    def host_stats(self) -> dict[str, Any]:
        if self.host is None:
            return {}
        return {n: {**st, "host_alive": True} for n, st in self.host.stats().items()}

    def placement(self) -> dict[str, str]:
        """Each group of the actor layout → where it ran: this process."""
        where = f"inprocess:{os.getpid()}"
        return {g: where for g in self.graph.groups}

    def dataplane(self) -> dict[str, Any]:
        inbox = {GROUP: self.host.inbox_stats()} if self.host is not None and self.host.inbox else {}
        return {"transport": self.run.transport, "tcp": "", "inbox": inbox, "tcp_addresses": {}}

    def shutdown(self) -> None:
        if self.host is not None and self.host.out is not None:  # (configured)
            self.host.hooks.exit()  # the recording's last records
            self._drain()
            self.host.shutdown()
        self.inbox.close()
        self.codec.close()
