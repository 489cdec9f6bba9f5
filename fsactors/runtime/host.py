"""NodeHost: runs a group of co-located nodes in one process (a Ray actor, or a test).

The host owns the group's inbox, delivers inputs by their policy, fires timers, publishes outputs
on the data plane, publishes heartbeats and applies injected faults. It has no Ray import: the
Ray actor in :mod:`fsactors.runtime.ray_host` only wraps it.

Lockstep protocol (deterministic). The driver sends ``TICK(k, t)`` (a few steps ahead: ticks
queue up, and the END markers alone pace the steps); the host runs its nodes in the graph's
topological order. Before a node runs step ``k`` the host waits for ``END(k, u)`` from every
remote upstream ``u`` (forward edges) and ``END(k-1, u)`` for feedback edges; every data message
carries the producer's step, so a node consumes exactly the messages of steps ``≤ k`` (forward) or
``≤ k-1`` (feedback), in per-producer FIFO order. After each node the host sends ``END(k, node)`` to
the hosts that consume it, then builds and sends the heartbeats; it tells the driver its steps
done every ``done_every`` steps (``DONE``), or at once when no tick is left. No message is
delivered "whenever it happens to arrive", so the same seed gives the same trace.

Wall mode: messages are delivered as they arrive, timers follow the wall clock.

Either way every message is checked as it is delivered (:func:`rejection`: its stamp within a
window of the run clock, its values valid for its type); one that fails never reaches the node,
is counted in the node's heartbeat (``rejected``, ``last_rejected``) and holds nothing up.

Recording (``RunInfo.record_mcap``): the host encodes what its nodes publish as MCAP records
(:mod:`fsactors.recording.mcap_records`) and sends them to the driver every ``record_period_s`` of
run clock (simulated time in lockstep), and what is left when it stops.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import pickle
import secrets
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fsactors.actors.base import Node, NodeContext
from fsactors.messages import (
    Heartbeat,
    LifecycleCommand,
    Lifecycle,
    Message,
    ParamUpdate,
    digest,
    has_nan,
)
from fsactors.dataplane import transport as tp
from fsactors.runtime.config import CONTROL_INPUTS, HEARTBEAT_INPUT, Graph, InputSpec
from fsactors.runtime.heartbeat_thinning import HeartbeatThinner
from fsactors.recording.mcap_records import RecordEncoder, recorded_by_driver
from fsactors.dataplane.sockets import PeerAddress, machine_id

DRIVER = "_driver"
HB_PREFIX = "_hb:"  # pseudo-node publishing a host's heartbeats


# The run-clock window a delivered message's stamp must lie in (s): a little ahead (the clocks of
# two computers, a producer's own latency compensation), and not so old that it can only be a
# stuck or replayed sample. Outside it the message is rejected and counted, never delivered.
STAMP_AHEAD_S = 1.0
STAMP_MAX_AGE_S = 10.0
# Messages an input buffers at most (or its queue depth if larger): in lockstep a buffer holds
# a few steps' messages, in wall mode those of one pump; past it the oldest go, counted as drops.
INPUT_BUFFER_CAP = 4096

HOST_FAULTS = ("crash", "hang", "nan")  # applied by the host at ``at_s``
NODE_FAULTS = ("gnss_dropout", "can_burst")  # last ``duration_s``, handed to ``Node.on_fault``
FAULT_SYNTAX = ("NODE:KIND@SECONDS or NODE:KIND@START+DURATION, "
                "e.g. ekf:crash@12, sim:gnss_dropout@10.5+2")


@dataclass(frozen=True)
class Fault:
    """An injected fault: ``kind`` at run time ``at_s``; a node fault lasts ``duration_s`` (s)."""

    node: str
    kind: str
    at_s: float
    duration_s: float | None = None

    @property
    def on_node(self) -> bool:
        """True for a fault the node itself applies (through ``Node.on_fault``)."""
        return self.duration_s is not None

    @classmethod
    def parse(cls, text: str) -> "Fault":
        """Parse ``NODE:KIND@SECONDS`` (crash | hang | nan) or ``NODE:KIND@START+DURATION``
        (gnss_dropout | can_burst); times in run-clock seconds."""
        try:
            node, rest = text.split(":", 1)
            kind, when = rest.split("@", 1)
            at, plus, dur = when.partition("+")
            fault = cls(node.strip(), kind.strip(), float(at), float(dur) if plus else None)
        except ValueError:
            raise ValueError(f"bad fault {text!r}: expected {FAULT_SYNTAX}") from None
        why = cls._problem(fault)
        if why:
            raise ValueError(f"bad fault {text!r}: {why}")
        return fault

    @staticmethod
    def _problem(f: "Fault") -> str:
        """What is wrong with a parsed fault ("" if nothing)."""
        if not f.node:
            return "no node before ':'"
        if f.kind in HOST_FAULTS and f.on_node:
            return f"{f.kind} takes no duration (NODE:KIND@SECONDS)"
        if f.kind in NODE_FAULTS and not f.on_node:
            return f"{f.kind} needs a duration (NODE:KIND@START+SECONDS)"
        if f.kind not in HOST_FAULTS + NODE_FAULTS:
            return f"kind must be one of {', '.join(HOST_FAULTS + NODE_FAULTS)}"
        if not (math.isfinite(f.at_s) and f.at_s >= 0):
            return "time must be >= 0"
        if f.on_node and not (math.isfinite(f.duration_s) and f.duration_s > 0):
            return "duration must be > 0"
        return ""


@dataclass
class RunInfo:
    """What every host of a run needs to know."""

    run_id: str
    ipc_dir: str
    clock: str = "lockstep"
    step_s: float = 0.01
    seed: int = 0
    mission: str = ""
    run_dir: str | None = None
    faults: tuple[Fault, ...] = ()
    record: tuple[str, ...] | str = ()  # topics sent to the driver; "all" for every topic
    # the hosts record their outputs and heartbeats to MCAP for the driver's Recorder (the
    # camera frames go to the driver, which records them: mcap_records.recorded_by_driver)
    record_mcap: bool = False
    record_first_id: int = 0  # this host's first MCAP id (set by the driver per incarnation)
    heartbeats_to_driver: bool = False  # the driver shows them (dashboard); always with "all"
    record_period_s: float = 0.1  # run-clock s between a recording host's batches of records
    done_every: int = 4  # lockstep: steps a host reports done together (driver.Driver.window)
    transport: str = field(default_factory=tp.default_transport)  # one of tp.TRANSPORTS
    # TCP between hosts on different machines ("machines", set by the driver for a cluster
    # that spans more than one), between every two ("all": FSACTORS_DATAPLANE_TCP=all, to try
    # the car's two-computer data plane on one machine) or never ("")
    tcp: str = field(default_factory=lambda: os.environ.get("FSACTORS_DATAPLANE_TCP", ""))
    token: str = field(default_factory=lambda: secrets.token_hex(16))  # TCP connections show it
    trace: bool = False  # send a digest of every message with the steps done
    wall_t0: float = 0.0  # time.time() at run start (wall mode)
    heartbeat_period_s: float = 0.02  # wall mode
    driver_heartbeat_period_s: float = 0.1  # heartbeats for the driver (recording, dashboard)
    replay: str | None = None  # recording whose outputs stand in for the ``replayed`` nodes
    replayed: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)


def rejection(msg: Any, now: float) -> str:
    """Why ``msg`` may not be delivered at run-clock time ``now`` (s), "" if it may: its stamp
    outside [now - STAMP_MAX_AGE_S, now + STAMP_AHEAD_S], or what :meth:`Message.problem`
    finds."""
    try:
        s = msg.stamp
        if not now - STAMP_MAX_AGE_S <= s <= now + STAMP_AHEAD_S:
            return (f"stamp {s!r} outside [{now - STAMP_MAX_AGE_S:.3f}, "
                    f"{now + STAMP_AHEAD_S:.3f}] s of the run clock")
        return msg.problem()
    except Exception as e:  # noqa: BLE001 - not a message at all (a foreign peer's object)
        return f"not a message: {type(msg).__name__} ({type(e).__name__})"


class _InputState:
    __slots__ = ("name", "spec", "buf", "last_rx", "count", "control", "pending", "feedback",
                 "cap")

    def __init__(self, name: str, spec: InputSpec | None, control: bool = False,
                 feedback: bool | None = None):
        self.name = name
        self.feedback = bool(spec and spec.feedback) if feedback is None else feedback
        self.spec = spec
        self.buf: collections.deque[tuple[int, Message]] = collections.deque()
        self.last_rx: float | None = None
        self.count = 0
        self.control = control
        self.pending: Message | None = None  # latest message kept while the node is inactive
        self.cap = max(INPUT_BUFFER_CAP, spec.depth if spec is not None else 0)

    def push(self, entry: tuple[int, Message], slot: "_Slot") -> None:
        """Buffer ``entry`` (producer step, message); a full buffer drops its oldest."""
        buf = self.buf
        if len(buf) >= self.cap:
            buf.popleft()
            slot.drops += 1
        buf.append(entry)


class _Slot:
    """One hosted node with its buffers and statistics."""

    def __init__(self, name: str, node: Node, period: float | None, critical: bool):
        self.name = name
        self.node = node
        self.period = period
        self.next_timer = 0.0
        self.critical = critical
        self.inputs: dict[str, _InputState] = {}
        self.proc_ms: collections.deque[float] = collections.deque(maxlen=256)
        self.drops = 0
        self.errors = 0
        self.nan_outputs = 0
        self.last_error = ""
        self.rejected = 0
        self.last_rejected = ""
        self.hb_seq = 0
        self.faults_seen = (0, 0)  # (errors, nan) at the last heartbeat
        self.fault: Fault | None = None
        self.nan_mode = False
        self.activated_at: float | None = None
        self.fwd_remote: set[str] = set()
        self.fb_remote: set[str] = set()
        self.pct_cache = (0.0, 0.0)
        self.replay = False  # outputs come from a recording (replay), the node does not run


def _percentiles(values: Any, qs: tuple[float, ...]) -> tuple[float, ...]:
    """Percentiles (``qs`` as fractions) of a few hundred values, interpolated linearly between
    closest ranks as numpy's default does, at a tenth of ``np.percentile``'s cost for so few."""
    a = sorted(values)
    out = []
    for q in qs:
        pos = (len(a) - 1) * q
        lo = int(pos)
        hi = min(lo + 1, len(a) - 1)
        out.append(a[lo] + (a[hi] - a[lo]) * (pos - lo))
    return tuple(out)


def _health(node: Node) -> dict[str, Any]:
    """The node's own health fields; an exception in them becomes ``health_error``."""
    try:
        return node.health()
    except Exception as e:  # noqa: BLE001 - health must never crash the host
        return {"health_error": repr(e)}


