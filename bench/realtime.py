"""Real time under load (issue 28): the wake-up lateness of a bare 100 Hz loop and of the CAN
gateway's TX period, at normal priority and with the graph's real-time settings, without and
with a CPU-bound load of 2 processes beside them, and the car's watchdog trips.

    .venv/bin/python bench/realtime.py [--seconds 60] [--idle-seconds 10] [--json PATH]

Each scenario runs, at once and each in its own process, what a wall-clock run has on the
control path:

- ``core``: a bare 100 Hz loop (``time.sleep`` to absolute deadlines; a period missed by more
  than one is skipped, as the TX thread does) that sends the controller's command to the
  gateway every period: its lateness is the *bare loop* figure;
- ``master``: the same loop sending the master's heartbeat;
- ``gateway``: the real :class:`~fsactors.hw.canbus.CanBusAdapter` and
  :class:`~fsactors.hw.can_gateway.GatewayCore` on a loopback ``udp_multicast`` bus, a receiver
  thread handing the commands and heartbeats to the core; *TX lateness*: how late each 10 ms
  period began (``CanBusAdapter.tx_late``);
- ``vcu``: the simulated VCU (:class:`~fsactors.sim.vcu.SimVcu`) at 100 Hz on the same bus,
  driven to AS_DRIVING before the measurement starts, so every watchdog is armed.

*Watchdog trips*: the car's watchdog conditions, counted without latching: a gap of more than
50 ms between commands or 30 ms between master heartbeats as the gateway received them, more
than 100 ms between AI2VCU_Status frames at the VCU (its AI_COMMS_LOST). Beside them, what the
real watchdogs did: the gateway's latched E-stop reason and the VCU's final state and faults.
*Real-time settings*: the skidpad wall graph's groups (core, master, gateway, sim), applied by
:class:`~fsactors.runtime.realtime.RealtimeThreads` as a host applies them; ``rt_applied`` says
what each process got. The load: 2 processes spinning at normal priority.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PERIOD_S = 0.01
LEAD_S = 6.5  # from the processes' start to the measurement: the VCU's 5 s in AS_READY, then Go
GROUP = "239.74.163.20"
LIMITS_S = {"command": 0.05, "master": 0.03, "vcu": 0.1}  # the car's watchdogs
ROLES = {"core": "core", "master": "master", "gateway": "gateway", "vcu": "sim"}  # -> group


def _spin() -> None:
    while True:
        pass


def _realtime(spec: dict | None, where: str):
    if spec is None:
        return None
    from fsactors.graph.spec import RealtimeSpec
    from fsactors.runtime.realtime import RealtimeThreads

    rt = RealtimeThreads(RealtimeSpec(**spec), where, warn=lambda text: None)
    rt.lock_memory()
    return rt


def _pct(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None, "n": 0}
    a = np.asarray(values) * 1e3
    return {"p50_ms": round(float(np.percentile(a, 50)), 3),
            "p99_ms": round(float(np.percentile(a, 99)), 3),
            "max_ms": round(float(a.max()), 3), "n": int(a.size)}


def _gaps_over(times: list[float], limit: float, t0: float, t1: float) -> tuple[int, float]:
    """(gaps longer than ``limit`` within [t0, t1], the longest gap) of arrival times."""
    ts = [t for t in times if t0 <= t <= t1]
    edges = np.diff(np.asarray([t0, *ts, t1]))
    return int((edges > limit).sum()), round(float(edges.max()) * 1e3, 3)


def _paced(t0: float, t1: float, each, since: float, until: float) -> list[float]:
    """A 100 Hz loop from t0 to t1 calling ``each()`` per period; the lateness (s) of each
    period in [since, until)."""
    late = []
    deadline = t0
    while deadline < t1:
        d = deadline - time.monotonic()
        if d > 0:
            time.sleep(d)
        now = time.monotonic()
        if since <= deadline < until:
            late.append(now - deadline)
        each()
        deadline = now if now - deadline > PERIOD_S else deadline  # skip, do not burst
        deadline += PERIOD_S
    return late


def _start(role: str, q: Any, clock: Any, seconds: float) -> tuple[float, float]:
    """Tell the parent this process is set up; the measurement's (t0, t1) once all are."""
    q.put(("ready", role))
    while not clock.value:
        time.sleep(0.01)
    return clock.value, clock.value + seconds


def sender(role: str, spec: dict | None, seconds: float, dest: str, q: Any, clock: Any) -> None:
    """core / master: a bare 100 Hz loop sending its message to the gateway."""
    rt = _realtime(spec, ROLES[role])
    if rt is not None:
        rt.enter("loop")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.setblocking(False)
    payload = role.encode()
    t0, t1 = _start(role, q, clock, seconds)

    def send() -> None:
        try:
            sock.sendto(payload, dest)
        except OSError:
            pass  # the gateway not there yet: a gap it counts

    send_until = t1 + 0.2  # past the end: the gateway's last gap is the run's, not the stop's
    late = _paced(t0 - LEAD_S + 0.5, send_until, send, since=t0, until=t1)
    q.put((role, {"late": late, "rt": rt.report() if rt else None}))


