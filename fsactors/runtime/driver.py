"""The driver: places the hosts as Ray actors, runs the clock, supervises the actors.

Ray does placement (custom resources ``onboard``/``incar``), lifecycle calls, death detection
and restarts; messages never travel through Ray (see :mod:`fsactors.dataplane.transport`).

In lockstep the driver keeps every live host ``TICK``-ed up to ``window`` steps ahead and
completes step k once each host has reported it done (``DONE``, in batches, which carry what the
driver gets of those steps: the recorded topics, the heartbeats it shows); what a host sent of
step k reaches ``on_message`` once k is complete, so the driver's view at step k is the same
however the hosts batched their reports. The groups of the graph's loops may share a host
(``run.lockstep_hosts``, :mod:`fsactors.runtime.layout`); the trace and the placement are still
per group. A host
whose actor died (noticed through its pending ``serve`` call) or that stays silent past
``hang_timeout_s`` of wall time (then killed) is declared dead to the others, so the step
completes and simulated time goes on without it: the AS then sees the failure the way the car
would, through missed heartbeats and stale inputs. Whether a dead host is restarted is decided by
``restart_policy`` (the AS state: restart before AS Driving, never while driving).
"""

from __future__ import annotations

import logging
import math
import pickle
import time
import uuid
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import ray

from fsactors.graph.spec import Graph
from fsactors.messages import Message
from fsactors import dataplane as dp
from fsactors.runtime.faults import Fault
from fsactors.graph.validate import validate_graph
from fsactors.runtime.inbox import DriverInbox
from fsactors.runtime.layout import PROCESS_FAULTS, hosted_data, loop_hosts
from fsactors.runtime.run_info import DRIVER, RunInfo
from fsactors.recording.mcap_records import encoder_ids
from fsactors.runtime.ray_host import HostActor, init_ray

log = logging.getLogger("fsactors.driver")
RESOURCE_SCALE = 0.01  # a config's {incar: 1} means "on the incar computer": request 1 % of it


@dataclass
class HostHandle:
    group: str
    actor: Any
    serve_ref: Any
    info: dict[str, Any]
    alive: bool = True
    restarts: int = 0
    first_step: int = 0  # the first step this incarnation takes part in


@dataclass
class Event:
    """Something the driver saw happen to a host, on the run clock."""

    t: float
    step: int
    group: str
    what: str  # died | hung | restarted | gave_up
    detail: str = ""


WALL_START_LEAD_S = 0.2  # s from the hosts' start call to the wall clock's zero


@dataclass
class DriverStats:
    steps: int = 0
    wall_s: float = 0.0
    events: list[Event] = field(default_factory=list)


# lockstep: steps the hosts may run ahead of the driver. Each half window costs a host one
# wake-up each way (ticks in, DONE out), and a host with no tick left waits for the driver to be
# scheduled; a host that dies rejoins at the first step not yet ticked, so a run that injects a
# crash or a hang keeps the shorter window (its restarted host misses fewer steps).
TICK_WINDOW = 32
FAULT_TICK_WINDOW = 8
STATS_PERIOD_S = 1.0  # wall s between the driver's requests for each host's node stats


