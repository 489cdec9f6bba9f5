"""Run a whole graph in this process, every node in one host, on the lockstep clock.

No Ray, no second process: the same NodeHost and delivery rules as on Ray, so the node logic,
the dependency order and the determinism can be tested (and profiled) in isolation. The data
plane is still bound (the host's inbox, and the driver's, which takes the host's reports of steps
done and drops them) but no message between nodes crosses it.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Callable

from fsactors.graph.validate import validate_graph
from fsactors.messages import Message
from fsactors import dataplane as dp
from fsactors.runtime.runs import cleanup_run, make_run
from fsactors.runtime.host import NodeHost
from fsactors.runtime.run_info import DRIVER

GROUP = "all"


class InProcess:
    """One host with every node of the graph. ``on_message(topic, msg)`` sees every output."""

    def __init__(self, graph_data: dict[str, Any], path: Path, on_message: Callable[[str, Message], None] | None = None,
                 **run_kw: Any):
        data = copy.deepcopy(graph_data)
        for spec in data["nodes"].values():
            spec["group"] = GROUP
        data.pop("groups", None)
        self.graph = validate_graph(data, path)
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
