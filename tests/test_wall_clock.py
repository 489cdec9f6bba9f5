"""``--clock wall``: the simulated mission in real time on the real transports (issue 10): CAN
over python-can ``udp_multicast`` kept on this host, GNSS bytes over a pty, through the wire
nodes of ``fsactors/configs/overlays/wall.yaml`` (``fsactors.sim.bridge``, ``fsactors.actors.sim_bridge``).
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from fsactors.actors.base import NodeContext
from fsactors.actors.can_gateway import CanGatewayNode
from fsactors.actors.gnss import GnssNode
from fsactors.actors.sim_bridge import SimBridgeRxNode, SimBridgeTxNode
from fsactors.app.mission_run import RunOptions
from fsactors.graph.loader import build_graph
from fsactors.hw.adsdv_codec import AdsDvCodec, Vcu2AiStatus
from fsactors.hw.can_gateway import GatewayCore
from fsactors.hw.canbus import CanBusAdapter, open_bus, run_port
from fsactors.hw.gnss import GnssParser, SerialGnss
from fsactors.phaselock import PhaseLock
from fsactors.runtime.run_info import DRIVER
from fsactors.messages import (Ami, AsState, CanFrame, CanFrames, MissionStatus, MissionStatusCode,
                               SerialChunk)
from fsactors.sim.bridge import VCU_TX_IDS, BusPort, SerialPort
from fsactors.sim.gnss_writer import GnssWriter
from fsactors.sim.vcu import SimVcu

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from cpu_load import cpu_load  # noqa: E402
from polling import wait_until  # noqa: E402

GROUP = "239.74.163.20"
REF = (49.3267, 8.5656, 100.0)


@pytest.fixture
def port(tmp_path) -> int:
    return run_port(str(tmp_path))  # one bus per test, as one per run


# --- the bridge core -----------------------------------------------------------------------------


def test_loopback_bus_stays_on_this_host(port):
    a = open_bus("udp_multicast", GROUP, port=port, loopback=True)
    b = open_bus("udp_multicast", GROUP, port=port, loopback=True)
    try:
        sock = a._multicast._socket
        assert sock.getsockname() == (GROUP, port)  # bound to the group: no unicast datagrams
        assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0
        uni = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        uni.sendto(b"\x00" * 16, ("127.0.0.1", port))
        uni.close()
        a.send(can.Message(arbitration_id=0x510, data=b"\x01", is_extended_id=False))
        got = b.recv(1.0)
        assert got is not None and got.arbitration_id == 0x510
        assert a.recv(1.0).arbitration_id == 0x510  # a member hears its own frames
        assert b.recv(0.1) is None  # and nothing else (the unicast datagram never arrived)
    finally:
        a.shutdown()
        b.shutdown()


def test_bus_port_drops_own_frames_and_passes_the_rest(port):
    vcu = BusPort(open_bus("udp_multicast", GROUP, port=port, loopback=True))
    ai = open_bus("udp_multicast", GROUP, port=port, loopback=True)
    codec = AdsDvCodec("VCU")
    try:
        vcu.send([codec.encode(Vcu2AiStatus(as_state=2, ami_state=Ami.SKIDPAD), 1.0)])
        seen = ai.recv(1.0)
        assert seen is not None and seen.arbitration_id in VCU_TX_IDS
        for fid in (0x510, 0x511, 0x7FF):  # the AI's frames and a stranger's all reach the VCU
            ai.send(can.Message(arbitration_id=fid, data=bytes(8), is_extended_id=False))
        frames: list[CanFrame] = []
        assert wait_until(lambda: frames.extend(vcu.receive(5.0)) or len(frames) >= 3)
        assert [f.arbitration_id for f in frames] == [0x510, 0x511, 0x7FF]
        assert all(f.timestamp == 5.0 for f in frames)  # stamped on the caller's clock
        h = vcu.health()
        assert h["own_frames"] == 1 and h["tx_frames"] == 1 and h["rx_frames"] == 3
    finally:
        vcu.close()
        ai.shutdown()


def test_sim_vcu_and_gateway_shake_hands_through_the_bridge(port):
    """The simulated VCU behind a BusPort and the real gateway adapter on one loopback bus for 1 s
    at 100 Hz: the handshake toggles, the VCU reaches and keeps AS_READY without a fault."""
    bus = BusPort(open_bus("udp_multicast", GROUP, port=port, loopback=True))
    core = GatewayCore(cmd_timeout_s=1.0, master_timeout_s=1.0)
    adapter = CanBusAdapter(core, "udp_multicast", GROUP, port=port, loopback=True)
    adapter.start()
    vcu = SimVcu(comms_timeout_s=0.5)  # behaviour, not this VM's timing, is checked here
    vcu.set_mission(Ami.SKIDPAD)
    vcu.set_asms(True)
    vcu.set_tsms(True)
    try:
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            now = time.monotonic()
            core.master_alive(now)
            core.set_mission(MissionStatus(stamp=now, mission="skidpad",
                                           status=MissionStatusCode.SELECTED), now)
            for f in bus.receive(now):
                vcu.on_frame(f, now)
            bus.send(vcu.step(now, (0.0, 0.0, 0.0, 0.0), 0.0))
            time.sleep(0.01)
        assert vcu.as_state is AsState.READY and vcu.faults == frozenset()
        h = core.health()
        assert h["handshake_toggles"] >= 5 and h["bad_frames"] == 0
        assert h["ignored_frames"] > 0  # its own frames came back and were ignored
        assert bus.health()["own_frames"] > 0 and vcu.bad_frames == 0
    finally:
        adapter.close()
        bus.close()


def _epoch(writer: GnssWriter, t: float, east: float) -> bytes:
    return writer.encode(t, east, 2.0)


def test_serial_port_feeds_the_gnss_driver(tmp_path):
    writer = GnssWriter(*REF)
    link = tmp_path / "gnss.pty"
    out = SerialPort(link)
    reader = SerialGnss(str(link), parser=GnssParser(*REF), backoff_s=0.02)
    reader.start()
    try:
        assert wait_until(lambda: reader.connected)
        for k in range(5):
            assert out.write(_epoch(writer, 0.1 * k, float(k))) == 100  # one NAV-PVT frame
        fixes = []
        assert wait_until(lambda: fixes.extend(reader.poll()) or len(fixes) >= 5)
        assert [round(f.east, 2) for f in fixes] == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert all(round(f.north, 2) == 2.0 for f in fixes)
        assert reader.parser.stats.parse_errors == 0
    finally:
        reader.stop()
        out.close()
    assert not link.exists()  # the link goes with the pty


def test_serial_port_never_blocks_without_a_reader(tmp_path):
    out = SerialPort(tmp_path / "gnss.pty")
    try:
        t0 = time.monotonic()
        written = sum(out.write(bytes(4096)) for _ in range(256))  # 1 MiB, nobody reading
        assert time.monotonic() - t0 < 2.0
        assert written < 1 << 20 and out.counts["bytes_dropped"] == (1 << 20) - written
    finally:
        out.close()


# --- the wire nodes ------------------------------------------------------------------------------


def test_wire_nodes_agree_with_gateway_and_gnss_on_bus_and_port(tmp_path):
    """Nodes configured from the same run directory meet on one bus and one pty: the VCU's
    frames reach the gateway, the gateway's reach the simulator, the bytes reach the GNSS node."""
    ctx = NodeContext(run_dir=tmp_path, clock="wall")
    params = dict(channel=GROUP)
    rx, tx = SimBridgeRxNode("sim_rx", params), SimBridgeTxNode("sim_tx", params)
    gw = CanGatewayNode("can_gateway", {"interface": "udp_multicast", "channel": GROUP})
    gnss = GnssNode("gnss", {"source": "serial", "port": "gnss.pty",
                             "reconnect_backoff_s": 0.02, "latency_s": 0.05,
                             **dict(zip(("ref_lat_deg", "ref_lon_deg", "ref_alt_m"), REF))})
    nodes = (rx, tx, gw, gnss)
    for n in nodes:
        n.configure(ctx)
        n.activate()
    try:
        assert tx.serial.path == str(tmp_path / "gnss.pty")
        assert wait_until(lambda: gnss.reader.connected)
        status = AdsDvCodec("VCU").encode(Vcu2AiStatus(as_state=2, ami_state=Ami.SKIDPAD))
        tx.on_input("can_rx", CanFrames(stamp=1.0, frames=(status,)), 1.0)
        assert wait_until(lambda: gw.core.vcu_status(gw.adapter.clock()).as_state is AsState.READY)
        got: list[CanFrames] = []

        def poll() -> bool:
            rx.on_timer(2.0)
            got.extend(m for _, m in rx.drain())
            return sum(len(m.frames) for m in got) >= 5

        assert wait_until(poll)  # the gateway's TX thread: five AI2VCU frames every 10 ms
        ids = {f.arbitration_id for m in got for f in m.frames}
        assert ids == {0x510, 0x511, 0x512, 0x513, 0x514}  # none of the VCU's own
        tx.on_input("serial", SerialChunk(stamp=1.0, data=_epoch(GnssWriter(*REF), 1.0, 3.0)), 1.0)
        fixes = []

        def fix() -> bool:
            gnss.on_timer(10.0)
            fixes.extend(m for _, m in gnss.drain())
            return bool(fixes)

        assert wait_until(fix)
        assert round(fixes[0].east, 2) == 3.0 and fixes[0].stamp <= 10.0 - 0.05
        assert tx.health()["bytes_written"] == 100 and tx.health()["tx_frames"] == 1
    finally:
        for n in nodes:
            n.shutdown()
    assert not (tmp_path / "gnss.pty").exists()


