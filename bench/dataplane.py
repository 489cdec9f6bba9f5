"""Data-plane benchmark: plain Ray actor calls against the fsactors data plane (zmq ipc with
shared-memory frames) between Ray actors, co-located nodes, the bare timer wake-up lateness and
the lockstep real-time factor, all in one run on one local Ray (interleaved rounds).

    .venv/bin/python bench/dataplane.py [--json PATH] [--rounds 2] [--seconds 3] [--sim-seconds 10]

Run it as a script (Ray puts the script's folder on the actors' ``sys.path``: the actors import
this file as module ``dataplane`` to get the benchmark's sink node).

What is measured (latencies are one-way unless they say "call"):

- ``ray_hop``: ``ray.get(a.ping.remote(msg))`` back-to-back: a Ray *call* (request and reply).
- ``dataplane_hop``: the transport classes (Codec, Outlets, Inbox) between the driver and one Ray
  actor that receives on a background thread and echoes; one-way = send stamp to decoded message
  in the actor (``dataplane_rtt``: the echo's round trip).
- ``ray_chain6``: the driver at 100 Hz calls actor 0, actor i calls actor i+1 (fire and forget);
  latency = arrival in actor 5 minus the driver's stamp (6 hops). CPU: the 6 actors + the driver.
- ``chain6``: the real runtime in wall mode: graph ``source -> relay x5 -> sink``, each node in
  its own group (Ray actor), source at 100 Hz; latency = the sink's ``time.time()`` on arrival
  minus the source's wall stamp (6 hops). CPU: the 7 host actors (the driver, which only
  supervises, is given on its own).
- ``colocated_chain6``: the same 7 nodes in one group (plain calls inside one host).
- ``frame_chain6``: a 1280x720x3 uint8 StereoFrame at 30 Hz through the 6-hop chain (shared
  memory: one copy at the source); ``ray_frame_chain6``: the same array passed as an argument
  through the 6-actor Ray chain.
- ``wakeup``: lateness of a bare 100 Hz ``time.sleep`` loop in its own process.
- ``idle``: CPU while nothing is sent (Ray chain actors; data-plane hosts, which keep their
  heartbeat loop running).
- ``lockstep_rtf``: simulated seconds per wall second of ``fsactors/configs/missions/skidpad.yaml`` on
  Ray (a ``Driver``, start excluded) and in one process (``InProcess``); with the CPU that
  stepping loop takes per simulated second (``lockstep_cpu_s_per_sim_s``: the hosts and the
  driver; in one process, that process), and what it allows on this machine's cores however
  the hosts overlap (``lockstep_rtf_cpu_bound`` = cores / that CPU).

CPU is % of one core (user + system, psutil, per process). The machine is shared and noisy: the
figures are what one run measured.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from fsactors.actors import Input, Node
from fsactors.messages import Message

# --- the part the actors import (module ``dataplane``) -----------------------------------------

# by class path: every host imports this file as ``dataplane`` when it validates the graph
SINK_KIND = "dataplane:WallSinkNode"


class WallSinkNode(Node):
    """Records, per message, (the source's stamp on the run clock, the arrival's ``time.time()``,
    the source's counter or -1, a frame's pixel [0, 0, 0] or -1: the source writes its counter
    mod 256 there, so a frame whose shared-memory slot was reused before it arrived shows) and
    writes them to ``run_dir`` at shutdown (so nothing extra crosses the data plane). The run
    clock is ``time.time() - wall_t0``, with the ``wall_t0`` the driver fixes at start (after
    the hosts' configure): :meth:`DpChain.stop` converts with it."""

    kind = SINK_KIND
    inputs = {"in": Input(Message)}
    outputs: dict[str, type] = {}

    def on_configure(self) -> None:
        self.samples: list[tuple[float, float, float, float]] = []

    def on_input(self, port: str, msg: Message, now: float) -> None:
        t = time.time()
        stamp = msg.trace[0][1] if msg.trace else msg.stamp
        left = getattr(msg, "left", None)
        fv = float(left[0, 0, 0]) if left is not None and left.size else -1.0
        self.samples.append((stamp, t, float(getattr(msg, "steer", -1.0)), fv))

    def on_shutdown(self) -> None:
        if self.ctx.run_dir is not None:
            path = Path(self.ctx.run_dir) / f"{self.name}-{os.getpid()}.json"
            path.write_text(json.dumps(self.samples))


# --- helpers ------------------------------------------------------------------------------------

LINKS = ("sockets", "zmq", "tcp")  # tcp: the sockets transport's TCP (the car's two computers)
TOKEN = b"bench-token-0123"


def recv_retrying(inbox: Any, out: Any, timeout_s: float) -> Any:
    """``inbox.recv`` for up to ``timeout_s``, sending meanwhile what waits in ``out`` (as a
    host's pump does: a TCP connection may still be opening)."""
    from fsactors.dataplane import recv_sending

    deadline = time.monotonic() + timeout_s
    while True:
        parts = recv_sending(inbox, out, (deadline - time.monotonic()) * 1e3)
        if parts is not None or time.monotonic() >= deadline:
            return parts


def open_link(link: str, ipc_dir: Any, host: str) -> tuple[Any, Any]:
    """(inbox, outlets) of ``host`` on one of :data:`LINKS`."""
    from fsactors import dataplane as dp

    kind = "sockets" if link == "tcp" else link
    return (dp.open_inbox(kind, ipc_dir, host, TOKEN),
            dp.open_outlets(kind, ipc_dir, TOKEN, tcp_everywhere=link == "tcp"))


FRAME_SHAPE = (720, 1280, 3)
TIMER_CODE = textwrap.dedent("""
    import json, sys, time
    n, period = int(sys.argv[1]), float(sys.argv[2])
    late = []
    nxt = time.monotonic() + period
    for _ in range(n):
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        late.append(time.monotonic() - nxt)
        nxt += period
    print(json.dumps(late))
""")


def pct(values: list[float] | np.ndarray, scale: float = 1.0) -> dict[str, float]:
    a = np.asarray(values, float) * scale
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "n": int(a.size)}


