"""The runtime on a real local Ray cluster: wiring, input policies, co-location, lifecycle,
lockstep determinism, faults seen by the driver."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.runtime.runs import run_graph
from fsactors.runtime.faults import Fault

pytestmark = pytest.mark.usefixtures("ray_cluster")


def graph(tmp_path: Path, text: str):
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(text))
    data, origin = load_merged(p)
    return validate_graph(data, p.resolve(), origin), data


CHAIN = """
clock: {mode: lockstep, step_s: 0.01}
nodes:
  src: {kind: source, group: a, params: {rate_hz: 100, noise: true}}
  r1: {kind: relay, group: a, inputs: {in: src/out}}
  r2: {kind: relay, group: b, inputs: {in: r1/out}}
  m: {kind: merge, group: c, inputs: {a: r2/out, b: {from: m/out, feedback: true}}}
  sink: {kind: sink, group: b, inputs: {in: {from: m/out, policy: queue, depth: 8}}}
"""


def test_chain_delivers_every_message_in_order(tmp_path):
    g, data = graph(tmp_path, CHAIN)
    res = run_graph(g, data, sim_time_s=1.0, record=("m/out", "sink/seen"), seed=3)
    assert res.counts["m/out"] == 101 and res.counts["sink/seen"] == 101
    assert res.node_stats["r2"]["inputs"]["in"] == 101
    assert res.node_stats["m"]["inputs"]["b"] == 100  # feedback: last step's output not yet seen
    assert all(s["errors"] == 0 and s["drops"] == 0 for s in res.node_stats.values())
    # co-location: src and r1 share a process, r2 and sink another, m a third
    pids = {gr: info["pid"] for gr, info in res.host_info.items()}
    assert len(set(pids.values())) == 3
    assert res.host_info["a"]["nodes"] == ["src", "r1"]


def test_lockstep_is_deterministic_and_seed_changes_noise(tmp_path):
    """Same seed, same trace, also with the groups of the graph's loop in one host (b and c
    wait on each other: runtime.layout); another seed, another trace."""
    g, data = graph(tmp_path, CHAIN)
    runs = [run_graph(g, data, sim_time_s=0.5, trace=True, seed=s, lockstep_hosts=hosts)
            for s, hosts in ((7, "groups"), (7, "loop"), (8, "groups"))]
    assert {gr: i["nodes"] for gr, i in runs[1].host_info.items()} == {
        "a": ["src", "r1"], "b+c": ["r2", "m", "sink"]}
    assert runs[1].placement.keys() == {"a", "b", "c"}
    assert runs[0].trace == runs[1].trace  # the groups that published, too
    t1, t2, t3 = ([(step, topic, stamp, dig) for step, _, topic, stamp, dig in r.trace] for r in runs)
    assert len(t1) > 200
    assert t1 == t2
    assert t1 != t3
    assert {x[1] for x in t1 if x[0] == 0} == {"src/out", "r1/out", "r2/out", "m/out", "sink/seen"}


def test_the_same_run_over_tcp_and_over_zmq_gives_the_same_trace(tmp_path):
    """Every transport the runtime has (here: TCP between every two hosts, as between the car's
    computers, and ZeroMQ) delivers the lockstep run the Unix sockets deliver."""
    g, data = graph(tmp_path, CHAIN)
    kw = dict(sim_time_s=0.3, trace=True, seed=5, record=("m/out",))
    base, tcp, zmq = (run_graph(g, data, **kw, **extra)
                      for extra in ({}, {"tcp": "all"}, {"transport": "zmq"}))
    assert base.host_info["a"]["address"].tcp is None
    assert tcp.host_info["a"]["address"].tcp[0] == "127.0.0.1"
    assert len(base.trace) > 100 and base.trace == tcp.trace == zmq.trace
    assert base.counts == tcp.counts == zmq.counts


def test_latest_policy_drops_and_queue_depth(tmp_path):
    g, data = graph(tmp_path, """
    nodes:
      src: {kind: source, group: a, params: {rate_hz: 100, burst: 5}}
      latest: {kind: sink, group: b, inputs: {in: src/out}}
      queued: {kind: sink, group: b, inputs: {in: {from: src/out, policy: queue, depth: 3}}}
      wide: {kind: sink, group: a, inputs: {in: {from: src/out, policy: queue, depth: 100}}}
    """)
    res = run_graph(g, data, sim_time_s=0.2)
    steps = 21
    s = res.node_stats
    assert s["latest"]["inputs"]["in"] == steps and s["latest"]["drops"] == steps * 4
    assert s["queued"]["inputs"]["in"] == steps * 3 and s["queued"]["drops"] == steps * 2
    assert s["wide"]["inputs"]["in"] == steps * 5 and s["wide"]["drops"] == 0


def test_lifecycle_activate_deactivate(tmp_path):
    g, data = graph(tmp_path, """
    nodes:
      src: {kind: source, group: a}
      sink: {kind: sink, group: b, autostart: false, inputs: {in: src/out}}
    """)
    seen = []

    def setup(driver):
        driver.run_lockstep(lambda d: False, 0.1)  # inactive: nothing delivered
        seen.append(driver.counts.get("sink/seen", 0))
        driver.lifecycle("sink", "activate")
        driver.run_lockstep(lambda d: False, 0.2)
        seen.append(driver.counts.get("sink/seen", 0))
        driver.lifecycle("sink", "deactivate")

    res = run_graph(g, data, sim_time_s=0.3, setup=setup, record=("sink/seen",))
    assert seen[0] == 0
    # activation hands over the latest message kept while inactive, then one per step
    assert seen[1] == 11
    assert res.counts["sink/seen"] == seen[1]
    assert res.node_stats["sink"]["lifecycle"] == "inactive"


def test_large_frames_travel_by_shared_memory(tmp_path):
    g, data = graph(tmp_path, """
    nodes:
      cam: {kind: source, group: a, params: {rate_hz: 30, frame_shape: [720, 1280, 3]}}
      r1: {kind: relay, group: b, inputs: {in: cam/out}}
      r2: {kind: relay, group: c, inputs: {in: r1/out}}
    """)
    res = run_graph(g, data, sim_time_s=0.5, record=("r2/out",))
    frame = res.latest["r2/out"].left
    assert frame.shape == (720, 1280, 3)
    assert not frame.flags.writeable  # a view of the publisher's shared memory, not a copy
    assert res.counts["r2/out"] == 16
    assert int(frame[0, 0, 0]) == 16


def test_a_frame_for_a_host_on_another_machine_goes_inline(tmp_path):
    """Shared memory does not cross machines: a host on another Ray node gets the frame's bytes
    (the same pickle anywhere), a host on this node only the handle."""
    import pickle

    from fsactors.messages import StereoFrame
    from fsactors.runtime.runs import cleanup_run, make_run
    from fsactors.runtime.host import NodeHost
    from fsactors.dataplane import PeerAddress, machine_id

    g, _ = graph(tmp_path, """
    nodes:
      cam: {kind: source, group: a, params: {rate_hz: 30, frame_shape: [720, 1280, 3]}}
      r1: {kind: relay, group: b, inputs: {in: cam/out}}
      r2: {kind: relay, group: c, inputs: {in: cam/out}}
    """)
    run = make_run(g)
    host = NodeHost(g, "a", run)
    try:
        host.configure()
        host.set_peers({"b": PeerAddress("the-in-car-pc"), "c": PeerAddress(machine_id())})
        frame = np.full((720, 1280, 3), 7, np.uint8)
        host.publish("cam/out", StereoFrame(stamp=0.1, left=frame), 3)
        far, near = (host.to_hosts[h][3] for h in ("b", "c"))
        assert int(pickle.loads(far).left[5, 5, 1]) == 7 and len(far) > frame.nbytes
        assert len(near) < 10_000 and host.codec.loads_checked(near)[1] is False  # a handle
    finally:
        host.shutdown()
        cleanup_run(run)


def test_driver_gets_every_topic_and_heartbeats_at_10_hz_when_recording(tmp_path):
    import collections

    from fsactors.runtime.driver import Driver
    from fsactors.runtime.runs import cleanup_run, make_run

    g, data = graph(tmp_path, CHAIN)
    run = make_run(g, record="all")
    seen: collections.Counter = collections.Counter()
    driver = Driver(g, data, run, on_message=lambda topic, step, msg: seen.update([topic]))
    try:
        driver.start()
        driver.run_lockstep(lambda d: False, 1.0)
    finally:
        driver.shutdown()
        cleanup_run(run)
    assert seen["src/out"] == seen["r1/out"] == seen["m/out"] == driver.counts["src/out"] >= 99
    beats = [seen[f"{n}/heartbeat"] for n in ("src", "r1", "r2", "m", "sink")]
    assert all(10 <= b <= 13 for b in beats), beats  # 10 Hz, and each lifecycle change


def test_codec_pickles_plainly_unless_a_frame_goes_by_shared_memory():
    import pickle

    import numpy as np

    from fsactors import messages as m
    from fsactors.dataplane import Codec

    tx, rx = Codec(shm_prefix="fsatestcodec"), Codec()
    try:
        small = m.VehicleState(stamp=1.0, x=2.0, cov=np.eye(4))
        data = tx.dumps(small)
        assert m.digest(pickle.loads(data)) == m.digest(small)  # plain: readable anywhere
        got, plain = rx.loads_checked(data)
        assert plain and m.digest(got) == m.digest(small)
        frame = m.StereoFrame(stamp=2.0, left=np.full((720, 1280, 3), 7, np.uint8))
        data = tx.dumps(frame)
        assert len(data) < 10_000  # the image stayed in shared memory
        got, plain = rx.loads_checked(data)
        assert not plain and int(got.left[5, 5, 2]) == 7 and not got.left.flags.writeable
        # re-published, the view keeps its segment: the same handle, no second copy
        assert tx.dumps_checked(got) == (data, False)
        assert frame.left.flags.writeable  # the sender's own array was not touched
        with pytest.raises(pickle.UnpicklingError, match="truncated"):
            rx.loads_checked(data[:3])
    finally:
        rx.close()
        tx.close()


def test_crash_is_detected_and_others_continue(tmp_path):
    g, data = graph(tmp_path, CHAIN)
    res = run_graph(g, data, sim_time_s=0.5, faults=(Fault("r2", "crash", 0.2),),
                    record=("m/out",))
    events = [(e.group, e.what) for e in res.stats.events]
    assert ("b", "died") in events
    assert res.stats.steps == 51  # simulated time went on without the dead host
    assert res.counts["m/out"] == 20  # steps 0..19; then m's trigger input falls silent
    # the dead host's nodes keep their last stats, marked; the others' are the final ones
    assert set(res.node_stats) == {"src", "r1", "r2", "m", "sink"}
    assert {n for n, s in res.node_stats.items() if not s["host_alive"]} == {"r2", "sink"}
    assert res.node_stats["r2"]["inputs"]["in"] <= 20 < res.node_stats["r1"]["inputs"]["in"]


def test_hang_is_detected_by_timeout(tmp_path):
    g, data = graph(tmp_path, CHAIN)
    from fsactors.runtime import driver as drv
    from fsactors.runtime import runs

    run = runs.make_run(g, faults=(Fault("m", "hang", 0.1),))
    d = drv.Driver(g, data, run, hang_timeout_s=1.0)
    try:
        d.start()
        d.run_lockstep(lambda _: False, 0.3)
    finally:
        d.shutdown()
        runs.cleanup_run(run)
    assert [(e.group, e.what) for e in d.stats.events] == [("c", "hung")]
    assert d.stats.steps == 31


def test_wall_clock_delivers_on_arrival(tmp_path):
    g, data = graph(tmp_path, CHAIN.replace("mode: lockstep", "mode: wall"))
    res = run_graph(g, data, sim_time_s=1.5, record=("m/out", "sink/seen"))
    # 100 Hz for ~1.5 s of wall time; the VM may stall a few ticks, nothing is lost downstream
    assert 100 <= res.counts["m/out"] <= 160
    # every message arrives (the last one may still be in flight when the run is stopped)
    assert res.counts["m/out"] - 1 <= res.counts["sink/seen"] <= res.counts["m/out"]
    assert res.node_stats["r2"]["inputs"]["in"] >= res.counts["m/out"]


def test_ray_listens_on_loopback_with_token_auth(ray_cluster):
    """The cluster's nodes are on loopback and Ray itself checks the run's token: it accepts
    the one in the run's token file and refuses another (tests/test_loopback.py checks the
    sockets of a real run, without this suite's environment)."""
    import os

    from ray._private.authentication.authentication_utils import (is_token_auth_enabled,
                                                                  validate_request_token)

    nodes = ray_cluster.nodes()
    assert {n["NodeManagerAddress"] for n in nodes} == {"127.0.0.1"}
    assert is_token_auth_enabled()
    token = open(os.environ["RAY_AUTH_TOKEN_PATH"]).read().strip()
    assert validate_request_token(f"Bearer {token}")
    assert not validate_request_token(f"Bearer {'0' * len(token)}")


def test_a_host_builds_no_heartbeats_when_nobody_takes_them(tmp_path):
    """No supervisor in the graph and nothing recorded: no heartbeat is built (nor, in wall
    mode, woken up for); with the driver recording, every node's is."""
    from fsactors.runtime.runs import cleanup_run, make_run
    from fsactors.runtime.host import NodeHost

    g, _ = graph(tmp_path, CHAIN)
    for record, built in (((), 0), ("all", len(g.groups["a"]))):
        run = make_run(g, record=record)
        host = NodeHost(g, "a", run)
        host.configure()
        try:
            assert host.wants_heartbeats() == bool(built)
            host.publish_heartbeats(0, 0.0)
        finally:
            host.shutdown()
            cleanup_run(run)
        assert sum(s.hb_seq for s in host.slots) == built  # each built one counts its seq


def test_processing_percentiles_match_numpy():
    from fsactors.runtime.slot import percentiles

    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 256):
        v = list(rng.exponential(2.0, n))
        assert np.allclose(percentiles(v, (0.5, 0.99)), np.percentile(v, [50, 99]), rtol=1e-12)