@pytest.mark.parametrize("mission", ["acceleration", "skidpad", "autocross", "trackdrive",
                                     "ebs_test", "inspection"])
def test_wall_overlay_applies_to_every_mission(mission):
    g, data = build_graph(RunOptions(mission=mission, clock="wall"))
    assert g.spec.clock.mode == "wall"
    assert g.groups["sim"] == ["sim_rx", "sim", "sim_tx"]  # the sim's step between its wires
    # mapping and planning in a host of their own, below the estimation -> control loop
    if mission == "inspection":
        assert "mapping" not in g.groups
    else:
        assert g.groups["mapping"] == ["mapper", "awareness", "planner"]
        assert g.realtime("mapping").priority < g.realtime("core").priority
    assert g.groups["core"] == ["gnss", "ekf", "controller"]
    sim = g.spec.nodes["sim"].inputs["can_tx"]
    assert sim.source == "sim_rx/can_tx" and not sim.feedback
    assert "can_rx" not in g.spec.nodes["can_gateway"].inputs
    assert "serial" not in g.spec.nodes["gnss"].inputs
    gw, gnss, tx = g.params["can_gateway"], g.params["gnss"], g.params["sim_tx"]
    assert gw.interface == "udp_multicast" and gw.udp_loopback
    assert (gw.channel, gw.udp_port) == (tx.channel, tx.udp_port)
    assert gnss.source == "serial" and gnss.port == tx.gnss_link
    assert gw.cmd_timeout_s == 0.05 and gw.master_timeout_s == 0.03  # the car's, unchanged