class Cpu:
    """CPU (% of one core) of named process groups, and of the whole process tree (this
    process, Ray's processes and every worker), over a ``with`` block."""

    def __init__(self, groups: dict[str, list[int]]):
        import psutil

        self.psutil = psutil
        me = psutil.Process()
        self.tree = {p.pid: p for p in [me, *me.children(recursive=True)]}
        self.groups = groups
        self.pct: dict[str, float] = {}

    def _read(self) -> dict[int, float]:
        out = {}
        for pid, p in self.tree.items():
            try:
                t = p.cpu_times()
                out[pid] = t.user + t.system
            except self.psutil.Error:
                out[pid] = float("nan")
        return out

    def __enter__(self) -> "Cpu":
        self.c0, self.t0 = self._read(), time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        c1, dt = self._read(), time.perf_counter() - self.t0
        d = {pid: c1[pid] - self.c0[pid] for pid in c1}
        for name, pids in self.groups.items():
            self.pct[name] = 100.0 * sum(d.get(pid, 0.0) for pid in pids) / dt
        self.pct["total"] = 100.0 * float(np.nansum(list(d.values()))) / dt


def wait_until(t: float) -> None:
    d = t - time.monotonic()
    if d > 0:
        time.sleep(d)


# --- main ---------------------------------------------------------------------------------------


def main() -> None:  # noqa: C901, PLR0915 - one script, one run
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (default 2)")
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds per 100 Hz segment")
    ap.add_argument("--frame-seconds", type=float, default=3.0, help="seconds per 30 Hz segment")
    ap.add_argument("--ray-frame-seconds", type=float, default=1.5,
                    help="seconds per 30 Hz Ray frame segment (it may not keep up: kept short)")
    ap.add_argument("--settle", type=float, default=3.0, help="seconds of quiet after start-up")
    ap.add_argument("--sim-seconds", type=float, default=10.0, help="lockstep simulated seconds")
    ap.add_argument("--transport", choices=("sockets", "zmq"),
                    help="the runtime's sockets (default: the platform's, as a run picks them)")
    args = ap.parse_args()
    if args.transport:
        os.environ["FSACTORS_TRANSPORT"] = args.transport
    try:
        import dataplane  # noqa: F401 - the actors need this file importable under that name
    except ImportError:
        raise SystemExit("run it as a script: .venv/bin/python bench/dataplane.py") from None

    tmp = Path(tempfile.mkdtemp(prefix="fsa-dp-"))
    os.environ["RAY_TMPDIR"] = str(tmp / "ray")  # private: deleted at the end
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(tmp / "ray" / "auth_token")
    os.environ["FSACTORS_IPC_DIR"] = str(tmp)
    started = time.perf_counter()
    res: dict[str, Any] = {}
    try:
        _run(args, tmp, res)
    finally:
        _teardown(tmp)
    res["bench_wall_s"] = round(time.perf_counter() - started, 1)
    _print(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))