def gateway(spec: dict | None, seconds: float, dest: str, port: int, q: Any, clock: Any) -> None:
    from fsactors.hw.can_gateway import GatewayCore
    from fsactors.hw.canbus import CanBusAdapter
    from fsactors.messages import MissionStatus, MissionStatusCode

    rt = _realtime(spec, "gateway")
    core = GatewayCore(cmd_timeout_s=LIMITS_S["command"], master_timeout_s=LIMITS_S["master"])
    core.set_mission(MissionStatus(stamp=0.0, mission="skidpad",
                                   status=MissionStatusCode.SELECTED), time.monotonic())
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(dest)
    sock.settimeout(0.05)
    arrivals: dict[str, list[float]] = {"core": [], "master": []}
    stop = threading.Event()

    def receive() -> None:  # the gateway host's loop, in short
        if rt is not None:
            rt.enter("loop")
        from fsactors.messages import ControlCommand

        while not stop.is_set():
            try:
                what = sock.recv(64).decode()
            except (socket.timeout, OSError):
                continue
            now = time.monotonic()
            arrivals[what].append(now)
            if what == "core":
                core.set_command(ControlCommand(stamp=now), now)
            else:
                core.master_alive(now)

    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    adapter = CanBusAdapter(core, "udp_multicast", GROUP, port=port, loopback=True, realtime=rt)
    adapter.start()
    t0, t1 = _start("gateway", q, clock, seconds)
    time.sleep(max(0.0, t0 - time.monotonic()))
    adapter.tx_late.clear()
    time.sleep(max(0.0, t1 - time.monotonic()))
    late = list(adapter.tx_late)
    h = core.health()
    adapter.close()
    stop.set()
    rx.join(1.0)
    sock.close()
    trips = {k: _gaps_over(arrivals[r], LIMITS_S[k], t0, t1)
             for k, r in (("command", "core"), ("master", "master"))}
    q.put(("gateway", {"late": late, "rt": rt.report() if rt else None, "trips": trips,
                       "estop_reason": h["estop_reason"], "as_state": h["as_state"],
                       "overruns": adapter.health()["overruns"]}))


def vcu(spec: dict | None, seconds: float, port: int, q: Any, clock: Any) -> None:
    from fsactors.hw.canbus import open_bus
    from fsactors.messages import Ami
    from fsactors.sim.bridge import BusPort
    from fsactors.sim.vcu import SimVcu

    rt = _realtime(spec, "sim")
    if rt is not None:
        rt.enter("loop")
    bus = BusPort(open_bus("udp_multicast", GROUP, port=port, loopback=True))
    v = SimVcu()
    v.set_mission(Ami.SKIDPAD)
    v.set_asms(True)
    v.set_tsms(True)
    status: list[float] = []
    t0, t1 = _start("vcu", q, clock, seconds)
    go_at = t0 - 0.3

    def step() -> None:
        now = time.monotonic()
        for f in bus.receive(now):
            if f.arbitration_id == 0x510:
                status.append(now)
            v.on_frame(f, now)
        if go_at <= now < go_at + 0.05:
            v.set_go(True)
        bus.send(v.step(now, (0.0, 0.0, 0.0, 0.0), 0.0))

    _paced(t0 - LEAD_S + 0.5, t1, step, since=t0, until=t1)
    bus.close()
    q.put(("vcu", {"rt": rt.report() if rt else None,
                   "trips": {"vcu": _gaps_over(status, LIMITS_S["vcu"], t0, t1)},
                   "as_state": v.as_state.name, "faults": sorted(v.faults)}))


