"""The health snapshot of a running system, as the dashboard and ``fsactors health`` show it.

Actors come from Ray's state API (``ray.util.state.list_actors``: state, node, pid, restarts);
node health from the heartbeats every host publishes and the supervisor's verdict; the AS state
and mission progress from the master's messages. Where the state API is not reachable (Ray
started without its dashboard), the driver's own table of hosts stands in, and the snapshot says
so (``run.actors_source``).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from fsactors.runtime.driver import Driver

STATE_API_PERIOD_S = 1.0  # list_actors is slow and loads the GCS: not on every refresh


class HealthView:
    """Builds snapshots for :class:`fsactors.dashboard.server.Dashboard` from a driver."""

    def __init__(self, driver: "Driver", monitor: Any = None):
        self.driver = driver
        self.monitor = monitor
        self.wall0 = time.time()
        self._actors: list[dict[str, Any]] = []
        self._actors_t = -1e9
        self.actors_source = "ray_state_api"
        self.actors_error = ""  # why the state API was not used (the last time it failed)

    def _ray_actors(self) -> list[dict[str, Any]]:
        now = time.monotonic()
        if now - self._actors_t < STATE_API_PERIOD_S:
            return self._actors
        self._actors_t = now
        d = self.driver
        groups = {h.actor._actor_id.hex(): g for g, h in d.hosts.items()}  # noqa: SLF001
        restarts = {g: h.restarts for g, h in d.hosts.items()}
        try:
            rows = _list_actors("fsactors")
            actors = []
            for a in rows:
                group = groups.get(a.actor_id)
                if group is None and not (a.name or "").startswith(d.run.run_id):
                    continue
                group = group or (a.name or "").split(":")[1]
                actors.append({"name": group, "state": a.state, "node": (a.node_id or "")[:12],
                               "pid": a.pid, "restarts": max(0, restarts.get(group, 0)),
                               "computer": self._computer(group)})
            self.actors_source = "ray_state_api"
        except Exception as e:  # noqa: BLE001 - no state API (Ray without its dashboard): driver view
            self.actors_error = f"{type(e).__name__}: {e}"[:300]
            actors = [{"name": g, "state": "ALIVE" if h.alive else "DEAD",
                       "node": h.info.get("node_id", "")[:12], "pid": h.info.get("pid"),
                       "restarts": max(0, h.restarts), "computer": self._computer(g)}
                      for g, h in d.hosts.items()]
            self.actors_source = "driver"
        # one row per group: the newest incarnation wins over a dead one
        best: dict[str, dict[str, Any]] = {}
        for a in actors:
            if a["name"] not in best or a["state"] == "ALIVE":
                best[a["name"]] = a
        self._actors = sorted(best.values(), key=lambda a: a["name"])
        return self._actors

    def _computer(self, host: str) -> str:
        """The computer a host's actor needs (a merged lockstep host: its groups' union)."""
        res = self.driver.hosting.resources(host)
        return "incar" if res.get("incar") else "onboard"

    def snapshot(self) -> dict[str, Any]:
        d, mon = self.driver, self.monitor
        health = d.latest.get("supervisor/health")
        verdict = dict(health.nodes) if health is not None else {}
        nodes = []
        for name in d.graph.order:
            hb = d.heartbeats.get(name)
            age = (d.t - hb.stamp) if hb is not None else None
            status = verdict.get(name, "warn" if hb is None else ("ok" if hb.ok else "fail"))
            nodes.append({
                "name": name, "group": d.graph.group_of(name), "status": status,
                "heartbeat_age_s": age,
                "proc_p50_ms": hb.proc_p50_ms if hb else None,
                "proc_p99_ms": hb.proc_p99_ms if hb else None,
                "input_rates_hz": {}, "drops": hb.drops if hb else 0,
                "errors": (hb.errors + hb.nan_outputs) if hb else 0,
                "last_error": hb.last_error if hb else "",
                "rejected": hb.rejected if hb else 0,
                "last_rejected": hb.last_rejected if hb else "",
            })
        ms, mst = d.latest.get("master/as_status"), d.latest.get("master/mission")
        truth, ref = d.latest.get("sim/truth"), d.latest.get("sim/referee")
        latency = []
        if mon is not None:
            for path, values in mon.latency.items():
                if values:
                    tail = np.asarray(values[-500:])
                    latency.append({"path": path, "p50_ms": float(np.percentile(tail, 50)),
                                    "p99_ms": float(np.percentile(tail, 99))})
        faults = [{"t": e.t, "node": e.group, "what": e.what} for e in d.stats.events]
        if health is not None:
            faults += [{"t": health.stamp, "node": r.split(":")[0], "what": r} for r in health.reasons]
        return {
            "run": {"mission": d.graph.spec.mission, "clock": d.run.clock, "sim_time_s": d.t,
                    "wall_time_s": time.time() - self.wall0, "actors_source": self.actors_source,
                    "actors_error": self.actors_error},
            "as": {"state": ms.state.name if ms else "OFF", "substate": ms.substate if ms else "",
                   "mission": d.graph.spec.mission, "lap": mst.lap if mst else 0,
                   "lap_times_s": [t for t, _ in ref.laps] if ref else [],
                   "speed_mps": truth.v if truth else None},
            "actors": self._ray_actors(),
            "nodes": nodes,
            "latency": latency,
            "faults": faults[-20:],
        }


class ClusterView:
    """A cluster's actors from Ray's state API alone (``fsactors dashboard --address``): for a
    system started elsewhere, e.g. the car's computers seen from a laptop."""

    def __init__(self, namespace: str = "fsactors"):
        self.namespace = namespace
        self.wall0 = time.time()

    def snapshot(self) -> dict[str, Any]:
        rows = _list_actors(self.namespace)
        actors = [{"name": (a.name or a.class_name or "").split(":")[1] if ":" in (a.name or "")
                   else (a.name or a.class_name), "state": a.state, "node": (a.node_id or "")[:12],
                   "pid": a.pid, "restarts": 0, "computer": ""} for a in rows]
        return {"run": {"mission": "", "clock": "", "wall_time_s": time.time() - self.wall0,
                        "actors_source": "ray_state_api"},
                "as": {"state": "UNKNOWN", "substate": "", "mission": "", "lap": 0,
                       "lap_times_s": [], "speed_mps": None},
                "actors": actors, "nodes": [], "latency": [], "faults": []}


def _list_actors(namespace: str) -> list[Any]:
    """The actors of ``namespace`` from the state API of the cluster this process joined: its
    GCS named, since Ray's own search for one fails where several clusters run on a machine
    (several runs, a test suite beside a run)."""
    import ray
    from ray.util.state import list_actors

    return list_actors(address=ray.get_runtime_context().gcs_address,
                       filters=[("ray_namespace", "=", namespace)], limit=1000,
                       raise_on_missing_output=False)