def _run(args: argparse.Namespace, tmp: Path, res: dict[str, Any]) -> None:  # noqa: C901, PLR0915
    import ray

    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.graph.validate import validate_graph
    from fsactors.graph.yaml_io import load_merged
    from fsactors.messages import ControlCommand
    from fsactors import dataplane as dp
    from fsactors.runtime.driver import Driver
    from fsactors.runtime.runs import cleanup_run, make_run
    from fsactors.runtime.inprocess import InProcess
    from fsactors.runtime.ray_host import init_ray
    from fsactors.dataplane import PeerAddress

    def log(text: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)

    @ray.remote(num_cpus=0)
    class Hop:
        """A plain Ray actor: ``ping`` returns its argument; ``hop`` forwards to the next."""

        def __init__(self, nxt: Any = None):
            self.nxt = nxt
            self.lat: list[float] = []

        def ping(self, x: Any) -> Any:
            return x

        def hop(self, t0: float, payload: Any) -> None:
            if self.nxt is not None:
                self.nxt.hop.remote(t0, payload)
            else:
                self.lat.append(time.time() - t0)

        def take(self) -> list[float]:
            out, self.lat = self.lat, []
            return out

        def pid(self) -> int:
            return os.getpid()

    @ray.remote(num_cpus=0, max_concurrency=2)
    class Echo:
        """The transport classes on a background thread: decode, stamp, encode, send back."""

        def __init__(self, ipc_dir: str, kind: str):
            self.ipc_dir, self.kind = ipc_dir, kind
            self.oneway: list[float] = []
            self.stop_flag = False

        def start(self, bench_tcp: tuple[str, int] | None) -> tuple[int, Any]:
            """(pid, this echo's TCP address or None); ``bench_tcp``: the bench's (link tcp)."""
            self.inbox, self.out = open_link(self.kind, self.ipc_dir, f"echo-{self.kind}")
            addr = None
            if self.kind == "tcp":
                addr = self.inbox.listen_tcp("127.0.0.1")
                self.out.set_peers({"bench-tcp": PeerAddress("bench", bench_tcp)})
            self.codec = dp.Codec()
            self.thread = threading.Thread(target=self._loop, daemon=True)
            self.thread.start()
            return os.getpid(), addr

        def _loop(self) -> None:
            while not self.stop_flag:
                parts = recv_retrying(self.inbox, self.out, 0.2)
                if parts is None:
                    continue
                msg = self.codec.loads(parts[3])
                self.oneway.append(time.monotonic() - msg.stamp)
                self.out.send(f"bench-{self.kind}", [b"D", parts[1], parts[2], self.codec.dumps(msg)])

        def take(self) -> list[float]:
            out, self.oneway = self.oneway, []
            return out

        def stop(self) -> None:
            self.stop_flag = True
            self.thread.join(2)
            self.out.close()
            self.inbox.close()
            self.codec.close()

    def chain_graph(name: str, colocated: bool, frame: bool) -> tuple[Any, dict[str, Any]]:
        rate = 30 if frame else 100
        fparams = f", frame_shape: [{', '.join(map(str, FRAME_SHAPE))}]" if frame else ""
        grp = (lambda i: "co") if colocated else (lambda i: f"g{i}")
        q = "policy: queue, depth: 64"
        lines = ["clock: {mode: wall, step_s: 0.01}", "nodes:",
                 f"  src: {{kind: source, group: {grp(0)}, autostart: false, "
                 f"params: {{rate_hz: {rate}{fparams}}}}}"]
        prev = "src"
        for i in range(1, 6):
            lines.append(f"  r{i}: {{kind: relay, group: {grp(i)}, inputs: {{in: {{from: {prev}/out, {q}}}}}}}")
            prev = f"r{i}"
        lines.append(f"  sink: {{kind: '{SINK_KIND}', group: {grp(6)}, inputs: {{in: {{from: {prev}/out, {q}}}}}}}")
        path = tmp / f"{name}.yaml"
        path.write_text("\n".join(lines) + "\n")
        data, origin = load_merged(path)
        return validate_graph(data, path.resolve(), origin), data

    class DpChain:
        """One wall-clock graph on the real runtime (Driver + HostActors)."""

        def __init__(self, name: str, colocated: bool = False, frame: bool = False,
                     **run_kw: Any):
            self.name = name
            self.graph, self.data = chain_graph(name, colocated, frame)
            self.out_dir = tmp / f"out-{name}"
            self.out_dir.mkdir()
            self.run = make_run(self.graph, run_dir=str(self.out_dir), **run_kw)
            self.driver = Driver(self.graph, self.data, self.run)
            self.windows: list[tuple[float, float]] = []
            self.rate = 30 if frame else 100

        def start(self) -> None:
            self.driver.start()
            self.pids = [h.info["pid"] for h in self.driver.hosts.values()]

        def segment(self, seconds: float, groups: dict[str, list[int]], keep: bool = True) -> Cpu:
            d = self.driver
            d.lifecycle("src", "activate")
            t_start = time.time()
            with Cpu(groups) as cpu:
                d.run_wall(lambda _d: time.time() >= t_start + seconds, 1e12)
            d.lifecycle("src", "deactivate")
            t_end = time.time()
            d.run_wall(lambda _d: time.time() >= t_end + 0.3, 1e12)  # let the chain drain
            if keep:
                self.windows.append((t_start, t_end))
            return cpu

        def stop(self) -> tuple[list[list[float]], int, int]:
            """Shut down. Latency samples (s) per kept window (by the source's stamp), frames
            whose slot had been reused on arrival, and messages sent (from the source's counter;
            frames: from the rate, approximately)."""
            self.driver.shutdown()
            cleanup_run(self.run)
            samples: list[tuple[float, ...]] = []
            t0 = self.run.wall_t0  # set by Driver.start: the run clock's zero
            for f in self.out_dir.glob("sink-*.json"):  # → (source wall time, latency, ...)
                samples += [(t0 + st, t - (t0 + st), c, fv)
                            for st, t, c, fv in json.loads(f.read_text())]
            samples.sort()
            per = [[x for x in samples if a - 0.05 <= x[0] <= b] for a, b in self.windows]
            reused = sum(1 for w in per for p, q in zip(w, w[1:])
                         if p[3] >= 0 and (q[3] - p[3]) % 256 != 1)
            sent = 0
            for (a, b), w in zip(self.windows, per):
                seq = [x[2] for x in w if x[2] >= 0]
                sent += int(max(seq) - min(seq) + 1) if seq else round((b - a) * self.rate)
            return [[x[1] for x in w] for w in per], reused, sent

    def timer_lateness(seconds: float) -> list[float]:
        n = int(seconds * 100)
        out = subprocess.run([sys.executable, "-c", TIMER_CODE, str(n), "0.01"],
                             capture_output=True, text=True, timeout=seconds + 30, check=True)
        return json.loads(out.stdout)

    def ray_chain(hops: list[Any], seconds: float, rate: float, payload: Any,
                  groups: dict[str, list[int]], drain_s: float = 5.0) -> tuple[list[float], Cpu, int]:
        period = 1.0 / rate
        n = 0
        with Cpu(groups) as cpu:
            nxt = time.monotonic()
            end = nxt + seconds
            while nxt < end:
                wait_until(nxt)
                hops[0].hop.remote(time.time(), payload)
                n += 1
                nxt += period
                if nxt <= time.monotonic():  # late: skip missed ticks, as the runtime's timers do
                    nxt = time.monotonic() + period
        lat: list[float] = []
        deadline = time.monotonic() + drain_s
        while True:  # wait for the backlog, so it does not spill into the next segment
            lat += ray.get(hops[-1].take.remote())
            if len(lat) >= n or time.monotonic() > deadline:
                return lat, cpu, n
            time.sleep(0.05)

    # --- start ----------------------------------------------------------------------------------
    t = time.perf_counter()
    init_ray()
    res["ray_init_s"] = round(time.perf_counter() - t, 2)
    log(f"ray up in {res['ray_init_s']} s (RAY_TMPDIR={os.environ['RAY_TMPDIR']})")
    driver_pid = os.getpid()

    t = time.perf_counter()
    hops: list[Any] = []
    nxt = None
    for _ in range(6):
        nxt = Hop.remote(nxt)
        hops.insert(0, nxt)
    b_links = {k: open_link(k, tmp, f"bench-{k}") for k in LINKS}
    b_tcp = b_links["tcp"][0].listen_tcp("127.0.0.1")
    echoes = {k: Echo.remote(str(tmp), k) for k in LINKS}
    hop_pids = ray.get([h.pid.remote() for h in hops])
    started = ray.get([e.start.remote(b_tcp) for e in echoes.values()])
    echo_pids = [pid for pid, _ in started]
    b_links["tcp"][1].set_peers({"echo-tcp": PeerAddress("echo", started[-1][1])})
    chain = DpChain("chain")
    # the same chain on the other transport, in the same rounds: the ratio is what counts here
    alt = DpChain("chainalt", transport="zmq" if chain.run.transport != "zmq" else "sockets")
    colo = DpChain("colo", colocated=True)
    chain.start()
    alt.start()
    colo.start()
    res["actors_start_s"] = round(time.perf_counter() - t, 2)
    log(f"6 Ray actors, echo, chain ({len(chain.pids)} hosts), co-located ({len(colo.pids)}) "
        f"up in {res['actors_start_s']} s")

    b_inbox = {k: v[0] for k, v in b_links.items()}
    b_out = {k: v[1] for k, v in b_links.items()}
    b_codec = dp.Codec()

    def dp_pingpong(kind: str, n: int) -> list[float]:
        rtt = []
        for i in range(n):
            msg = ControlCommand(stamp=time.monotonic(), trace=(("src", 0.0),), steer=float(i))
            t1 = time.perf_counter()
            b_out[kind].send(f"echo-{kind}", [b"D", b"bench/ping", dp.pack_step(i),
                                              b_codec.dumps(msg)])
            parts = recv_retrying(b_inbox[kind], b_out[kind], 5.0)
            if parts is None:
                raise RuntimeError("echo actor did not answer within 5 s")
            b_codec.loads(parts[3])
            rtt.append(time.perf_counter() - t1)
        return rtt

    def ray_calls(n: int) -> list[float]:
        out = []
        msg = ControlCommand(stamp=0.0, trace=(("src", 0.0),), steer=1.0)
        for _ in range(n):
            t1 = time.perf_counter()
            ray.get(hops[-1].ping.remote(msg))
            out.append(time.perf_counter() - t1)
        return out

    small = ControlCommand(stamp=0.0, trace=(("src", 0.0),), steer=1.0)
    all_groups = {"ray_chain": hop_pids + [driver_pid], "ray_actors": hop_pids,
                  "chain": chain.pids, "alt": alt.pids, "colo": colo.pids, "echo": echo_pids, "driver": [driver_pid]}

    # settle (a fresh Ray is still busy for a moment), then warm up: first calls, connects
    time.sleep(args.settle)
    ray_calls(50)
    for k, e in echoes.items():
        dp_pingpong(k, 200)
        e.take.remote()
    ray_chain(hops, 0.5, 100, small, {})
    chain.segment(0.5, {}, keep=False)
    alt.segment(0.5, {}, keep=False)
    colo.segment(0.5, {}, keep=False)

    acc: dict[str, list] = {k: [] for k in ("ray_hop", "wakeup", *(f"dp_{x}_{k}" for x in (
        "rtt", "oneway") for k in LINKS))}
    ray_chain_rounds: list[list[float]] = []
    cpu_acc: dict[str, list[dict[str, float]]] = {k: [] for k in ("ray_chain", "chain", "alt", "colo", "idle")}
    ray_chain_sent = 0
    # --- phase 1: small messages, interleaved rounds -------------------------------------------
    for r in range(args.rounds):
        log(f"round {r + 1}/{args.rounds}: back-to-back hops")
        for i in range(4):
            acc["ray_hop"] += ray_calls(100)
            for k in LINKS[i % 3:] + LINKS[:i % 3]:  # each link first in turn
                acc[f"dp_rtt_{k}"] += dp_pingpong(k, 250)
        for k, e in echoes.items():
            acc[f"dp_oneway_{k}"] += ray.get(e.take.remote())
        log(f"round {r + 1}: Ray chain, data-plane chain, co-located chain at 100 Hz, timer, idle")
        lat, cpu, n = ray_chain(hops, args.seconds, 100, small, all_groups)
        ray_chain_rounds.append(lat)
        ray_chain_sent += n
        cpu_acc["ray_chain"].append(cpu.pct)
        cpu_acc["chain"].append(chain.segment(args.seconds, all_groups).pct)
        cpu_acc["alt"].append(alt.segment(args.seconds, all_groups).pct)
        cpu_acc["colo"].append(colo.segment(args.seconds, all_groups).pct)
        acc["wakeup"] += timer_lateness(args.seconds)
        with Cpu(all_groups) as cpu:
            time.sleep(min(args.seconds, 2.0))
        cpu_acc["idle"].append(cpu.pct)

    chain_lat, _, chain_sent = chain.stop()
    alt_lat, _, alt_sent = alt.stop()
    colo_lat, _, colo_sent = colo.stop()
    ray.get([e.stop.remote() for e in echoes.values()])

    # --- phase 2: frames ------------------------------------------------------------------------
    log("frames: starting the 30 Hz frame chain")
    fchain = DpChain("frame", frame=True)
    fchain.start()
    fgroups = {"ray_chain": hop_pids + [driver_pid], "chain": fchain.pids, "driver": [driver_pid]}
    fchain.segment(0.5, {}, keep=False)
    frame = np.zeros(FRAME_SHAPE, np.uint8)
    ray_chain(hops, 0.3, 30, frame, {})
    ray_frame_rounds: list[list[float]] = []
    cpu_acc["frame"], cpu_acc["ray_frame"] = [], []
    ray_frame_sent = 0
    for r in range(args.rounds):
        log(f"frames round {r + 1}/{args.rounds}")
        cpu_acc["frame"].append(fchain.segment(args.frame_seconds, fgroups).pct)
        lat, cpu, n = ray_chain(hops, args.ray_frame_seconds, 30, frame, fgroups, drain_s=8.0)
        ray_frame_rounds.append(lat)
        ray_frame_sent += n
        cpu_acc["ray_frame"].append(cpu.pct)
    frame_lat, frame_reused, frame_sent = fchain.stop()
    for h in hops:
        ray.kill(h)
    for k in LINKS:
        b_inbox[k].close()
        b_out[k].close()
    b_codec.close()

    # --- phase 3: lockstep ----------------------------------------------------------------------
    log(f"lockstep: skidpad in one process, {args.sim_seconds:g} s simulated")
    g, data = build_graph(RunOptions(mission="skidpad"))
    ip = InProcess(data, g.path)
    t, c = time.perf_counter(), time.process_time()
    try:
        ip.run_for(args.sim_seconds)
        ip_wall, ip_cpu = time.perf_counter() - t, time.process_time() - c
        ip_sim = ip.step * ip.run.step_s
    finally:
        ip.close()
    log(f"lockstep: skidpad on Ray ({len(g.groups)} host actors)")
    t = time.perf_counter()
    run = make_run(g)
    driver = Driver(g, data, run)
    try:
        driver.start()
        lpids = [h.info["pid"] for h in driver.hosts.values()]
        with Cpu({"hosts": lpids, "driver": [driver_pid]}) as lcpu:
            driver.run_lockstep(lambda _d: False, args.sim_seconds)
    finally:
        driver.shutdown()
        cleanup_run(run)
    ray_total = time.perf_counter() - t
    ray_sim = driver.stats.steps * g.spec.clock.step_s
    # CPU (core-seconds) per simulated second of the stepping loop: on N cores the loop cannot
    # run faster than N / this, however its hosts overlap
    lock_cpu = {k: lcpu.pct[k] / 100.0 * driver.stats.wall_s / max(ray_sim, 1e-9)
                for k in ("hosts", "driver")}

    # --- figures --------------------------------------------------------------------------------
    def mean_cpu(key: str, group: str) -> float:
        return round(float(np.mean([c[group] for c in cpu_acc[key]])), 1)

    flat = lambda xs: [x for w in xs for x in w]  # noqa: E731
    rh = pct(acc["ray_hop"], 1e6)
    chosen = chain.run.transport
    dpo = pct(acc[f"dp_oneway_{chosen}"], 1e6)
    dpr = pct(acc[f"dp_rtt_{chosen}"], 1e6)
    res["transport"] = chosen
    rc = pct(flat(ray_chain_rounds), 1e3)
    c6 = pct(flat(chain_lat), 1e3)
    co = pct(flat(colo_lat), 1e3)
    fr = pct(flat(frame_lat), 1e3)
    rfr = pct(flat(ray_frame_rounds), 1e3)
    wk = pct(acc["wakeup"], 1e3)
    wake = np.asarray(acc["wakeup"])
    rows = {
        "ray_hop": (rh, "us", None), "dataplane_hop": (dpo, "us", None),
        "dataplane_rtt": (dpr, "us", None),
        **{f"dataplane_hop_{k}": (pct(acc[f"dp_oneway_{k}"], 1e6), "us", None)
           for k in LINKS if k != chosen},
        "ray_chain6": (rc, "ms", mean_cpu("ray_chain", "ray_chain")),
        "chain6": (c6, "ms", mean_cpu("chain", "chain")),
        f"chain6_{alt.run.transport}": (pct(flat(alt_lat), 1e3), "ms", mean_cpu("alt", "alt")),
        "colocated_chain6": (co, "ms", mean_cpu("colo", "colo")),
        "frame_chain6": (fr, "ms", mean_cpu("frame", "chain")),
        "ray_frame_chain6": (rfr, "ms", mean_cpu("ray_frame", "ray_chain")),
        "wakeup": (wk, "ms", None),
    }
    for name, (st, unit, cpu) in rows.items():
        for k in ("p50", "p99", "max"):
            res[f"{name}_{k}_{unit}"] = round(st[k], 1 if unit == "us" else 3)
        res[f"{name}_n"] = st["n"]
        if cpu is not None:
            res[f"{name}_cpu_pct"] = cpu
    res.update({
        "ray_chain6_sent": ray_chain_sent, "chain6_sent": chain_sent,
        f"chain6_{alt.run.transport}_sent": alt_sent,
        "colocated_chain6_sent": colo_sent, "frame_chain6_sent_approx": frame_sent,
        "ray_frame_chain6_sent": ray_frame_sent,
        "frame_chain6_slot_reused": frame_reused,
        "frame_ring_horizon_ms": round(1e3 * dp.SHM_RING / 30, 1),
        "ray_chain6_actors_cpu_pct": mean_cpu("ray_chain", "ray_actors"),
        "chain6_driver_cpu_pct": mean_cpu("chain", "driver"),
        "colocated_chain6_driver_cpu_pct": mean_cpu("colo", "driver"),
        "frame_chain6_driver_cpu_pct": mean_cpu("frame", "driver"),
        "ray_chain6_total_cpu_pct": mean_cpu("ray_chain", "total"),
        "chain6_total_cpu_pct": mean_cpu("chain", "total"),
        "colocated_chain6_total_cpu_pct": mean_cpu("colo", "total"),
        "frame_chain6_total_cpu_pct": mean_cpu("frame", "total"),
        "ray_frame_chain6_total_cpu_pct": mean_cpu("ray_frame", "total"),
        "idle_ray_actors6_cpu_pct": mean_cpu("idle", "ray_actors"),
        "idle_chain_hosts7_cpu_pct": mean_cpu("idle", "chain"),
        "idle_colocated_host_cpu_pct": mean_cpu("idle", "colo"),
        "idle_echo_cpu_pct": mean_cpu("idle", "echo"),
        "idle_driver_cpu_pct": mean_cpu("idle", "driver"),
        "idle_total_cpu_pct": mean_cpu("idle", "total"),
        "wakeup_late_over_5ms_pct": round(100.0 * float(np.mean(wake > 0.005)), 2),
        "lockstep_rtf": round(ray_sim / max(driver.stats.wall_s, 1e-9), 3),
        "lockstep_cpu_s_per_sim_s": round(lock_cpu["hosts"] + lock_cpu["driver"], 3),
        "lockstep_hosts_cpu_s_per_sim_s": round(lock_cpu["hosts"], 3),
        "lockstep_inprocess_cpu_s_per_sim_s": round(ip_cpu / max(ip_sim, 1e-9), 3),
        "lockstep_rtf_cpu_bound": round(
            (os.cpu_count() or 1) / max(lock_cpu["hosts"] + lock_cpu["driver"], 1e-9), 2),
        "lockstep_rtf_inprocess": round(ip_sim / max(ip_wall, 1e-9), 3),
        "lockstep_sim_s": round(ray_sim, 3),
        "lockstep_inprocess_sim_s": round(ip_sim, 3),
        "lockstep_ray_start_and_stop_s": round(ray_total - driver.stats.wall_s, 2),
        "lockstep_hosts": len(g.groups),
        "rounds": args.rounds, "seconds_per_segment": args.seconds,
        "frame_seconds_per_segment": args.frame_seconds,
        "cpus": os.cpu_count(), "ray_version": ray.__version__,
        "python": platform.python_version(), "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "per_round_p50_ms": {k: [round(float(np.median(w)) * 1e3, 3) if w else None for w in v]
                             for k, v in (("ray_chain6", ray_chain_rounds), ("chain6", chain_lat),
                                          ("colocated_chain6", colo_lat), ("frame_chain6", frame_lat),
                                          ("ray_frame_chain6", ray_frame_rounds))},
        "cpu_per_segment": cpu_acc,
    })
    log("done; shutting Ray down")