class Driver(DriverInbox):
    """Runs one graph on Ray."""

    def __init__(self, graph: Graph, graph_data: dict[str, Any], run: RunInfo,
                 hang_timeout_s: float = 5.0,
                 restart_policy: Callable[[str, float], bool] | None = None,
                 on_message: Callable[[str, int, Message], None] | None = None,
                 window: int | None = None, on_drained: Callable[[bool], None] | None = None,
                 on_records: Callable[[bytes, bytes], None] | None = None):
        self.graph = graph  # the actor layout: the trace's and the placement's groups
        self.graph_data = graph_data
        # the graph the hosts run: the actor layout, or (run.lockstep_hosts "loop") its loops'
        # groups merged, one host each (start()); host name -> the layout's groups it runs
        self.hosting = graph
        self.host_groups: dict[str, tuple[str, ...]] = {g: (g,) for g in graph.groups}
        self.run = run
        self.hang_timeout_s = hang_timeout_s
        self.restart_policy = restart_policy or (lambda group, t: False)
        self.on_message = on_message
        # on_drained(idle): called when what was received went to on_message and nothing is
        # queued (idle=False), and when nothing arrived for a pump's whole wait (idle=True)
        self.on_drained = on_drained
        # on_records(summary, records): a host's MCAP records (run.record_mcap; Recorder.append)
        self.on_records = on_records
        self._incarnations = 0  # hosts created: each records with MCAP ids of its own
        self.hosts: dict[str, HostHandle] = {}
        self.latest: dict[str, Message] = {}
        self.last_raw: bytes | None = None  # pickle of the message being dispatched (plain only)
        self.heartbeats: dict[str, Any] = {}  # node -> its latest Heartbeat (when recorded)
        self.counts: dict[str, int] = {}
        self.trace: list[tuple[int, str, str, float, str]] = []
        self.stats = DriverStats()
        self.step = 0
        self.t = 0.0
        self._fired: set[Fault] = set()
        self.inbox = dp.open_inbox(run.transport, run.ipc_dir, DRIVER, run.token.encode())
        self.out: Any = None  # in start(), once the driver's Ray node is known
        self.where: dict[str, dp.PeerAddress] = {}  # where each host and the driver listen
        self.codec = dp.Codec()
        self._done: dict[int, set[str]] = {}  # step -> hosts that finished it
        self._step_trace: dict[int, dict[str, Any]] = {}
        # step -> host -> the (topic, step, payload) frames of that step it sent with DONE,
        # taken in once the step is complete (step_once)
        self._held: dict[int, dict[str, list[bytes]]] = {}
        self.next_tick = 0  # the next step to send a TICK for
        # each host's latest node stats (HostActor.stats), kept for the report when it dies,
        # and the request for the next ones
        self.last_stats: dict[str, dict[str, Any]] = {}
        self.last_inbox: dict[str, dict[str, int]] = {}  # group -> its inbox's counters
        self._stats_asked: dict[str, Any] = {}
        self._stats_due = 0.0
        if window is None:
            window = (FAULT_TICK_WINDOW if any(f.kind in PROCESS_FAULTS for f in run.faults)
                      else TICK_WINDOW)
        self.window = window
        self.last_realtime: dict[str, Any] = {}  # the latest realtime(), for the report
        run.done_every = max(1, window // 2)  # the hosts report steps done in half windows

    # --- setup ---------------------------------------------------------------------------------

    def _layout(self) -> None:
        """Merge the groups of the graph's loops into one host each (``run.lockstep_hosts``
        "loop", lockstep, not the car's data plane tried on one machine) where a live Ray node
        offers their resources together."""
        run = self.run
        if run.clock != "lockstep" or run.lockstep_hosts != "loop" or run.tcp == "all":
            return
        offers = [n["Resources"] for n in ray.nodes() if n["Alive"]]

        def fits(resources: dict[str, float]) -> bool:
            return any(all(o.get(k, 0.0) >= v * RESOURCE_SCALE for k, v in resources.items())
                       for o in offers)

        hosts = loop_hosts(self.graph, run.faults, fits)
        if len(hosts) == len(self.graph.groups):
            return
        self.graph_data = hosted_data(self.graph_data, self.graph, hosts)
        self.hosting = validate_graph(self.graph_data, self.graph.path)
        self.host_groups = hosts
        log.info("lockstep hosts: %s", ", ".join(hosts))

    def _actor(self, group: str, run: RunInfo) -> Any:
        res = {k: v * RESOURCE_SCALE for k, v in self.hosting.resources(group).items()}
        if run.record_mcap:
            if self.on_records is None:
                raise ValueError("run.record_mcap needs an on_records to take the records")
            run = replace(run, record_first_id=encoder_ids(self._incarnations))
            self._incarnations += 1
        return HostActor.options(
            name=f"{run.run_id}:{group}:{uuid.uuid4().hex[:4]}", resources=res or None, num_cpus=0,
        ).remote(self.graph_data, str(self.graph.path), group, run)

    def _spawn(self, group: str, first_step: int = 0) -> HostHandle:
        """A new incarnation of ``group``. Faults that already fired are not injected again, nor
        are the host's faults (crash, hang, nan) timed before the incarnation starts: the hosts
        run up to ``window`` steps ahead of the driver, so one may have fired unseen."""
        since = first_step * self.run.step_s if self.run.clock == "lockstep" else self.t
        run = replace(self.run, faults=tuple(f for f in self.run.faults if f not in self._fired
                                             and (f.on_node or f.at_s >= since - 1e-9)))
        actor = self._actor(group, run)
        info = ray.get(actor.configure.remote(first_step), timeout=120)
        self.where[group] = info["address"]
        self.out.set_peers({group: info["address"]})
        ray.get(actor.start.remote(None, self.where), timeout=60)
        return HostHandle(group, actor, actor.serve.remote(), info, first_step=first_step)

    def start(self) -> None:
        """Create, configure and start every host (in parallel)."""
        init_ray()
        t0 = time.perf_counter()
        machines = {n["NodeManagerHostname"] for n in ray.nodes() if n["Alive"]}
        if not self.run.tcp and len(machines) > 1:
            self.run.tcp = "machines"  # hosts on the other computer are reached over TCP
        tcp = self.inbox.listen_tcp(ray.util.get_node_ip_address()) if self.run.tcp else None
        self.out = dp.open_outlets(self.run.transport, self.run.ipc_dir, self.run.token.encode(),
                                   tcp_everywhere=self.run.tcp == "all")
        self.where[DRIVER] = dp.PeerAddress(dp.machine_id(), tcp)
        self._layout()
        res = {group: self._actor(group, self.run) for group in self.hosting.groups}
        infos = ray.get([a.configure.remote() for a in res.values()], timeout=300)
        self.where.update((g, info["address"]) for g, info in zip(res, infos))
        self.out.set_peers(self.where)
        if self.run.clock == "wall":  # the run clock starts once every host is configured
            self.run.wall_t0 = time.time() + WALL_START_LEAD_S
        ray.get([a.start.remote(self.run.wall_t0, self.where) for a in res.values()], timeout=60)
        for (group, actor), info in zip(res.items(), infos):
            self.hosts[group] = HostHandle(group, actor, actor.serve.remote(), info)
        log.info("started %d hosts in %.1f s", len(self.hosts), time.perf_counter() - t0)
        if self.run.clock == "wall":
            self._warn_realtime(self.realtime(wait_s=2.0))

    def realtime(self, wait_s: float = 0.0) -> dict[str, Any]:
        """Group → what its host's time-critical threads got and its wall loop's GC pauses
        (host.NodeHost.realtime_report), from the live hosts; kept in ``last_realtime``."""
        live = {g: h.actor.realtime.remote(wait_s) for g, h in self.hosts.items() if h.alive}
        out: dict[str, Any] = {}
        for g, ref in live.items():
            try:
                out[g] = ray.get(ref, timeout=10 + wait_s)
            except Exception as e:  # noqa: BLE001 - a host died meanwhile
                out[g] = {"error": f"{type(e).__name__}: {e}"}
        self.last_realtime = dict(sorted(out.items()))
        return self.last_realtime

    @staticmethod
    def _warn_realtime(got: dict[str, Any]) -> None:
        """One warning for the run, naming the groups, when hosts did not get the real-time
        settings their groups ask for (each host's own lines are in its log and in
        report.json's ``realtime``)."""
        refused: dict[str, str] = {}
        unlocked: dict[str, str] = {}
        for g, r in got.items():
            rt = r.get("realtime") or {}
            why = [t["refused"] for t in rt.get("threads", {}).values() if t["refused"]]
            if why:
                refused[g] = why[0]
            if rt.get("memory", "").startswith("refused"):
                unlocked[g] = rt["memory"].removeprefix("refused: ")
        parts = []
        if refused:
            parts.append(f"real-time scheduling refused for {', '.join(refused)} "
                         f"({'; '.join(sorted(set(refused.values())))}): their time-critical "
                         "threads run at normal priority (grant CAP_SYS_NICE, or an RLIMIT_RTPRIO "
                         "of at least the graph's priorities)")
        if unlocked:
            parts.append(f"memory not locked for {', '.join(unlocked)} "
                         f"({'; '.join(sorted(set(unlocked.values())))})")
        if parts:
            log.warning("realtime: %s", "; ".join(parts))

    def dataplane(self) -> dict[str, Any]:
        """The transport, when TCP was used, each host's (and the driver's) TCP address (None:
        Unix sockets or ZeroMQ only), and each host's inbox counters as last asked (foreign
        frames dropped, connections refused: see fsactors.dataplane.sockets)."""
        return {"transport": self.run.transport, "tcp": self.run.tcp,
                "inbox": dict(sorted(self.last_inbox.items())),
                "tcp_addresses": {g: (f"{a.tcp[0]}:{a.tcp[1]}" if a.tcp else None)
                                  for g, a in sorted(self.where.items())}}

    def placement(self) -> dict[str, str]:
        """Group (of the actor layout) → Ray node id it runs on."""
        return {g: h.info.get("node_id", "") for host, h in self.hosts.items()
                for g in self.host_groups[host]}

    # --- messages ------------------------------------------------------------------------------

    def _broadcast(self, parts: list[bytes]) -> None:
        for g, h in self.hosts.items():
            if h.alive:
                self.out.send(g, parts)

    def _control(self, op: dict[str, Any]) -> None:
        self._broadcast([b"C", pickle.dumps(op)])

    def _dispatch(self, parts: list[bytes]) -> None:
        kind = parts[0]
        if kind == b"B":  # a host's batch: (topic, step, payload) triples
            for i in range(1, len(parts), 3):
                self.on_data(parts[i], parts[i + 1], parts[i + 2])
        elif kind == b"M":  # a host's MCAP records (summary, records)
            self.on_records(parts[1], parts[2])
        elif kind == b"K":  # steps a host has done: [(step, info)], then what it sent of them
            group = parts[1].decode()
            for i in range(3, len(parts), 3):
                step = dp.unpack_step(parts[i + 1])
                if step < self.step:  # (a step done without it: a host declared dead)
                    self.on_data(parts[i], parts[i + 1], parts[i + 2])
                else:
                    self._held.setdefault(step, {}).setdefault(group, []).extend(parts[i:i + 3])
            for step, info in pickle.loads(parts[2]):
                if step >= self.step:
                    self._done.setdefault(step, set()).add(group)
                    self._step_trace.setdefault(step, {})[group] = info.get("trace", ())

    def pump(self, timeout_ms: float) -> bool:
        """Dispatch what arrives within ``timeout_ms``, then everything queued behind it; False
        if nothing came."""
        parts = dp.recv_sending(self.inbox, self.out, timeout_ms)
        if parts is None:  # idle for timeout_ms
            if self.on_drained is not None and timeout_ms > 0:
                self.on_drained(True)
            return False
        while parts is not None:
            self._dispatch(parts)
            parts = self.inbox.recv(0)
        if self.on_drained is not None:
            self.on_drained(False)
        return True

    # --- supervision ---------------------------------------------------------------------------

    def _dead_hosts(self) -> list[str]:
        live = {h.serve_ref: g for g, h in self.hosts.items() if h.alive}
        if not live:
            return []
        ready, _ = ray.wait(list(live), num_returns=len(live), timeout=0)
        return [live[r] for r in ready]

    def _poll_stats(self) -> None:
        """Keep each live host's node stats at most ``STATS_PERIOD_S`` old in ``last_stats``,
        without waiting: a request is taken when it is answered (a host that died since may
        have answered), the next one sent after the period."""
        if self._stats_asked:
            ready, _ = ray.wait(list(self._stats_asked.values()),
                                num_returns=len(self._stats_asked), timeout=0)
            for g, ref in list(self._stats_asked.items()):
                if ref in ready:
                    del self._stats_asked[g]
                    try:
                        self.last_stats[g], self.last_inbox[g] = ray.get(ref)
                    except Exception:  # noqa: BLE001 - died meanwhile: keep the last ones
                        pass
        now = time.monotonic()
        if now >= self._stats_due:
            self._stats_due = now + STATS_PERIOD_S
            for g, h in self.hosts.items():
                if h.alive and g not in self._stats_asked:
                    self._stats_asked[g] = h.actor.stats.remote()

    def _declare_dead(self, group: str, what: str, detail: str = "") -> None:
        h = self.hosts[group]
        h.alive = False
        self.stats.events.append(Event(self.t, self.step, group, what, detail))
        log.warning("host %s %s at t=%.3f %s", group, what, self.t, detail)
        for f in self.run.faults:
            if f.node in self.hosting.groups[group] and f.at_s <= self.t + 1e-9:
                self._fired.add(f)
        self._control({"op": "dead", "group": group})

    def _reason(self, group: str) -> str:
        try:
            err = ray.get(self.hosts[group].serve_ref, timeout=0)
            return f"loop ended: {err}" if err else "loop ended"
        except Exception as e:  # noqa: BLE001 - ActorDiedError and friends
            return type(e).__name__

    def _kill_hung(self, silent: set[str]) -> None:
        """Of the hosts that have not finished the step, kill those stuck inside a node callback
        for longer than ``hang_timeout_s`` (the others are waiting for them)."""
        for g in sorted(silent):
            h = self.hosts[g]
            if not h.alive:
                continue
            try:
                busy = ray.get(h.actor.busy_s.remote(), timeout=max(1.0, self.hang_timeout_s))
            except Exception:  # noqa: BLE001 - unresponsive or dead: treat as hung
                busy = ("?", float("inf"))
            if busy is not None and busy[1] > self.hang_timeout_s:
                self._take_records(h)
                try:
                    ray.kill(h.actor, no_restart=True)
                except Exception:  # noqa: BLE001 - already gone
                    pass
                self._declare_dead(g, "hung", f"node {busy[0]} stuck for {busy[1]:.1f} s")

    def _take_records(self, h: HostHandle) -> None:
        """A hung host's MCAP records not yet sent (its loop is stuck in a node callback, not
        recording), so the recording keeps what led up to the hang."""
        if self.on_records is None or not self.run.record_mcap:
            return
        try:
            records = ray.get(h.actor.take_records.remote(), timeout=2.0)
        except Exception:  # noqa: BLE001 - unresponsive: its last period is lost
            return
        if records:
            self.on_records(*records)

    def _restart_dead(self) -> None:
        for g, h in list(self.hosts.items()):
            if h.alive or h.restarts < 0:
                continue
            groups = self.hosting.spec.groups
            max_r = groups[g].max_restarts if g in groups else 3
            if not self.restart_policy(g, self.t):
                continue
            if h.restarts >= max_r:
                self.stats.events.append(Event(self.t, self.step, g, "gave_up", f"{h.restarts} restarts"))
                h.restarts = -1  # never again
                continue
            time.sleep(min(2.0, 0.1 * 2**h.restarts))  # backoff (simulated time is paused)
            try:
                ray.kill(h.actor, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone
                pass
            first = self.next_tick  # ticks already sent went to the dead incarnation
            new = self._spawn(g, first_step=first)
            new.restarts = h.restarts + 1
            self.hosts[g] = new
            self._control({"op": "alive", "group": g, "step": first,
                           "address": self.where[g]})
            self.stats.events.append(Event(self.t, self.step, g, "restarted", f"#{new.restarts}"))

    # --- lockstep ------------------------------------------------------------------------------

    def _send_ticks(self, max_step: int) -> None:
        """Keep up to ``window`` steps ticked ahead, a host starting step k+1 as soon as its
        inputs of step k are complete without waiting for the driver to hear from everyone.
        The ticks go in batches (once half the window is used up) and the hosts report their
        steps done in batches of ``run.done_every`` (half the window): per host, one message
        each way every few steps instead of two per step."""
        if self.next_tick > self.step + self.window // 2 or self.next_tick > max_step:
            return
        end = min(self.step + self.window, max_step + 1)
        ticks = [dp.pack_tick(k, k * self.run.step_s) for k in range(self.next_tick, end)]
        self._broadcast([b"T", *ticks])
        self.next_tick = end

    def step_once(self, max_step: int | None = None) -> None:
        """Complete one lockstep step on every live host."""
        k = self.step
        self.t = k * self.run.step_s
        self._send_ticks(k if max_step is None else max_step)
        started = time.monotonic()
        last_check = started
        while True:
            live = {g for g, h in self.hosts.items() if h.alive and h.first_step <= k}
            done = self._done.get(k, set())
            if live <= done:
                break
            self.pump(20)
            now = time.monotonic()
            if now - last_check > 0.05:
                last_check = now
                for g in self._dead_hosts():
                    self._declare_dead(g, "died", self._reason(g))
                if now - started > self.hang_timeout_s:
                    self._kill_hung(live - done)
                    started = now
        self.pump(0)
        self._done.pop(k, None)
        self._take_held(k)
        self._add_trace(k, self._step_trace.pop(k, {}))
        self.stats.steps += 1
        self._restart_dead()
        self.step += 1

    def _take_held(self, k: int) -> None:
        """What the hosts sent of step ``k`` (recorded topics, heartbeats), now that it is
        complete, host by host in name order: ``on_message`` and ``until`` see the steps up to
        ``k`` and nothing of later ones, however the hosts batched their reports, as in the
        in-process runtime."""
        held = self._held.pop(k, None)
        if held:
            for host in sorted(held):
                frames = held[host]
                for i in range(0, len(frames), 3):
                    self.on_data(frames[i], frames[i + 1], frames[i + 2])

    def _add_trace(self, k: int, traces: dict[str, Any]) -> None:
        """Step ``k``'s trace entries, host → its entries in publishing order, in canonical
        order: by the actor layout's group of the publisher (hosts answer in any order, a
        merged host for several groups), each group's in its publishing order."""
        by_group: dict[str, list[tuple]] = {}
        group_of = self.graph.group_of
        for host, entries in traces.items():
            if len(self.host_groups.get(host, ())) == 1:
                by_group.setdefault(host, []).extend(entries)
                continue
            for entry in entries:
                by_group.setdefault(group_of(entry[0].partition("/")[0]), []).append(entry)
        for group in sorted(by_group):
            self.trace.extend((k, group, *entry) for entry in by_group[group])

    def run_lockstep(self, until: Callable[["Driver"], bool], max_sim_time_s: float,
                     progress: Callable[["Driver"], None] | None = None) -> None:
        t0 = time.perf_counter()
        last = math.floor(max_sim_time_s / self.run.step_s + 1e-9)
        self._poll_stats()
        while self.step <= last:
            self.step_once(last)
            if self.step % 25 == 0:
                self._poll_stats()
                if progress is not None:
                    progress(self)
            if until(self):
                break
        self.stats.wall_s += time.perf_counter() - t0

    # --- wall clock ----------------------------------------------------------------------------

    def run_wall(self, until: Callable[["Driver"], bool], max_time_s: float,
                 progress: Callable[["Driver"], None] | None = None) -> None:
        """Watch a wall-clock run for ``max_time_s`` seconds from now (or until ``until``)."""
        t0 = time.perf_counter()
        last = 0.0
        self._poll_stats()
        while True:
            self.t = time.time() - self.run.wall_t0
            if time.perf_counter() - t0 > max_time_s or until(self):
                break
            self.pump(20)
            for g in self._dead_hosts():
                self._declare_dead(g, "died", self._reason(g))
            self._restart_dead()
            self._poll_stats()
            if progress is not None and self.t - last > 0.25:
                last = self.t
                progress(self)
        self.stats.wall_s += time.perf_counter() - t0

    # --- lifecycle and teardown ----------------------------------------------------------------

    def lifecycle(self, node: str, action: str) -> None:
        """activate / deactivate a node (applied at the host's next step boundary)."""
        h = self.hosts[self.hosting.group_of(node)]
        ray.get(h.actor.lifecycle.remote(node, action), timeout=30)

    def host_stats(self) -> dict[str, Any]:
        """Node → its stats: the live hosts' now, a dead host's the last it gave (at most
        ``STATS_PERIOD_S`` before it died), marked ``"host_alive": False``."""
        out: dict[str, Any] = {}
        for g, h in self.hosts.items():
            if h.alive:
                try:
                    self.last_stats[g], self.last_inbox[g] = ray.get(h.actor.stats.remote(), timeout=10)
                except Exception:  # noqa: BLE001 - a host died meanwhile: its last ones
                    pass
            for node, st in self.last_stats.get(g, {}).items():
                out[node] = {**st, "host_alive": h.alive}
        return out

    def shutdown(self) -> None:
        self._control({"op": "stop"})
        refs = [h.actor.stop.remote() for h in self.hosts.values() if h.alive]
        try:
            if refs:  # (none: a start that was interrupted, maybe before Ray ran)
                ray.get(refs, timeout=20)
        except Exception:  # noqa: BLE001 - stop what can be stopped
            pass
        if self.run.record_mcap:  # the hosts' last records, sent as they stopped
            while self.pump(100):
                pass
        for h in self.hosts.values():
            try:
                ray.kill(h.actor, no_restart=True)
            except Exception:  # noqa: BLE001
                pass
        if self.out is not None:
            self.out.close()
        self.inbox.close()
        self.codec.close()
