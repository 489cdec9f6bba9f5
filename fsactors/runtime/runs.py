"""A run's identity and folders (:func:`make_run`, :func:`cleanup_run`), and one graph run on Ray
from start to stop (:func:`run_graph`)."""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from fsactors import dataplane as dp
from fsactors.messages import Message
from fsactors.graph.spec import Graph
from fsactors.runtime.run_info import RunInfo

if TYPE_CHECKING:
    from fsactors.runtime.driver import Driver, DriverStats


def new_run_id() -> str:
    return time.strftime("%Y%m%d%H%M%S") + "-" + uuid.uuid4().hex[:6]


def make_run(graph: Graph, run_id: str | None = None, **kw: Any) -> RunInfo:
    """A RunInfo for ``graph`` with its ipc directory created."""
    run_id = run_id or new_run_id()
    ipc = dp.ipc_dir_for(run_id)
    kw.setdefault("wall_t0", time.time())
    return RunInfo(run_id=run_id, ipc_dir=str(ipc), clock=graph.spec.clock.mode,
                   step_s=graph.spec.clock.step_s, mission=graph.spec.mission, **kw)


def cleanup_run(run: RunInfo) -> None:
    d = Path(run.ipc_dir)
    for p in d.glob("*.sock"):
        p.unlink(missing_ok=True)
    try:
        d.rmdir()
    except OSError:
        pass


@dataclass
class RunResult:
    """What a finished run left: the latest message per recorded topic, counts, trace, events."""

    latest: dict[str, Message]
    counts: dict[str, int]
    trace: list[tuple[int, str, str, float, str]]
    stats: "DriverStats"
    placement: dict[str, str]
    node_stats: dict[str, Any]
    host_info: dict[str, dict[str, Any]]


def run_graph(graph: Graph, graph_data: dict[str, Any], sim_time_s: float,
              until: Callable[[Driver], bool] | None = None,
              setup: Callable[[Driver], None] | None = None, **run_kw: Any) -> RunResult:
    """Start ``graph`` on Ray, run it for ``sim_time_s`` (lockstep) or until ``until``, stop it."""
    from fsactors.runtime.driver import Driver  # (Ray is imported only for a run on Ray)

    run = make_run(graph, **run_kw)
    driver = Driver(graph, graph_data, run)
    try:
        driver.start()
        if setup is not None:
            setup(driver)
        if run.clock == "wall":
            driver.run_wall(until or (lambda d: False), sim_time_s)
        else:
            driver.run_lockstep(until or (lambda d: False), sim_time_s)
        return RunResult(dict(driver.latest), dict(driver.counts), list(driver.trace),
                         driver.stats, driver.placement(), driver.host_stats(),
                         {g: h.info for g, h in driver.hosts.items()})
    finally:
        driver.shutdown()
        cleanup_run(run)
