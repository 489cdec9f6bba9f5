"""NodeHost: runs a group of co-located nodes in one process (a Ray actor, or a test).

The host owns the group's inbox, delivers inputs by their policy, fires timers, publishes outputs
on the data plane, publishes heartbeats and applies injected faults. It has no Ray import: the
Ray actor in :mod:`fsactors.runtime.ray_host` only wraps it. Its parts, each testable alone:
``routing`` (tables from the graph), ``gate`` (lockstep), ``inputs`` (queues), ``slot`` (a node's
state, heartbeat); recording, tracing and probes attach through its ``hooks``.

Lockstep protocol (deterministic). The driver sends ``TICK(k, t)`` (a few steps ahead: ticks
queue up, and the END markers alone pace the steps); the host runs its nodes in the graph's
topological order. Before a node runs step ``k`` the host waits for ``END(k, u)`` from every
remote upstream ``u`` (forward edges) and ``END(k-1, u)`` for feedback edges; every data message
carries the producer's step, so a node consumes exactly the messages of steps ``≤ k`` (forward) or
``≤ k-1`` (feedback), in per-producer FIFO order. After each node the host queues ``END(k, node)``
for the hosts that consume it, then builds the heartbeats; it tells the driver its steps done
every ``done_every`` steps (``DONE``), or at once when no tick is left. No message is delivered
"whenever it happens to arrive", so the same seed gives the same trace.

Sends in lockstep: a send wakes the receiver, and on a loaded machine every wake-up is a trip
through the scheduler, so a host sends each peer as few batches a step as the peer can use
(bench/README.md, simspeed.py): after the turn of a node that lets the peer run a node more of
the step (``Routes.flush_after``), at the end of the step (what is left: feedback ENDs, the
heartbeats) and, so that no host ever waits holding what another needs, before it waits for an
input. The driver's messages (the recorded topics, the thinned heartbeats) go with ``DONE``,
which the driver needs before it takes them into account anyway. A ``crash`` or ``hang`` fault
first sends what is pending, as the host would have before it died.

Wall mode: messages are delivered as they arrive, timers follow the wall clock. A timer of a
node with a trigger input (``Input(trigger=True)``: the EKF's IMU, the controller's state) locks
its phase to that input (:class:`~fsactors.phaselock.PhaseLock`), and those nodes run first in
each turn of the loop: a sensor's sample becomes a command in one pass, as within a lockstep
step, not a timer's phase later.

Either way every message is checked as it is delivered (:func:`~fsactors.runtime.inputs.rejection`:
its stamp within a window of the run clock, its values valid for its type); one that fails never
reaches the node, is counted in the node's heartbeat (``rejected``, ``last_rejected``) and holds
nothing up.
"""

from __future__ import annotations

import collections
import math
import os
import pickle
import time
import traceback
from collections.abc import Collection
from pathlib import Path
from typing import Any, Callable

from fsactors import dataplane as dp
from fsactors.actors.base import NodeContext
from fsactors.messages import Heartbeat, Lifecycle, LifecycleCommand, Message, ParamUpdate, has_nan
from fsactors.phaselock import PhaseLock
from fsactors.graph.spec import HEARTBEAT_INPUT, Graph
from fsactors.runtime.faults import nanify
from fsactors.runtime.gcpacer import GcPacer
from fsactors.runtime.gate import LockstepGate
from fsactors.runtime.heartbeat_thinning import HeartbeatThinner
from fsactors.runtime.hooks import HostHooks, attach_named
from fsactors.runtime.inputs import InputQueue, rejection
from fsactors.runtime.realtime import RealtimeThreads
from fsactors.runtime.routing import Routes
from fsactors.runtime.run_info import DRIVER, HB_PREFIX, RunInfo
from fsactors.runtime.session import describe as describe_session
from fsactors.runtime.slot import Slot
from fsactors.runtime.tracing import Tracer


DRAIN_MAX = 256  # receives without waiting after a wall loop's wait (peers keep sending)