# --- timers that follow their data (PhaseLock) ---------------------------------------------------


def _fire_times(lock: PhaseLock, arrivals: list[float], until: float, dt: float = 1e-4):
    """Step a clock by ``dt`` to ``until``: trigger at each arrival, fire when due; the firing
    times and whether a trigger made each."""
    fires, todo, t = [], sorted(arrivals), 0.0
    while t < until:
        while todo and todo[0] <= t + 1e-12:
            todo.pop(0)
            lock.trigger()
        if lock.due(t):
            fires.append((round(t, 4), lock.fired(t)))
        t = round(t + dt, 6)
    return fires


def test_a_phase_lock_follows_its_stream_and_keeps_its_period_without_one():
    p = 0.01
    # a stream 8 ms after the timer's own phase, with +-1 ms of jitter: every firing after the
    # first follows an arrival at once
    arrivals = [0.008 + k * p + (0.001 if k % 3 == 1 else -0.001 if k % 3 == 2 else 0.0)
                for k in range(50)]
    fires = _fire_times(PhaseLock(p, 0.0), arrivals, 0.5)
    assert fires[0] == (0.0, False)
    assert [round(t, 4) for t, by in fires[1:]] == [round(a, 4) for a in arrivals[:len(fires) - 1]]
    assert all(by for _, by in fires[1:])
    # no stream: the nominal period on absolute deadlines
    plain = _fire_times(PhaseLock(p, 0.0), [], 0.1)
    assert [t for t, _ in plain] == [round(k * p, 4) for k in range(10)]
    assert not any(by for _, by in plain)