def _teardown(tmp: Path) -> None:
    """Stop the Ray this process started, end any process of ours left, delete the temp dir."""
    import psutil

    from fsactors.runtime.local_cluster import kill

    try:
        import ray

        if ray.is_initialized():
            ray.shutdown()
    except Exception as e:  # noqa: BLE001 - still clean up
        print(f"ray.shutdown failed: {e!r}", file=sys.stderr)
    kill(psutil.Process().children(recursive=True))  # only our own descendants, by PID
    shutil.rmtree(tmp, ignore_errors=True)


def _print(res: dict[str, Any]) -> None:
    hdr = f"{'measurement':<50}{'p50':>10}{'p99':>10}{'max':>11}{'n/sent':>11}{'CPU %':>8}"
    print(hdr)
    print("-" * len(hdr))
    rows = [
        ("ray_hop", "us", "Ray call ray.get(a.ping.remote(x)) [call]"),
        ("dataplane_hop", "us", f"data plane 1 hop, one-way ({res['transport']})"),
        ("dataplane_rtt", "us", "data plane echo round trip"),
        *((f"dataplane_hop_{k}", "us", f"  the same on {k} (for comparison)")
          for k in LINKS if k != res["transport"]),
        ("ray_chain6", "ms", "Ray 6-actor chain @100 Hz (6 actors+driver)"),
        ("chain6", "ms", "runtime 6-hop chain @100 Hz (7 hosts)"),
        *((f"chain6_{k}", "ms", f"  the same on {k} (for comparison)")
          for k in ("sockets", "zmq") if k != res["transport"]),
        ("colocated_chain6", "ms", "runtime co-located 7 nodes @100 Hz (1 host)"),
        ("frame_chain6", "ms", "runtime 1280x720x3 frame, 6 hops @30 Hz"),
        ("ray_frame_chain6", "ms", "Ray frame as argument, 6 actors @30 Hz"),
        ("wakeup", "ms", "100 Hz sleep loop wake-up lateness"),
    ]
    for key, unit, label in rows:
        cpu = res.get(f"{key}_cpu_pct")
        sent = res.get(f"{key}_sent", res.get(f"{key}_sent_approx"))
        approx = "~" if f"{key}_sent_approx" in res else ""
        n = f"{res[f'{key}_n']}" + ("" if sent is None else f"/{approx}{sent}")
        f = ".1f" if unit == "us" else ".3f"
        vals = "".join(f"{res[f'{key}_{k}_{unit}']:>{w}{f}}" for k, w in (("p50", 10), ("p99", 10), ("max", 11)))
        print(f"{label + f' [{unit}]':<50}{vals}{n:>11}{'' if cpu is None else f'{cpu:.1f}':>8}")
    print()
    for k in ("chain6_driver_cpu_pct", "ray_chain6_total_cpu_pct", "chain6_total_cpu_pct",
              "idle_ray_actors6_cpu_pct", "idle_chain_hosts7_cpu_pct", "idle_colocated_host_cpu_pct",
              "idle_driver_cpu_pct", "idle_total_cpu_pct", "wakeup_late_over_5ms_pct",
              "frame_chain6_slot_reused", "frame_ring_horizon_ms",
              "lockstep_rtf", "lockstep_rtf_inprocess", "lockstep_cpu_s_per_sim_s",
              "lockstep_inprocess_cpu_s_per_sim_s", "lockstep_rtf_cpu_bound", "lockstep_sim_s",
              "lockstep_ray_start_and_stop_s", "ray_init_s", "actors_start_s", "bench_wall_s"):
        print(f"{k:<50}{res.get(k)!s:>10}")


if __name__ == "__main__":
    main()