class NodeHost:
    """Hosts the nodes of one group of a validated graph."""

    def __init__(self, graph: Graph, group: str, run: RunInfo):
        self.graph = graph
        self.group = group
        self.run = run
        self.names = list(graph.groups[group])
        self.slots: list[Slot] = []
        self.by_name: dict[str, Slot] = {}
        self.codec = dp.Codec(shm_prefix=f"fsa{run.run_id[-8:]}{group[:12]}")
        self.inbox: dp.Inbox | None = None  # in configure
        self.out: dp.Outlets | None = None
        self.hooks = HostHooks()
        self.recording: Any = None  # its HostRecording (run.record_mcap), in configure
        self.routes: Routes | None = None
        self.gate = LockstepGate(graph.group_of)
        self.stopped = False
        self.ticks: collections.deque[tuple[int, float]] = collections.deque()
        self.step = -1
        self.now = 0.0
        self._pending_ops: list[tuple[str, str]] = []
        self.in_callback: tuple[str, float] | None = None  # (node, monotonic start) while busy
        self._done: list[tuple[int, dict[str, Any]]] = []  # steps done, not yet told the driver
        self.local_subs: dict[str, list[tuple[Slot, str]]] = {}  # topic -> local (slot, input)
        self.hb_local: list[Slot] = []  # local heartbeat collectors
        # frames (topic, step, payload)* for the driver, sent as one batch: with DONE (lockstep),
        # after each node's turn (wall clock)
        self._to_driver: list[bytes] = []
        # per remote host: records (b"D", topic, step, payload) and (b"E", node, step), sent as
        # one batch: when the peer can use them (lockstep, module docstring), after each node's
        # turn (wall clock)
        self.to_hosts: dict[str, list[bytes]] = {}
        self._driver_hb = HeartbeatThinner(run.driver_heartbeat_period_s)
        self.recorded: dict[int, list[tuple[str, Message]]] = {}
        self.off_machine: set[str] = set()  # hosts on other machines: no shared memory there
        # wall clock: the group's real-time settings (None: none asked) and the GC pacing
        spec_rt = graph.realtime(group) if run.clock == "wall" else None
        self.rt = RealtimeThreads(spec_rt, group) if spec_rt is not None else None
        self.gc = GcPacer()
        self.loop_guard: Any = None  # the wall loop's ThreadGuard once it runs

    # --- setup ---------------------------------------------------------------------------------

    def configure(self, ip: str = "127.0.0.1") -> dict[str, Any]:
        """Create and configure the nodes, bind the inbox (also on TCP at ``ip`` when the run
        spans machines). Returns info for the driver, with the host's ``address``
        (:class:`~fsactors.dataplane.PeerAddress`)."""
        g, spec, run = self.graph, self.graph.spec, self.run
        if run.trace:
            Tracer().attach(self.hooks)
        if run.record_mcap:
            from fsactors.recording.host_records import HostRecording

            self.recording = HostRecording(self)
            self.recording.attach(self.hooks)
        routes = self.routes = Routes.build(
            g, self.group, run.record, self.recording.driver_topics if self.recording else (),
            run.heartbeats_to_driver)
        floor = run.extra.get("wall_heartbeat_floor_s", 0.3) if run.clock == "wall" else 0.0
        nodes_info = {
            n: {"critical": s.critical, "group": s.group or n,
                "heartbeat_timeout_s": max(s.heartbeat_timeout_s, floor)}
            for n, s in spec.nodes.items()
        }
        if self.rt is not None:
            self.rt.lock_memory()
        ctx_base = dict(seed=run.seed, mission=run.mission, realtime=self.rt,
                        run_dir=Path(run.run_dir) if run.run_dir else None,
                        clock=run.clock, vehicle=g.vehicle,
                        extra={**run.extra, "nodes": nodes_info})
        faults = {f.node: f for f in run.faults if not f.on_node}
        replayed = [n for n in self.names if n in run.replayed]
        if replayed and run.replay:
            from fsactors.recording.replay_io import recorded_steps

            topics = {f"{n}/{port}" for n in replayed for port in g.node_class(n).outputs}
            self.recorded = recorded_steps(run.replay, topics, run.step_s)
        for name in self.names:
            ns = spec.nodes[name]
            cls = g.node_class(name)
            node = cls(name, g.params[name])
            if name not in replayed:
                node.configure(NodeContext(**ctx_base))
                for f in run.faults:
                    if f.node == name and f.on_node:
                        node.on_fault(f.kind, f.at_s, f.duration_s)
            else:
                node.lifecycle = Lifecycle.INACTIVE
            slot = Slot(name, node, cls.period_s(g.params[name]), ns.critical)
            slot.replay = name in replayed
            slot.fault = faults.get(name)
            for p in routes.inputs[name]:
                slot.inputs[p.name] = InputQueue(p.name, p.spec, p.control, p.feedback)
            slot.triggers = frozenset(n for n in slot.inputs
                                      if n in cls.inputs and cls.inputs[n].trigger)
            slot.fwd_remote, slot.fb_remote = routes.fwd_remote[name], routes.fb_remote[name]
            autostart = ns.autostart if ns.autostart is not None else cls.autostart
            if autostart:
                node.activate()
                slot.activated_at = 0.0
            self.slots.append(slot)
        by_name = self.by_name = {s.name: s for s in self.slots}
        self.hb_local = [by_name[n] for n in routes.collectors]
        self.local_subs = {t: [(by_name[n], inp) for n, inp in subs]
                           for t, subs in routes.local_subs.items()}
        token = run.token.encode()
        self.inbox = dp.open_inbox(run.transport, run.ipc_dir, self.group, token)
        self.out = dp.open_outlets(run.transport, run.ipc_dir, token,
                                   tcp_everywhere=run.tcp == "all")
        tcp = self.inbox.listen_tcp(ip) if run.tcp else None
        attach_named(self, run.host_hooks)
        return {"group": self.group, "nodes": self.names, "pid": os.getpid(),
                "address": dp.PeerAddress(dp.machine_id(), tcp)}

    def set_peers(self, where: dict[str, dp.PeerAddress]) -> None:
        """Where the other hosts (and the driver) listen: before the loop starts, and for a
        restarted host."""
        self.out.set_peers(where)
        here = dp.machine_id()
        self.off_machine |= {h for h, a in where.items() if a.machine != here}
        self.off_machine -= {h for h, a in where.items() if a.machine == here}

    def rejoin(self, step: int) -> None:
        """This incarnation starts at ``step`` (after a restart)."""
        self.gate.first_step = step
        for s in self.slots:
            s.next_timer = step * self.run.step_s

    def request_lifecycle(self, node: str, action: str) -> None:
        """Queue ``activate``/``deactivate`` for ``node``; applied at the next step boundary."""
        self._pending_ops.append((node, action))

    # --- data plane ----------------------------------------------------------------------------

    def publish(self, topic: str, msg: Message, step: int) -> None:
        """Deliver ``msg`` to the local subscribers of ``topic`` and queue it for the remote
        ones (sent by :meth:`send_peers` and with DONE in lockstep, by :meth:`flush_out` on the
        wall clock), then call the ``on_publish`` hooks."""
        for slot, inp in self.local_subs.get(topic, ()):
            slot.inputs[inp].push((step, msg), slot)
        hosts = self.routes.remote_hosts.get(topic)
        payload = None
        if hosts:
            payload, plain = self.codec.dumps_checked(msg)
            record = [b"D", topic.encode(), dp.pack_step(step), payload]
            inline = None  # the same without shared memory, for hosts on other machines
            dead = self.gate.dead_groups
            for h in hosts:
                rec = record
                if not plain and h in self.off_machine:
                    if inline is None:
                        inline = [*record[:3], pickle.dumps(msg, protocol=5)]
                    rec = inline
                if h == DRIVER:
                    self._to_driver += rec[1:]
                elif h not in dead:
                    self.to_hosts.setdefault(h, []).extend(rec)
            if not plain:
                payload = None
        for hook in self.hooks.on_publish:
            hook(topic, msg, step, payload)

    def flush_out(self) -> None:
        """Send what was published since the last flush, one batch per receiver (driver: ``B``
        then (topic, step, payload)*; host: ``R`` then its records in order). After each node's
        turn on the wall clock: a crash of a later node loses none of an earlier one's messages,
        and the host downstream starts before this one has built its heartbeats."""
        if self._to_driver:
            self.out.send(DRIVER, [b"B", *self._to_driver])
            self._to_driver = []
        if self.to_hosts:
            for h, records in self.to_hosts.items():
                if h not in self.gate.dead_groups:
                    self.out.send(h, [b"R", *records])
            self.to_hosts = {}

    def _send_end(self, node: str, step: int, targets: set[str]) -> None:
        record = [b"E", node.encode(), dp.pack_step(step)]
        for h in targets - self.gate.dead_groups:
            self.to_hosts.setdefault(h, []).extend(record)

    def _on_data(self, topic_b: bytes, step_b: bytes, payload: bytes) -> None:
        topic, step = topic_b.decode(), dp.unpack_step(step_b)
        msg = pickle.loads(payload)  # (Codec.loads: frames come as views of shared memory)
        if topic.startswith(HB_PREFIX):
            for slot in self.hb_local:
                st = slot.inputs[HEARTBEAT_INPUT]
                for hb in msg:
                    st.push((step, hb), slot)
            return
        for slot, inp in self.local_subs.get(topic, ()):
            slot.inputs[inp].push((step, msg), slot)

    def _dispatch(self, parts: list[bytes]) -> None:
        kind = parts[0]
        if kind == b"R":  # a host's batch: D and E records in the order they were made
            i, n = 1, len(parts)
            while i < n:
                if parts[i] == b"D":
                    self._on_data(parts[i + 1], parts[i + 2], parts[i + 3])
                    i += 4
                else:
                    self.gate.end(parts[i + 1].decode(), dp.unpack_step(parts[i + 2]))
                    i += 3
        elif kind == b"T":  # ticks of one or more steps
            self.ticks.extend(dp.unpack_tick(p) for p in parts[1:])
        elif kind == b"C":
            self._control(pickle.loads(parts[1]))

    def _control(self, op: dict[str, Any]) -> None:
        what = op["op"]
        if what == "dead":
            self.gate.dead(op["group"])
        elif what == "alive":
            if "address" in op:  # where the new incarnation listens
                self.set_peers({op["group"]: op["address"]})
            self.gate.alive(op["group"], op["step"], self.graph.groups.get(op["group"], ()))
        elif what == "stop":
            self.stopped = True
        elif what == "lifecycle":
            self.request_lifecycle(op["node"], op["action"])

    def pump(self, timeout_ms: float | None) -> bool:
        """Receive and dispatch one message, then what that receive read with it (no second
        wait on the kernel per message: what arrives meanwhile is the next call's). False on
        timeout (sooner than ``timeout_ms`` while sent messages wait for a peer: they are
        retried)."""
        parts = dp.recv_sending(self.inbox, self.out, timeout_ms)
        if parts is None:
            return False
        while parts is not None:
            self._dispatch(parts)
            parts = self.inbox.buffered()
        return True

    # --- lockstep ------------------------------------------------------------------------------

    def run_lockstep(self) -> None:
        """The host's loop in lockstep mode; returns when the driver says stop."""
        while not self.stopped:
            if not self.ticks:
                self.pump(200)
                continue
            step, t = self.ticks.popleft()
            if step >= self.gate.first_step:
                self.do_step(step, t)
        self.hooks.exit()  # (the driver drains its inbox after the stop)

    def do_step(self, step: int, t: float) -> None:
        """Run every node's step ``step`` at run time ``t``, each once its remote inputs of the
        step are complete (the gate), then the heartbeats and the step-done hooks."""
        self.step, self.now = step, t
        self._apply_ops(t)
        gate = self.gate
        flush_after = self.routes.flush_after
        for slot in self.slots:
            if not gate.ready(slot.fwd_remote, slot.fb_remote, step):
                self.send_peers()  # never wait holding what a peer may need to get here
                while not gate.ready(slot.fwd_remote, slot.fb_remote, step) and not self.stopped:
                    self.pump(100)
            if self.stopped:
                return
            self.run_slot(slot, step, t)
            targets = self.routes.end_targets.get(slot.name)
            if targets:
                self._send_end(slot.name, step, targets)
            peers = flush_after.get(slot.name)
            if peers:
                self.send_peers(peers)
        self.publish_heartbeats(step, t)
        self.send_peers()
        info: dict[str, Any] = {}
        for hook in self.hooks.on_step_done:
            hook(step, t, info)
        self._done.append((step, info))
        if not self.ticks or (step + 1) % self.run.done_every == 0:
            self._send_done()

    def send_peers(self, hosts: Collection[str] | None = None) -> None:
        """Send ``hosts`` (None: every host) what is pending for them, one ``R`` batch each
        (lockstep; a dead host's records are dropped)."""
        pending, dead = self.to_hosts, self.gate.dead_groups
        for h in (list(pending) if hosts is None else hosts):
            records = pending.pop(h, None)
            if records and h not in dead:
                self.out.send(h, [b"R", *records])

    def _send_done(self) -> None:
        """Tell the driver which steps are done, with what it gets of them (``K``: the group,
        the pickled steps, then (topic, step, payload)*): every ``done_every`` steps, or at once
        when no tick is left (the host waits for the driver then)."""
        if self._done:
            self.out.send(DRIVER, [b"K", self.group.encode(), pickle.dumps(self._done),
                                   *self._to_driver])
            self._done, self._to_driver = [], []

    def _send_pending(self) -> None:
        """Send everything pending now (a fault is about to stop this host)."""
        self.send_peers()
        if self._to_driver:
            self.out.send(DRIVER, [b"B", *self._to_driver])
            self._to_driver = []

    # --- node execution ------------------------------------------------------------------------

    def _apply_ops(self, t: float) -> None:
        if not self._pending_ops:
            return
        ops, self._pending_ops = self._pending_ops, []
        for node, action in ops:
            if node in self.by_name:
                self._set_active(self.by_name[node], action == "activate", t)

    def _set_active(self, slot: Slot, active: bool, t: float) -> None:
        was = slot.node.active
        if active:
            slot.node.activate()
            if not was:
                slot.activated_at = t
                slot.next_timer = t
                if slot.lock is not None:
                    slot.lock.reset(t)
                for st in slot.inputs.values():
                    if st.pending is not None:  # hand over the latest message kept while inactive
                        self._call(slot, slot.node.on_input, st.name, st.pending, t)
                        st.pending = None
        else:
            slot.node.deactivate()

    def _call(self, slot: Slot, fn: Callable[..., Any], *args: Any) -> None:
        t0 = time.perf_counter()
        self.in_callback = (slot.name, time.monotonic())
        try:
            fn(*args)
        except Exception as e:  # a node's bug must not take the host down: count and report
            slot.errors += 1
            slot.last_error = f"{type(e).__name__}: {e}"
            slot.node.drain()
            if os.environ.get("FSACTORS_DEBUG"):
                traceback.print_exc()
        self.in_callback = None
        slot.proc_ms.append((time.perf_counter() - t0) * 1e3)

    def _inject(self, slot: Slot, t: float) -> None:
        f = slot.fault
        if f is None or t + 1e-9 < f.at_s:
            return
        slot.fault = None
        if f.kind in ("crash", "hang"):
            self._send_pending()
        if f.kind == "crash":
            self.hooks.exit()  # a flight recorder's last write: up to this step
            os._exit(17)
        elif f.kind == "hang":
            self.in_callback = (slot.name, time.monotonic())
            while True:
                time.sleep(3600)
        elif f.kind == "nan":
            slot.nan_mode = True

    def run_slot(self, slot: Slot, step: int | None, t: float) -> None:
        """One turn of one node at run time ``t``: deliver what its inputs hold up to ``step``
        (lockstep; None: everything, wall mode), fire its timer, publish its outputs."""
        if slot.replay:  # the recording speaks for this node: its outputs of this step
            prefix = slot.name + "/"
            for topic, msg in self.recorded.get(step, ()):
                if topic.startswith(prefix):
                    self.publish(topic, msg, step)
            return
        if slot.fault is not None:
            self._inject(slot, t)
        node = slot.node
        lock = slot.lock
        for st in slot.inputs.values():
            if not st.buf:  # (most inputs, most steps)
                continue
            limit = None if step is None else (step - 1 if st.feedback else step)
            for msg in st.take(limit, slot):
                why = rejection(msg, t)
                if why:  # never reaches the node, never holds the others up
                    slot.rejected += 1
                    slot.last_rejected = f"{st.name}: {why}"
                    continue
                st.count += 1
                st.last_rx = t
                if st.name == "lifecycle" and isinstance(msg, LifecycleCommand):
                    self._set_active(slot, msg.active, t)
                elif st.name == "params" and isinstance(msg, ParamUpdate):
                    self._call(slot, node.on_params, dict(msg.values))
                elif node.active:
                    self._call(slot, node.on_input, st.name, msg, t)
                    if lock is not None and st.name in slot.triggers:
                        lock.trigger()
                elif st.spec is not None:
                    st.pending = msg
        if lock is not None:  # wall clock: the timer follows its trigger inputs
            if node.active and lock.due(t):
                self._call(slot, node.on_timer, t)
                lock.fired(t)
            slot.next_timer = lock.next_wake()
        elif node.active and slot.period and t + 1e-9 >= slot.next_timer:
            self._call(slot, node.on_timer, t)
            slot.next_timer += slot.period
            if slot.next_timer <= t + 1e-9:
                slot.next_timer = t + slot.period
        for port, msg in node.drain():
            if slot.nan_mode:
                msg = nanify(msg)
            if has_nan(msg):
                slot.nan_outputs += 1
                slot.last_error = f"NaN in output {port!r}"
                continue  # never forward a NaN: the supervisor sees it in the heartbeat
            self.publish(f"{slot.name}/{port}", msg, -1 if step is None else step)

    # --- heartbeats ----------------------------------------------------------------------------

    def wants_heartbeats(self) -> bool:
        """Whether anyone takes this host's heartbeats: a collector here or on a live host,
        the driver (it shows them), or a hook (the recording)."""
        return bool(self.hb_local) or not self.routes.hb_targets <= self.gate.dead_groups \
            or bool(self.hooks.on_heartbeats)

    def publish_heartbeats(self, step: int, t: float) -> None:
        """Build every node's heartbeat and send it to the collectors (and, thinned, the
        driver), if anyone takes them."""
        if not self.wants_heartbeats():
            return
        hbs: tuple[Heartbeat, ...] = tuple(s.heartbeat(t) for s in self.slots)
        for slot in self.hb_local:
            st = slot.inputs[HEARTBEAT_INPUT]
            for hb in hbs:
                st.push((step, hb), slot)
        targets = self.routes.hb_targets - self.gate.dead_groups
        topic, at = (HB_PREFIX + self.group).encode(), dp.pack_step(step)
        if DRIVER in targets:  # thinned for the driver; no END
            kept = tuple(hb for hb in hbs if self._driver_hb.keep(hb, t))
            if kept:
                self._to_driver += [topic, at, self.codec.dumps(kept)]
        for hook in self.hooks.on_heartbeats:
            hook(hbs, step, t)
        collectors = targets - {DRIVER}
        if collectors:
            records = [b"D", topic, at, self.codec.dumps(hbs), b"E", topic, at]
            for h in collectors:
                self.to_hosts.setdefault(h, []).extend(records)

    # --- wall clock ----------------------------------------------------------------------------

    def run_wall(self) -> None:
        """The host's loop in wall-clock mode: deliver on arrival, timers on the wall clock.
        With the group's real-time settings the loop runs as a real-time thread and reports
        its CPU time per turn; garbage is collected only while it waits (GcPacer)."""
        guard = self.loop_guard = self.rt.enter("loop") if self.rt is not None else None
        if guard is not None and guard.realtime:
            self.rt.companions()  # the process's other Python threads hold the GIL too
        self.gc.install()
        try:
            self._wall_loop(guard)
        finally:
            self.gc.uninstall()

    def _wall_loop(self, guard: Any) -> None:
        next_hb = time.time() - self.run.wall_t0
        for s in self.slots:
            # each timer on its period's grid of the run clock (k * period), whichever host it
            # runs in: the simulator steps at the run-clock instants a lockstep run steps at,
            # so its sensors' samples are as old at its step as there
            s.next_timer = math.ceil(next_hb / s.period - 1e-9) * s.period if s.period else next_hb
            if s.period and s.triggers:
                s.lock = PhaseLock(s.period, s.next_timer)
        timed = [s for s in self.slots if s.period]
        order = self.wall_order()
        while not self.stopped:
            now = time.time() - self.run.wall_t0
            # no heartbeat wake-ups for nobody (a graph without a supervisor, not recorded)
            due = [s.next_timer for s in timed if s.node.active]
            if self.wants_heartbeats():
                due.append(next_hb)
            wait_ms = max(0.0, (min(due) - now) * 1e3) if due else 200.0
            if self.gc.idle(wait_ms * 1e-3):
                wait_ms = max(0.0, (min(due) - (time.time() - self.run.wall_t0)) * 1e3) \
                    if due else 200.0
            busy0 = time.thread_time()
            self.receive(wait_ms)
            self.now = now = time.time() - self.run.wall_t0
            self._apply_ops(now)
            for slot in order:
                self.run_slot(slot, None, now)
                self.flush_out()
            if now >= next_hb:
                self.publish_heartbeats(-1, now)
                self.flush_out()
                next_hb += self.run.heartbeat_period_s
                if next_hb <= now:
                    next_hb = now + self.run.heartbeat_period_s
            for hook in self.hooks.on_step_done:
                hook(-1, now, {})
            if guard is not None:
                guard.period(time.thread_time() - busy0)
        self.hooks.exit()

    def receive(self, timeout_ms: float) -> None:
        """Wall clock: wait up to ``timeout_ms`` for a message, then take everything already
        waiting, not one frame per peer (``pump``): after this loop was kept off the CPU, the
        peers' messages of that whole time are queued, and the turn must see the newest (a
        supervisor judging heartbeats by the first of them would find its peers silent)."""
        if self.pump(timeout_ms):
            for _ in range(DRAIN_MAX):
                if not self.pump(0):
                    break

    def wall_order(self) -> list[Slot]:
        """The nodes of a turn of the wall loop: first those with a trigger input and the local
        producers of those inputs (a sensor's sample to a command: their outputs go out before
        the others' work of the turn, flush_out follows each node), then the rest; each part
        in the graph's order."""
        first: set[str] = set()
        todo = [s.name for s in self.slots if s.triggers]
        while todo:
            name = todo.pop()
            if name not in first:
                first.add(name)
                inputs = self.graph.spec.nodes[name].inputs
                todo += [inputs[i].node for i in self.by_name[name].triggers
                         if inputs[i].node in self.by_name]
        return ([s for s in self.slots if s.name in first]
                + [s for s in self.slots if s.name not in first])

    # --- teardown ------------------------------------------------------------------------------

    def shutdown(self) -> None:
        if self.rt is not None:
            self.rt.close()
        for s in self.slots:
            try:
                s.node.shutdown()
            except Exception:  # noqa: BLE001 - keep shutting the others down
                traceback.print_exc()
        for end in (self.out, self.inbox):
            if end is not None:
                end.close()
        self.codec.close()

    def inbox_stats(self) -> dict[str, int]:
        """This host's data-plane inbox: frames dropped as foreign, connections refused."""
        return {"bad_frames": self.inbox.bad_frames, "refused": self.inbox.refused}

    def realtime_report(self) -> dict[str, Any]:
        """What this host's time-critical threads got (``realtime``: None when its group asks
        for nothing or the clock is lockstep), the GC pauses of its wall loop and its session (the
        kernel's autogroup: runtime/session.py)."""
        return {"pid": os.getpid(), "realtime": self.rt.report() if self.rt is not None else None,
                "gc": self.gc.report() if self.run.clock == "wall" else None,
                "session": describe_session()}

    def stats(self) -> dict[str, Any]:
        """Per-node counters for the driver and the dashboard."""
        return {s.name: s.stats() for s in self.slots}