def test_a_phase_lock_catches_a_stream_just_after_its_deadlines_and_fires_a_burst_once():
    p = 0.01
    late = [0.0003 + k * p for k in range(40)]  # 0.3 ms after each of its deadlines
    fires = _fire_times(PhaseLock(p, 0.0), late, 0.4)
    lag = [round(t - max(a for a in late if a <= t + 1e-9), 4) for t, _ in fires if t >= late[0]]
    assert lag[-20:] == [0.0] * 20  # locked within a few periods (3/4 of one each time)
    assert max(lag) <= 0.75 * p
    # two arrivals 1 ms apart (a burst after a stall): one firing; a stall: no catching up
    lock = PhaseLock(p, 0.0)
    assert _fire_times(lock, [0.002, 0.003], 0.019) == [(0.0, False), (0.0075, True)]
    lock = PhaseLock(p, 0.0)
    lock.fired(0.0)
    assert lock.due(0.035) and not lock.fired(0.035) and lock.deadline == pytest.approx(0.045)
    with pytest.raises(ValueError, match="period"):
        PhaseLock(0.0, 0.0)


WALL_PAIR = """
clock: {mode: wall}
nodes:
  src: {kind: source, group: a, params: {rate_hz: 90}}
  free: {kind: phased, group: b, params: {rate_hz: 100}, inputs: {in: src/out}}
  paced: {kind: paced, group: b, params: {rate_hz: 100}, inputs: {in: src/out}}
  relay: {kind: relay, group: b, inputs: {in: paced/out}}
"""


def _wall_pair(tmp_path):
    """The two hosts of WALL_PAIR, not yet configured, and their run (for cleanup_run)."""
    import textwrap

    from fsactors.graph.validate import validate_graph
    from fsactors.graph.yaml_io import load_merged
    from fsactors.runtime.host import NodeHost
    from fsactors.runtime.runs import make_run

    path = tmp_path / "g.yaml"
    path.write_text(textwrap.dedent(WALL_PAIR))
    data, origin = load_merged(path)
    g = validate_graph(data, path.resolve(), origin)
    run = make_run(g)
    return run, {grp: NodeHost(g, grp, run) for grp in ("a", "b")}


def test_a_wall_host_fires_a_triggered_timer_as_its_data_arrives(tmp_path):
    """Two wall-clock hosts in this process, a 90 Hz producer in one, two 100 Hz timers in the
    other: the one with the trigger input fires as each message arrives (11.1 ms apart: within
    the lock's 3/4 to 5/4 of its period), the one without keeps its own phase (a message waits
    0-11 ms for it); the triggered node and its producers run first in a turn."""
    from fsactors.runtime.runs import cleanup_run

    run, hosts = _wall_pair(tmp_path)
    lags: dict[str, list[float]] = {"paced/out": [], "free/out": []}

    def seen(topic, msg, step, payload):
        if topic in lags:
            lags[topic].append(msg.stamp - msg.trace[0][1])

    where = {grp: h.configure()["address"] for grp, h in hosts.items()}
    hosts["b"].hooks.on_publish.append(seen)
    assert hosts["b"].names == ["free", "paced", "relay"]  # the graph's order
    assert [s.name for s in hosts["b"].wall_order()] == ["paced", "free", "relay"]
    assert hosts["b"].by_name["paced"].triggers == {"in"}
    threads = []
    try:
        for grp, h in hosts.items():
            h.set_peers(where)
            threads.append(threading.Thread(target=h.run_wall, daemon=True))
            threads[-1].start()
        time.sleep(1.0)
    finally:
        for h in hosts.values():
            h.stopped = True
        for t in threads:
            t.join(2.0)
        for h in hosts.values():
            h.shutdown()
        cleanup_run(run)
    lock = hosts["b"].by_name["paced"].lock
    assert hosts["b"].by_name["free"].lock is None
    paced, free = lags["paced/out"], lags["free/out"]
    why = {k: sorted(round(x * 1e3, 1) for x in v) for k, v in lags.items()}
    assert len(paced) > 50 and len(free) > 50, why
    # within 1 ms of the message: as delivered, not a phase later. (A loaded machine stalls
    # these normal-priority threads now and then: shares, not every firing.)
    fast = {k: sum(x < 0.001 for x in v) / len(v) for k, v in lags.items()}
    assert fast["paced/out"] > 0.4 and fast["paced/out"] > fast["free/out"] + 0.25, (fast, why)
    assert lock.triggered_fires > 0.3 * len(paced), (lock.triggered_fires, why)