def scenario(rt: bool, loaded: bool, seconds: float, specs: dict[str, dict]) -> dict[str, Any]:
    from fsactors.hw.canbus import run_port

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    tmp = tempfile.mkdtemp(prefix="fsa-rtbench-")
    dest = os.path.join(tmp, "gw.sock")
    port = run_port(tmp)
    load = [ctx.Process(target=_spin, daemon=True) for _ in range(2 if loaded else 0)]
    for p in load:
        p.start()
    clock = ctx.Value("d", 0.0)  # t0 (monotonic), once every process is set up
    spec = (lambda role: specs[ROLES[role]]) if rt else (lambda role: None)
    procs = [ctx.Process(target=sender, args=("core", spec("core"), seconds, dest, q, clock)),
             ctx.Process(target=sender, args=("master", spec("master"), seconds, dest, q, clock)),
             ctx.Process(target=gateway, args=(spec("gateway"), seconds, dest, port, q, clock)),
             ctx.Process(target=vcu, args=(spec("vcu"), seconds, port, q, clock))]
    try:
        for p in procs:
            p.start()
        for _ in procs:  # (imports take seconds on a loaded machine)
            q.get(timeout=120)
        clock.value = time.monotonic() + LEAD_S
        got = dict(q.get(timeout=seconds + LEAD_S + 60) for _ in procs)
        for p in procs:
            p.join(10)
    finally:
        for p in load + procs:
            if p.is_alive():
                p.terminate()
                p.join(5)
        for f in Path(tmp).iterdir():
            f.unlink()
        os.rmdir(tmp)
    trips = {**got["gateway"]["trips"], **got["vcu"]["trips"]}
    return {
        "rt": rt, "loaded": loaded, "seconds": seconds,
        "bare": _pct(got["core"]["late"]), "master_loop": _pct(got["master"]["late"]),
        "tx": _pct(got["gateway"]["late"]), "tx_overruns": got["gateway"]["overruns"],
        "watchdog_trips": sum(n for n, _ in trips.values()),
        "trips": {k: n for k, (n, _) in trips.items()},
        "longest_gap_ms": {k: g for k, (_, g) in trips.items()},
        "gateway_estop": got["gateway"]["estop_reason"],
        "vcu_state": got["vcu"]["as_state"], "vcu_faults": got["vcu"]["faults"],
        "applied": {role: _applied(r["rt"]) for role, r in got.items()},
    }


def _applied(rep: dict | None) -> dict[str, str]:
    """thread -> 'fifo 80' (or 'other'), and the memory lock, from a RealtimeThreads report."""
    if rep is None:
        return {}
    out = {name: t["policy"] + (f" {t['priority']}" if t["priority"] else "")
           for name, t in rep["threads"].items()}
    out["memory"] = rep["memory"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="each loaded scenario (s)")
    ap.add_argument("--idle-seconds", type=float, default=10.0, help="each unloaded one (s)")
    ap.add_argument("--json", type=Path, help="write the figures as JSON to this path")
    args = ap.parse_args()
    if args.seconds <= 0 or args.idle_seconds <= 0:
        ap.error("--seconds and --idle-seconds must be > 0")
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph

    g, _ = build_graph(RunOptions(mission="skidpad", clock="wall"))
    specs = {n: s.realtime.model_dump() for n, s in g.spec.groups.items() if s.realtime}
    runs = {}
    for loaded in (False, True):
        for rt in (False, True):
            name = f"{'loaded' if loaded else 'idle'}_{'rt' if rt else 'normal'}"
            runs[name] = scenario(rt, loaded, args.seconds if loaded else args.idle_seconds,
                                  specs)
            r = runs[name]
            print(f"{name}: bare p99 {r['bare']['p99_ms']} ms, TX p99 {r['tx']['p99_ms']} ms, "
                  f"trips {r['watchdog_trips']}", file=sys.stderr)
    head = ["scenario", "s", "bare p50/p99/max ms", "TX p50/p99/max ms", "trips cmd/master/vcu",
            "VCU end", "gateway E-stop"]
    rows = []
    for name, r in runs.items():
        b, t = r["bare"], r["tx"]
        rows.append([name, f"{r['seconds']:.0f}", f"{b['p50_ms']}/{b['p99_ms']}/{b['max_ms']}",
                     f"{t['p50_ms']}/{t['p99_ms']}/{t['max_ms']}",
                     "/".join(str(r["trips"][k]) for k in ("command", "master", "vcu")),
                     r["vcu_state"] + (f" {','.join(r['vcu_faults'])}" if r["vcu_faults"] else ""),
                     r["gateway_estop"] or "-"])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    for row in [head, ["-" * w for w in widths], *rows]:
        print(" | ".join(str(x).ljust(w) for x, w in zip(row, widths)))
    out = {
        "loaded_rt_tx_lateness_p99_ms": runs["loaded_rt"]["tx"]["p99_ms"],
        "loaded_normal_tx_lateness_p99_ms": runs["loaded_normal"]["tx"]["p99_ms"],
        "loaded_rt_bare_lateness_p99_ms": runs["loaded_rt"]["bare"]["p99_ms"],
        "loaded_normal_bare_lateness_p99_ms": runs["loaded_normal"]["bare"]["p99_ms"],
        "loaded_rt_watchdog_trips": runs["loaded_rt"]["watchdog_trips"],
        "loaded_normal_watchdog_trips": runs["loaded_normal"]["watchdog_trips"],
        "rt_applied": runs["loaded_rt"]["applied"],
        "cpus": os.cpu_count(), "load_average": os.getloadavg(),
        "scenarios": runs,
    }
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