def _nanify(msg: Message) -> Message:
    """The same message with every float field and float array set to NaN (fault injection)."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(msg):
        if f.name == "stamp":
            continue
        v = getattr(msg, f.name)
        if isinstance(v, float):
            changes[f.name] = float("nan")
        elif isinstance(v, np.ndarray) and v.dtype.kind == "f":
            changes[f.name] = np.full_like(v, np.nan)
    return dataclasses.replace(msg, **changes) if changes else msg


class NodeHost:
    """Hosts the nodes of one group of a validated graph."""

    def __init__(self, graph: Graph, group: str, run: RunInfo):
        self.graph = graph
        self.group = group
        self.run = run
        self.names = list(graph.groups[group])
        self.local = set(self.names)
        self.slots: list[_Slot] = []
        self.codec = tp.Codec(shm_prefix=f"fsa{run.run_id[-8:]}{group[:12]}")
        self.inbox: Any = None  # transport.open_inbox / open_outlets, in configure
        self.out: Any = None
        self.stopped = False
        self.ticks: collections.deque[tuple[int, float]] = collections.deque()
        self.ended: dict[str, int] = {}
        self.dead_groups: set[str] = set()
        self.joined_step: dict[str, int] = {}  # group -> first step of its current incarnation
        self.first_step = 0
        self.step = -1
        self.now = 0.0
        self._pending_ops: list[tuple[str, str]] = []
        self.in_callback: tuple[str, float] | None = None  # (node, monotonic start) while busy
        self._trace: list[tuple[str, float, str]] = []
        self._done: list[tuple[int, dict[str, Any]]] = []  # steps done, not yet told the driver
        # topic -> remote hosts (groups, or the driver) that want it
        self.remote_hosts: dict[str, set[str]] = {}
        # topic -> local (slot, input) pairs
        self.local_subs: dict[str, list[tuple[_Slot, str]]] = {}
        self.end_targets: dict[str, set[str]] = {}  # local node -> remote hosts to send END to
        self.hb_targets: set[str] = set()  # remote hosts collecting heartbeats
        self.hb_local: list[_Slot] = []
        # frames (topic, step, payload)* for the driver, sent as one batch after each node's turn
        self._to_driver: list[bytes] = []
        # per remote host: records (b"D", topic, step, payload) and (b"E", node, step), sent as
        # one batch after each node's turn
        self._to_hosts: dict[str, list[bytes]] = {}
        self._driver_hb = HeartbeatThinner(run.driver_heartbeat_period_s)
        self.recorded: dict[int, list[tuple[str, Message]]] = {}
        self.mcap: RecordEncoder | None = None  # this host's MCAP recording (record_mcap)
        # published since its last records went out: (topic, message, pickle or None, run clock s)
        self._unrecorded: list[tuple[str, Message, bytes | None, float]] = []
        self._records_due = 0.0  # run-clock time of the next batch of records
        self.driver_records: frozenset[str] = frozenset()  # topics the driver records itself
        self.group_nodes = {g: set(ns) for g, ns in graph.groups.items()}
        self.off_machine: set[str] = set()  # hosts on other machines: no shared memory there

    # --- setup ---------------------------------------------------------------------------------

    def configure(self, ip: str = "127.0.0.1") -> dict[str, Any]:
        """Create and configure the nodes, bind the inbox (also on TCP at ``ip`` when the run
        spans machines). Returns info for the driver, with the host's ``address``
        (:class:`PeerAddress`)."""
        g, spec = self.graph, self.graph.spec
        floor = self.run.extra.get("wall_heartbeat_floor_s", 0.3) if self.run.clock == "wall" else 0.0
        nodes_info = {
            n: {"critical": s.critical, "group": s.group or n,
                "heartbeat_timeout_s": max(s.heartbeat_timeout_s, floor)}
            for n, s in spec.nodes.items()
        }
        ctx_base = dict(seed=self.run.seed, mission=self.run.mission,
                        run_dir=Path(self.run.run_dir) if self.run.run_dir else None,
                        clock=self.run.clock, extra={**self.run.extra, "nodes": nodes_info})
        faults = {f.node: f for f in self.run.faults if not f.on_node}
        collectors = [n for n in g.order if HEARTBEAT_INPUT in g.node_class(n).inputs]
        replayed = [n for n in self.names if n in self.run.replayed]
        if replayed and self.run.replay:
            from fsactors.recording.replay_io import recorded_steps

            topics = {f"{n}/{port}" for n in replayed for port in g.node_class(n).outputs}
            self.recorded = recorded_steps(self.run.replay, topics, self.run.step_s)
        for name in self.names:
            ns = spec.nodes[name]
            cls = g.node_class(name)
            node = cls(name, g.params[name])
            if name not in replayed:
                node.configure(NodeContext(**ctx_base))
                for f in self.run.faults:
                    if f.node == name and f.on_node:
                        node.on_fault(f.kind, f.at_s, f.duration_s)
            else:
                node.lifecycle = Lifecycle.INACTIVE
            slot = _Slot(name, node, cls.period_s(g.params[name]), ns.critical)
            slot.replay = name in replayed
            slot.fault = faults.get(name)
            # delivery order: as the node class declares its inputs (Node's doc), then the
            # control inputs (lifecycle, params)
            rank = {n: i for i, n in enumerate(cls.inputs)}
            for inp, ispec in sorted(ns.inputs.items(), key=lambda kv: rank.get(kv[0], len(rank))):
                slot.inputs[inp] = _InputState(inp, ispec)
                if ispec.node in self.local:
                    continue
                (slot.fb_remote if ispec.feedback else slot.fwd_remote).add(ispec.node)
            for inp in CONTROL_INPUTS:
                if inp in slot.inputs:
                    slot.inputs[inp].control = True
                else:
                    slot.inputs[inp] = _InputState(inp, None, control=True)
            if name in collectors:
                slot.inputs[HEARTBEAT_INPUT] = _InputState(HEARTBEAT_INPUT, None, feedback=True)
                self.hb_local.append(slot)
                for other in g.groups:
                    if other != self.group:
                        slot.fb_remote.add(HB_PREFIX + other)
            autostart = ns.autostart if ns.autostart is not None else cls.autostart
            if autostart:
                node.activate()
                slot.activated_at = 0.0
            self.slots.append(slot)
        by_name = {s.name: s for s in self.slots}
        for topic, subs in g.subscribers.items():
            producer = topic.partition("/")[0]
            for (sub_node, inp) in subs:
                if sub_node in self.local:
                    self.local_subs.setdefault(topic, []).append((by_name[sub_node], inp))
                if producer in self.local and sub_node not in self.local:
                    self.remote_hosts.setdefault(topic, set()).add(g.group_of(sub_node))
                    self.end_targets.setdefault(producer, set()).add(g.group_of(sub_node))
        for c in collectors:
            if c not in self.local:
                self.hb_targets.add(g.group_of(c))
        if self.run.record == "all" or self.run.heartbeats_to_driver:
            self.hb_targets.add(DRIVER)
        record = self.run.record
        if self.run.record_mcap:
            self.mcap = RecordEncoder(self.run.record_first_id)
            self.driver_records = recorded_by_driver(g)
        for name in self.names:
            for port in g.node_class(name).outputs:
                topic = f"{name}/{port}"
                if record == "all" or topic in record or topic in self.driver_records:
                    self.remote_hosts.setdefault(topic, set()).add(DRIVER)
        token = self.run.token.encode()
        self.inbox = tp.open_inbox(self.run.transport, self.run.ipc_dir, self.group, token)
        self.out = tp.open_outlets(self.run.transport, self.run.ipc_dir, token,
                                   tcp_everywhere=self.run.tcp == "all")
        tcp = self.inbox.listen_tcp(ip) if self.run.tcp else None
        return {"group": self.group, "nodes": self.names, "pid": os.getpid(),
                "address": PeerAddress(machine_id(), tcp)}

    def set_peers(self, where: dict[str, PeerAddress]) -> None:
        """Where the other hosts (and the driver) listen: before the loop starts, and for a
        restarted host."""
        self.out.set_peers(where)
        here = machine_id()
        self.off_machine |= {h for h, a in where.items() if a.machine != here}
        self.off_machine -= {h for h, a in where.items() if a.machine == here}

    def rejoin(self, step: int) -> None:
        """This incarnation starts at ``step`` (after a restart)."""
        self.first_step = step
        for s in self.slots:
            s.next_timer = step * self.run.step_s

    # --- data plane ----------------------------------------------------------------------------

    def _publish(self, topic: str, msg: Message, step: int) -> None:
        if self.run.trace:
            self._trace.append((topic, msg.stamp, digest(msg)))
        for slot, inp in self.local_subs.get(topic, ()):
            slot.inputs[inp].push((step, msg), slot)
        hosts = self.remote_hosts.get(topic)
        payload = None
        if hosts:
            payload, plain = self.codec.dumps_checked(msg)
            record = [b"D", topic.encode(), tp.pack_step(step), payload]
            inline = None  # the same without shared memory, for hosts on other machines
            for h in hosts:
                rec = record
                if not plain and h in self.off_machine:
                    if inline is None:
                        inline = [*record[:3], pickle.dumps(msg, protocol=5)]
                    rec = inline
                if h == DRIVER:
                    self._to_driver += rec[1:]
                elif h not in self.dead_groups:
                    self._to_hosts.setdefault(h, []).extend(rec)
            if not plain:
                payload = None
        if self.mcap is not None and topic not in self.driver_records:
            self._unrecorded.append((topic, msg, payload, self.now))

    def _records(self, now: float | None = None) -> list[bytes]:
        """What was published since the last batch as MCAP records for the driver, ``[summary
        (pickled), records]``, once ``record_period_s`` of run clock has passed since the last
        batch (or at once with ``now=None``); else ``[]``. Each message is logged at the run
        clock of its publishing (simulated time in lockstep). The encoding's cost falls with
        the size of the batch (caches warm for it once): on the recorded skidpad, the hosts'
        encoding took 47, 33 and 27 ms of CPU per simulated second encoding every step, every
        50 ms and every 100 ms (bench/recording.py); each batch holds the loop up for ~1-4 ms,
        and a killed host loses at most its last period's records."""
        if not self._unrecorded or (now is not None and now < self._records_due - 1e-9):
            return []
        if now is not None:
            self._records_due = now + self.run.record_period_s
        encode = self.mcap.encode
        for topic, msg, raw, t in self._unrecorded:
            encode(topic, msg, round(t * 1e9) if t > 0.0 else 0, raw)
        self._unrecorded = []
        summary, chunks = self.mcap.take()
        return [pickle.dumps(summary, protocol=5), b"".join(chunks)]

    def _send_records(self, now: float | None = None) -> None:
        records = self._records(now)
        if records:
            self.out.send(DRIVER, [b"M", *records])

    def _flush_out(self) -> None:
        """Send what this host published since the last flush, one batch per receiver: to the
        driver ``B`` then (topic, step, payload) triples (a run sends it ~10⁴ messages per
        simulated second when it records every topic); to a host ``R`` then its records in
        order. Called after each node's turn, so a crash of a later node loses none of an
        earlier one's messages, and the host downstream starts before this one has built its
        heartbeats; one send per receiver and turn (not one per message and END marker) halved
        the hosts' time in the sockets."""
        if self._to_driver:
            self.out.send(DRIVER, [b"B", *self._to_driver])
            self._to_driver = []
        if self._to_hosts:
            for h, records in self._to_hosts.items():
                if h not in self.dead_groups:
                    self.out.send(h, [b"R", *records])
            self._to_hosts = {}

    def _send_end(self, node: str, step: int, targets: set[str]) -> None:
        record = [b"E", node.encode(), tp.pack_step(step)]
        for h in targets:
            if h not in self.dead_groups:
                self._to_hosts.setdefault(h, []).extend(record)

    def _on_data(self, topic_b: bytes, step_b: bytes, payload: bytes) -> None:
        topic, step = topic_b.decode(), tp.unpack_step(step_b)
        msg = pickle.loads(payload)  # (Codec.loads: frames come as views of shared memory)
        if topic.startswith(HB_PREFIX):
            for slot in self.hb_local:
                st = slot.inputs[HEARTBEAT_INPUT]
                for hb in msg:
                    st.push((step, hb), slot)
            return
        for slot, inp in self.local_subs.get(topic, ()):
            slot.inputs[inp].push((step, msg), slot)

    def _on_end(self, node_b: bytes, step_b: bytes) -> None:
        node, step = node_b.decode(), tp.unpack_step(step_b)
        if step > self.ended.get(node, -10**9):
            self.ended[node] = step

    def _dispatch(self, parts: list[bytes]) -> None:
        kind = parts[0]
        if kind == b"R":  # a host's batch: D and E records in the order they were made
            i, n = 1, len(parts)
            while i < n:
                if parts[i] == b"D":
                    self._on_data(parts[i + 1], parts[i + 2], parts[i + 3])
                    i += 4
                else:
                    self._on_end(parts[i + 1], parts[i + 2])
                    i += 3
        elif kind == b"T":  # ticks of one or more steps
            self.ticks.extend(tp.unpack_tick(p) for p in parts[1:])
        elif kind == b"C":
            self._control(pickle.loads(parts[1]))

    def _control(self, op: dict[str, Any]) -> None:
        what = op["op"]
        if what == "dead":
            self.dead_groups.add(op["group"])
        elif what == "alive":
            if "address" in op:  # where the new incarnation listens
                self.set_peers({op["group"]: op["address"]})
            self.dead_groups.discard(op["group"])
            self.joined_step[op["group"]] = op["step"]
            for n in self.group_nodes.get(op["group"], ()):
                self.ended.pop(n, None)
            self.ended.pop(HB_PREFIX + op["group"], None)
        elif what == "stop":
            self.stopped = True
        elif what == "lifecycle":
            self._pending_ops.append((op["node"], op["action"]))

    def pump(self, timeout_ms: float | None) -> bool:
        """Receive and dispatch one message, then what that receive read with it (no second
        wait on the kernel per message: what arrives meanwhile is the next call's). False on
        timeout (sooner than ``timeout_ms`` while sent messages wait for a peer: they are
        retried)."""
        parts = tp.recv_sending(self.inbox, self.out, timeout_ms)
        if parts is None:
            return False
        while parts is not None:
            self._dispatch(parts)
            parts = self.inbox.buffered()
        return True

    # --- lockstep ------------------------------------------------------------------------------

    def _group_of_dep(self, dep: str) -> str:
        return dep[len(HB_PREFIX):] if dep.startswith(HB_PREFIX) else self.graph.group_of(dep)

    def _satisfied(self, dep: str, step: int) -> bool:
        g = self._group_of_dep(dep)
        if g in self.dead_groups:
            return True
        if step < self.joined_step.get(g, 0) or step < self.first_step:
            return True  # the producer (or this host) was not running then
        return self.ended.get(dep, -10**9) >= step

    def _ready(self, slot: _Slot, step: int) -> bool:
        return all(self._satisfied(u, step) for u in slot.fwd_remote) and all(
            self._satisfied(u, step - 1) for u in slot.fb_remote
        )

    def run_lockstep(self) -> None:
        """The host's loop in lockstep mode; returns when the driver says stop."""
        while not self.stopped:
            if not self.ticks:
                self.pump(200)
                continue
            step, t = self.ticks.popleft()
            if step >= self.first_step:
                self.do_step(step, t)
        if self.mcap is not None:  # what is left (the driver drains its inbox after the stop)
            self._send_records()

    def do_step(self, step: int, t: float) -> None:
        self.step, self.now = step, t
        self._apply_ops(t)
        for slot in self.slots:
            while not self._ready(slot, step) and not self.stopped:
                self.pump(100)
            if self.stopped:
                return
            self._run_slot(slot, step, t)
            targets = self.end_targets.get(slot.name)
            if targets:
                self._send_end(slot.name, step, targets)
            self._flush_out()
        self._publish_heartbeats(step, t)
        self._flush_out()
        if self.mcap is not None:
            self._send_records(t)
        self._done.append((step, {"trace": self._trace} if self.run.trace else {}))
        self._trace = []
        if not self.ticks or (step + 1) % self.run.done_every == 0:
            self._send_done()

    def _send_done(self) -> None:
        """Tell the driver which steps are done: every ``done_every`` steps, or at once when no
        tick is left (the host waits for the driver then)."""
        if self._done:
            self.out.send(DRIVER, [b"K", self.group.encode(), pickle.dumps(self._done)])
            self._done = []

    # --- node execution ------------------------------------------------------------------------

    def _apply_ops(self, t: float) -> None:
        if not self._pending_ops:
            return
        ops, self._pending_ops = self._pending_ops, []
        by_name = {s.name: s for s in self.slots}
        for node, action in ops:
            slot = by_name.get(node)
            if slot is not None:
                self._set_active(slot, action == "activate", t)

    def _set_active(self, slot: _Slot, active: bool, t: float) -> None:
        was = slot.node.active
        if active:
            slot.node.activate()
            if not was:
                slot.activated_at = t
                slot.next_timer = t
                for st in slot.inputs.values():
                    if st.pending is not None:  # hand over the latest message kept while inactive
                        self._call(slot, slot.node.on_input, st.name, st.pending, t)
                        st.pending = None
        else:
            slot.node.deactivate()

    def _call(self, slot: _Slot, fn, *args) -> None:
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

    def _inject(self, slot: _Slot, t: float) -> None:
        f = slot.fault
        if f is None or t + 1e-9 < f.at_s:
            return
        slot.fault = None
        if f.kind == "crash":
            if self.mcap is not None:  # a flight recorder's last write: up to this step
                self._send_records()
            os._exit(17)
        elif f.kind == "hang":
            self.in_callback = (slot.name, time.monotonic())
            while True:
                time.sleep(3600)
        elif f.kind == "nan":
            slot.nan_mode = True

    def _take(self, st: _InputState, limit: int | None, slot: _Slot) -> list[Message]:
        buf = st.buf
        if not buf:
            return []
        if limit is None:
            taken = [m for _, m in buf]
            buf.clear()
        elif st.name == HEARTBEAT_INPUT:
            # many producers: their steps interleave in arrival order, so filter (not a prefix),
            # and sort by (step, node) so the order does not depend on who answered first
            due = sorted(((s, m) for s, m in buf if s <= limit), key=lambda e: (e[0], e[1].node))
            rest = [(s, m) for s, m in buf if s > limit]
            buf.clear()
            buf.extend(rest)
            taken = [m for _, m in due]
        else:  # one producer per input: its steps arrive in order
            taken = []
            while buf and buf[0][0] <= limit:
                taken.append(buf.popleft()[1])
        if not taken or st.control or st.spec is None:
            return taken
        if st.spec.policy == "latest" and len(taken) > 1:
            slot.drops += len(taken) - 1
            taken = taken[-1:]
        elif st.spec.policy == "queue" and len(taken) > st.spec.depth:
            slot.drops += len(taken) - st.spec.depth
            taken = taken[-st.spec.depth:]
        return taken

    def _run_slot(self, slot: _Slot, step: int | None, t: float) -> None:
        if slot.replay:  # the recording speaks for this node: its outputs of this step
            prefix = slot.name + "/"
            for topic, msg in self.recorded.get(step, ()):
                if topic.startswith(prefix):
                    self._publish(topic, msg, step)
            return
        if slot.fault is not None:
            self._inject(slot, t)
        node = slot.node
        for st in slot.inputs.values():
            limit = None if step is None else (step - 1 if st.feedback else step)
            for msg in self._take(st, limit, slot):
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
                elif st.spec is not None:
                    st.pending = msg
        if node.active and slot.period and t + 1e-9 >= slot.next_timer:
            self._call(slot, node.on_timer, t)
            slot.next_timer += slot.period
            if slot.next_timer <= t + 1e-9:
                slot.next_timer = t + slot.period
        for port, msg in node.drain():
            if slot.nan_mode:
                msg = _nanify(msg)
            if has_nan(msg):
                slot.nan_outputs += 1
                slot.last_error = f"NaN in output {port!r}"
                continue  # never forward a NaN: the supervisor sees it in the heartbeat
            self._publish(f"{slot.name}/{port}", msg, -1 if step is None else step)

    # --- heartbeats ----------------------------------------------------------------------------

    def heartbeat(self, slot: _Slot, t: float) -> Heartbeat:
        slot.hb_seq += 1
        if slot.proc_ms and (slot.hb_seq % 10 == 1):
            slot.pct_cache = _percentiles(slot.proc_ms, (0.50, 0.99))
        ages, stale = [], []
        for st in slot.inputs.values():
            if st.spec is None or st.control:
                continue
            ref = st.last_rx if st.last_rx is not None else slot.activated_at
            age = (t - ref) if ref is not None else float("inf")
            ages.append((st.name, round(age, 6)))
            if st.spec.deadline_s and slot.node.active and ref is not None and age > st.spec.deadline_s:
                stale.append(st.name)
        new_faults = (slot.errors, slot.nan_outputs) != slot.faults_seen
        slot.faults_seen = (slot.errors, slot.nan_outputs)
        extra = tuple(sorted(_health(slot.node).items()))
        return Heartbeat(
            stamp=t, node=slot.name, seq=slot.hb_seq, lifecycle=slot.node.lifecycle,
            ok=not new_faults and not stale and slot.node.lifecycle is not Lifecycle.FAILED,
            proc_p50_ms=slot.pct_cache[0], proc_p99_ms=slot.pct_cache[1], drops=slot.drops,
            errors=slot.errors, nan_outputs=slot.nan_outputs, last_error=slot.last_error,
            rejected=slot.rejected, last_rejected=slot.last_rejected,
            input_age_s=tuple(ages), stale_inputs=tuple(stale), extra=extra,
        )

    def _wants_heartbeats(self) -> bool:
        """Whether anyone takes this host's heartbeats: a collector here or on a live host,
        the driver (it shows them), or the recording."""
        return bool(self.hb_local) or not self.hb_targets <= self.dead_groups \
            or self.mcap is not None

    def _publish_heartbeats(self, step: int, t: float) -> None:
        if not self._wants_heartbeats():
            return
        hbs = tuple(self.heartbeat(s, t) for s in self.slots)
        for slot in self.hb_local:
            st = slot.inputs[HEARTBEAT_INPUT]
            for hb in hbs:
                st.push((step, hb), slot)
        targets = self.hb_targets - self.dead_groups
        topic, at = (HB_PREFIX + self.group).encode(), tp.pack_step(step)
        if DRIVER in targets or self.mcap is not None:  # thinned for the driver and the
            kept = tuple(hb for hb in hbs if self._driver_hb.keep(hb, t))  # recording; no END
            if kept and DRIVER in targets:
                self._to_driver += [topic, at, self.codec.dumps(kept)]
            if kept and self.mcap is not None:
                self._unrecorded += ((f"{hb.node}/heartbeat", hb, None, t) for hb in kept)
        collectors = targets - {DRIVER}
        if collectors:
            records = [b"D", topic, at, self.codec.dumps(hbs), b"E", topic, at]
            for h in collectors:
                self._to_hosts.setdefault(h, []).extend(records)

    # --- wall clock ----------------------------------------------------------------------------

    def wall_now(self) -> float:
        return time.time() - self.run.wall_t0

    def run_wall(self) -> None:
        """The host's loop in wall-clock mode: deliver on arrival, timers on the wall clock."""
        next_hb = self.wall_now()
        for s in self.slots:
            s.next_timer = next_hb
        timed = [s for s in self.slots if s.period]
        while not self.stopped:
            now = self.wall_now()
            # no heartbeat wake-ups for nobody (a graph without a supervisor, not recorded)
            due = [s.next_timer for s in timed if s.node.active]
            if self._wants_heartbeats():
                due.append(next_hb)
            wait_ms = max(0.0, (min(due) - now) * 1e3) if due else 200.0
            self.pump(wait_ms)
            now = self.wall_now()
            self.now = now
            self._apply_ops(now)
            for slot in self.slots:
                self._run_slot(slot, None, now)
                self._flush_out()
            if now >= next_hb:
                self._publish_heartbeats(-1, now)
                self._flush_out()
                next_hb += self.run.heartbeat_period_s
                if next_hb <= now:
                    next_hb = now + self.run.heartbeat_period_s
            if self.mcap is not None:
                self._send_records(now)
        if self.mcap is not None:  # stopped: what is left
            self._send_records()

    # --- teardown ------------------------------------------------------------------------------

    def shutdown(self) -> None:
        for s in self.slots:
            try:
                s.node.shutdown()
            except Exception:  # noqa: BLE001 - keep shutting the others down
                traceback.print_exc()
        if self.out:
            self.out.close()
        if self.inbox:
            self.inbox.close()
        self.codec.close()

    def inbox_stats(self) -> dict[str, int]:
        """This host's data-plane inbox: frames dropped as foreign, connections refused."""
        return {"bad_frames": self.inbox.bad_frames, "refused": self.inbox.refused}

    def stats(self) -> dict[str, Any]:
        """Per-node counters for the driver and the dashboard."""
        return {
            s.name: {
                "lifecycle": s.node.lifecycle.value, "errors": s.errors, "drops": s.drops,
                "nan_outputs": s.nan_outputs, "last_error": s.last_error,
                "rejected": s.rejected, "last_rejected": s.last_rejected,
                "inputs": {n: st.count for n, st in s.inputs.items() if not st.control},
                "health": _health(s.node),
            }
            for s in self.slots
        }