def test_a_wall_host_takes_everything_waiting_after_a_stall_in_one_turn(tmp_path):
    """A peer's 20 separate sends while this host's loop was kept off the CPU: its next turn
    sees all of them (the newest included), not one frame per peer and turn."""
    from fsactors.runtime.runs import cleanup_run

    run, hosts = _wall_pair(tmp_path)
    try:
        where = {grp: h.configure()["address"] for grp, h in hosts.items()}
        for h in hosts.values():
            h.set_peers(where)
        a, b = hosts["a"], hosts["b"]
        src = a.by_name["src"]
        for k in range(20):
            src.next_timer = 0.0
            a.run_slot(src, None, 0.01 * k)
            a.flush_out()  # one frame each
        time.sleep(0.05)
        b.receive(100)
        got = [m.stamp for _, m in b.by_name["free"].inputs["in"].buf]
        assert got == pytest.approx([0.01 * k for k in range(20)])
        b.receive(0)  # nothing left: returns at once
    finally:
        for h in hosts.values():
            h.shutdown()
        cleanup_run(run)


def test_a_kick_sends_the_gateway_period_at_once():
    """CanBusAdapter.kick (a new command): the TX thread sends at once, its phase follows the
    kicks; without them it keeps its 10 ms deadlines."""
    from fsactors.hw.can_gateway import GatewayCore
    from fsactors.hw.canbus import CanBusAdapter

    adapter = CanBusAdapter(GatewayCore(), "virtual", f"kick_test_{os.getpid()}")
    adapter.start()
    kicks = []
    try:
        time.sleep(0.1)
        untouched = len(adapter.tx_times)
        time.sleep(0.005)
        for _ in range(40):  # 10 ms apart, half a period from the thread's own phase
            kicks.append(adapter.clock())
            adapter.kick()
            time.sleep(0.01)
    finally:
        adapter.close()
    sends = list(adapter.tx_times)
    assert untouched >= 5
    kicked = adapter.health()["kicked_periods"]
    assert kicked >= 30
    after = [min(s - k for s in sends if s >= k) for k in kicks[5:]]
    assert sorted(after)[len(after) // 2] < 0.002  # the median kick went out at once


# --- recording off the wall loop ------------------------------------------------------------------


class _RecordedHost:
    """What a HostRecording uses of its host: the run, the graph, the clock, the outlets."""

    def __init__(self, graph, clock: str):
        from fsactors.runtime.run_info import RunInfo

        self.graph = graph
        self.run = RunInfo(run_id="r", ipc_dir="", clock=clock, step_s=0.01, record_period_s=0.1,
                           record_first_id=1001)
        self.group, self.now, self.sent = "core", 0.0, []
        self.out = self

    def send(self, to: str, frames: list[bytes]) -> None:
        self.sent.append((to, threading.current_thread().name, frames))


def test_a_wall_host_encodes_its_records_on_a_thread_of_their_own():
    """On the wall clock the loop hands each period's messages to the encoder thread and sends
    the batches it has done, in order, at its next turns (the same bytes as in lockstep, where
    the loop encodes them itself); its end waits for the last and the thread ends."""
    from fsactors.messages import ControlCommand
    from fsactors.recording.host_records import HostRecording

    def feed(rec: HostRecording, host: _RecordedHost, turns: list[float]) -> None:
        for t in turns:
            host.now = t
            rec.on_publish("controller/command", ControlCommand(stamp=t, steer=t), -1, None)
            rec.on_step_done(-1, t, {})

    turns = [round(0.01 * k, 2) for k in range(30)]
    graph, _ = build_graph(RunOptions(mission="skidpad", clock="wall"))
    lock_host, wall_host = _RecordedHost(graph, "lockstep"), _RecordedHost(graph, "wall")
    sync, threaded = HostRecording(lock_host), HostRecording(wall_host)
    assert sync.encoder_thread is None
    encoder = threaded.encoder_thread.thread
    assert encoder.is_alive() and encoder.name == "record-encoder"
    encoded_on: list[str] = []
    inner = threaded._encode
    threaded.encoder_thread._encode = lambda items: encoded_on.append(
        threading.current_thread().name) or inner(items)
    feed(sync, lock_host, turns)
    feed(threaded, wall_host, turns)
    assert wait_until(lambda: threaded.batches == sync.batches == 3)
    threaded.on_step_done(-1, 0.3, {})  # the next turn sends what was done
    sync.send()
    threaded.send()  # the loop's end
    assert [f for _, _, f in wall_host.sent] == [f for _, _, f in lock_host.sent]
    assert len(wall_host.sent) == 4 and {to for to, _, _ in wall_host.sent} == {DRIVER}
    assert set(encoded_on) == {"record-encoder"}  # none in the loop's thread
    assert {name for _, name, _ in wall_host.sent} == {threading.current_thread().name}
    encoder.join(2.0)
    assert not encoder.is_alive() and threaded.encoder_thread is None


# --- end to end ----------------------------------------------------------------------------------


def _may_fifo() -> bool:
    """Whether this process may make a thread SCHED_FIFO (tried on a thread that then ends)."""
    ok: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            ok.append(True)
        except (OSError, AttributeError):
            pass

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return bool(ok)


@pytest.mark.slow
@pytest.mark.usefixtures("ray_cluster")
def test_skidpad_in_real_time_on_the_real_transports_under_load(tmp_path):
    """The car's watchdogs unchanged (master 30 ms, command 50 ms, VCU 100 ms), two CPU-bound
    processes beside the run: the time-critical threads run with SCHED_FIFO (issue 28)."""
    from fsactors.app.mission_run import run_mission

    if not _may_fifo():  # (the refusal path: tests/test_realtime.py)
        pytest.skip("this process may not use SCHED_FIFO (no CAP_SYS_NICE, RLIMIT_RTPRIO 0): "
                    "at normal priority the car's watchdogs trip under load")
    with cpu_load(2):
        r = run_mission(RunOptions(out=tmp_path, mission="skidpad", clock="wall", record=False))
    nodes = r["nodes"]
    gnss, gw, rx, sim, master = (nodes[n]["health"] for n in
                                 ("gnss", "can_gateway", "sim_rx", "sim", "master"))
    why = (f"{r['final_as_state']} {r['as_history']}: VCU faults {sim['vcu_faults']!r}, "
           f"gateway E-stop {gw['estop_reason']!r}, master {master['emergency_reason']!r}; "
           f"stalls: simulator {rx['max_poll_gap_s']} s, gateway TX {rx['max_bus_gap_s']} s "
           f"({gw['bus_overruns']} late periods); realtime {r['realtime']}")
    assert r["completed"] is True, why
    # (cones: how the car drives on the wall clock's timing is issue 24's, not asserted here)
    assert len(r["laps"]) == 4 and r["off_course"] == 0
    assert r["ebs_triggered"] is False and r["final_as_state"] == "finished"
    assert gnss["connected"] and gnss["fixes"] > 300 and gnss["parse_errors"] == 0
    assert gw["handshake_toggles"] > 1000 and gw["bad_frames"] == 0
    assert not os.path.exists(tmp_path / "gnss.pty")
    assert not sim["vcu_faults"]  # no AI_COMMS_LOST: the VCU always had the gateway's frames
    assert gw["bus_tx_errors"] == 0 and gw["bus_send_errors"] == 0
    # the timers follow the data: the command within the sample's period, the TX on commands
    assert r["latency"]["imu->command"]["p50_ms"] < 10.0
    assert gw["bus_kicked_periods"] > 1000
    # what each host got: the graph's groups, SCHED_FIFO where the process may
    rt = r["realtime"]
    assert set(rt) == {"core", "gateway", "master", "sim", "mapping"}
    expect = {"gateway": 80, "master": 70, "core": 60, "sim": 60, "mapping": 50}
    for group, prio in expect.items():
        got = rt[group]["realtime"]
        threads = got["threads"]
        assert got["asked"]["priority"] == prio and threads["loop"]["periods"] > 1000
        assert all(not t["demoted"] for t in threads.values()), threads  # nothing spun
        assert {t["policy"] for t in threads.values()} == {"fifo"}, threads
        critical = {n: t["priority"] for n, t in threads.items()
                    if n in ("loop", "can-tx", "can-rx")}
        assert set(critical.values()) == {prio}
        # every other thread of the process (Ray's, Python's): just above normal
        assert {t["priority"] for n, t in threads.items() if n not in critical} == {1}
        assert got["memory"] == "locked" and got["warnings"] == []
        gc_rep = rt[group]["gc"]
        assert gc_rep["collections"] > 0 and gc_rep["outside_idle"] == 0  # none in a period
    assert {"can-tx", "can-rx"} <= set(rt["gateway"]["realtime"]["threads"])
    tx = rt["gateway"]["realtime"]["threads"]["can-tx"]
    assert tx["periods"] > 3000 and tx["busy_p99_ms"] < 5.0
