"""The parts of a host, each alone and without Ray: the routing tables from a graph, the
lockstep gate, the input queues, the hooks (through the in-process runner), the transport
registry, the safety chain's causes, and the package's import graph."""

from __future__ import annotations

import ast
import graphlib
import textwrap
from pathlib import Path

import pytest

from fsactors import dataplane as dp
from fsactors.causes import (EmergencyCause, GatewayEstop, NodeFailure, emergency_reason,
                             parse_emergency_reason)
from fsactors.messages import AsState, ControlCommand, Heartbeat, Lifecycle
from fsactors.graph.spec import InputSpec
from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.runtime.gate import LockstepGate
from fsactors.runtime.host import NodeHost
from fsactors.runtime.inprocess import InProcess
from fsactors.runtime.inputs import InputQueue
from fsactors.runtime.routing import Routes
from fsactors.runtime.run_info import DRIVER
from fsactors.runtime.runs import cleanup_run, make_run
from tests.test_runtime import CHAIN

PACKAGE = Path(__file__).resolve().parent.parent / "fsactors"
GRAPH = CHAIN + "  sup: {kind: supervisor, group: c}\n"  # the runtime tests' chain, supervised


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    p = tmp_path_factory.mktemp("g") / "g.yaml"
    p.write_text(textwrap.dedent(GRAPH))
    data, origin = load_merged(p)
    return validate_graph(data, p.resolve(), origin), data, p


def test_routes_say_who_gets_each_topic_and_whose_ends_each_node_waits_for(graph):
    g, _, _ = graph
    a, b, c = (Routes.build(g, grp) for grp in "abc")
    assert a.local_subs == {"src/out": [("r1", "in")]}
    assert a.remote_hosts == {"r1/out": {"b"}} and a.end_targets == {"r1": {"b"}}
    assert a.fwd_remote == {"src": set(), "r1": set()} and a.collectors == []
    assert a.hb_targets == {"c"}  # the supervisor's host collects them
    assert b.fwd_remote["r2"] == {"r1"} and b.fwd_remote["sink"] == {"m"}
    # a feedback edge within the host waits for nothing; the collector waits for every other
    # host's heartbeats of the step before
    assert c.fwd_remote["m"] == {"r2"} and c.fb_remote["m"] == set()
    assert c.collectors == ["sup"] and c.fb_remote["sup"] == {"_hb:a", "_hb:b"}
    assert c.hb_targets == set() and c.remote_hosts == {"m/out": {"b"}}
    # delivery order: the class's inputs, then the control inputs; the collector's own last
    assert [p.name for p in c.inputs["m"]] == ["a", "b", "lifecycle", "params"]
    assert [(p.name, p.control, p.feedback) for p in c.inputs["sup"]][-1] == ("heartbeat", False, True)


def test_a_lockstep_host_sends_a_peer_once_the_peer_can_run_a_node_more(tmp_path):
    """After the last producer that a prefix of the peer's nodes waits on over forward edges:
    a peer whose first node takes the host's first source hears after it, one whose first node
    takes the second source only after that; feedback inputs wait for the end of the step."""
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent("""
    clock: {mode: lockstep, step_s: 0.01}
    nodes:
      s1: {kind: source, group: a, params: {rate_hz: 100}}
      s2: {kind: source, group: a, params: {rate_hz: 100}}
      r1: {kind: relay, group: b, inputs: {in: s1/out}}
      r2: {kind: relay, group: b, inputs: {in: s2/out}}
      r3: {kind: relay, group: c, inputs: {in: s2/out}}
      r4: {kind: relay, group: c, inputs: {in: s1/out}}
      m: {kind: merge, group: c, inputs: {a: r2/out, b: {from: m/out, feedback: true}}}
      back: {kind: relay, group: a, inputs: {in: {from: m/out, feedback: true}}}
    """))
    data, origin = load_merged(p)
    g = validate_graph(data, p.resolve(), origin)
    assert g.groups["a"] == ["back", "s1", "s2"] and g.groups["c"] == ["r3", "r4", "m"]
    a, b, c = (Routes.build(g, grp).flush_after for grp in "abc")
    assert a == {"s1": ("b",), "s2": ("b", "c")}
    assert b == {"r2": ("c",)}
    assert c == {}  # back takes m over a feedback edge: the end of the step's batch

    class Sent:  # the host's outlets, recording what goes where
        def __init__(self):
            self.to: list[tuple[str, bytes, int]] = []

        def send(self, host, parts):
            self.to.append((host, parts[0], len(parts)))

        def retry_in_ms(self):
            return None

        def flush(self):
            pass

        def close(self):
            pass

    run = make_run(g, record=("s1/out",))
    host = NodeHost(g, "a", run)
    try:
        host.configure()
        host.out.close()
        host.out = sent = Sent()
        host.ticks.extend([(0, 0.0), (1, 0.01)])
        # s1 lets b run r1, s2 lets b run r2 and c run r3 and r4; the driver's s1/out waits
        # for the steps done, which go every done_every steps while ticks are left
        host.do_step(*host.ticks.popleft())
        assert [(h, k) for h, k, _ in sent.to] == [("b", b"R"), ("b", b"R"), ("c", b"R")]
        sent.to.clear()
        host.gate.end("m", 0)  # what back waits for (feedback: step 0 for step 1)
        host.do_step(*host.ticks.popleft())  # no tick left: steps done to the driver at once
        assert [(h, k) for h, k, _ in sent.to] == [("b", b"R"), ("b", b"R"), ("c", b"R"),
                                                   (DRIVER, b"K")]
        assert sent.to[-1][2] == 3 + 3 * 2  # with the two steps' s1/out (topic, step, payload)
    finally:
        host.shutdown()
        cleanup_run(run)


def test_routes_send_the_driver_what_it_records(graph):
    g, _, _ = graph
    every = Routes.build(g, "a", record="all")
    assert every.remote_hosts == {"src/out": {DRIVER}, "r1/out": {"b", DRIVER}}
    assert DRIVER in every.hb_targets
    some = Routes.build(g, "a", record=("src/out",), driver_topics={"r1/out"})
    assert some.remote_hosts == {"src/out": {DRIVER}, "r1/out": {"b", DRIVER}}
    assert DRIVER not in some.hb_targets
    assert DRIVER in Routes.build(g, "a", heartbeats_to_driver=True).hb_targets


def test_the_gate_opens_on_ends_dead_hosts_and_steps_before_a_host_joined(graph):
    g, _, _ = graph
    gate = LockstepGate(g.group_of)
    assert not gate.ready({"r2"}, set(), 0)
    gate.end("r2", 0)
    assert gate.ready({"r2"}, set(), 0) and not gate.ready({"r2"}, set(), 1)
    gate.end("r2", -5)  # a late END never moves it back
    assert gate.ended["r2"] == 0
    assert gate.ready(set(), {"r2"}, 1) and not gate.ready(set(), {"r2"}, 2)  # feedback: k - 1
    assert not gate.ready(set(), {"_hb:a"}, 1)
    gate.dead("a")
    assert gate.ready(set(), {"_hb:a"}, 1) and gate.ready({"src", "r1"}, set(), 7)
    gate.alive("b", 10, ["r2", "sink"])  # a new incarnation of b from step 10
    assert "r2" not in gate.ended and gate.ready({"r2"}, set(), 9) and not gate.ready({"r2"}, set(), 10)
    gate.first_step = 20  # this host joined at 20: nothing before counts
    assert gate.ready({"r2"}, set(), 19)


def _cmd(t: float) -> ControlCommand:
    return ControlCommand(stamp=t, steer=t)


class Drops:
    drops = 0


def test_an_input_takes_the_steps_it_may_and_thins_by_its_policy():
    d = Drops()
    latest = InputQueue("in", InputSpec.model_validate({"from": "p/out"}))
    for step in (0, 0, 1, 2):
        latest.push((step, _cmd(step)), d)
    assert [m.stamp for m in latest.take(1, d)] == [1.0] and d.drops == 2  # newest of 0..1
    assert [m.stamp for m in latest.take(None, d)] == [2.0]  # wall mode: everything
    queue = InputQueue("in", InputSpec.model_validate({"from": "p/out", "policy": "queue", "depth": 2}))
    for step in range(4):
        queue.push((step, _cmd(step)), d)
    assert [m.stamp for m in queue.take(3, d)] == [2.0, 3.0] and d.drops == 4
    control = InputQueue("lifecycle", None, control=True)
    for step in range(3):
        control.push((step, _cmd(step)), d)
    assert len(control.take(2, d)) == 3 and d.drops == 4  # control inputs are never thinned


def test_heartbeats_are_taken_by_step_then_node_whoever_answered_first():
    d = Drops()
    hb = InputQueue("heartbeat", None, feedback=True)
    beat = lambda node, t: Heartbeat(stamp=t, node=node, lifecycle=Lifecycle.ACTIVE)  # noqa: E731
    for step, node in ((1, "b"), (0, "z"), (1, "a"), (2, "a"), (0, "y")):
        hb.push((step, beat(node, step)), d)
    assert [(m.stamp, m.node) for m in hb.take(1, d)] == [(0, "y"), (0, "z"), (1, "a"), (1, "b")]
    assert [m.node for m in hb.take(2, d)] == ["a"] and d.drops == 0


def test_a_full_input_drops_its_oldest():
    d = Drops()
    q = InputQueue("in", InputSpec.model_validate({"from": "p/out", "policy": "queue", "depth": 1}))
    q.cap = 3
    for step in range(5):
        q.push((step, _cmd(step)), d)
    assert [s for s, _ in q.buf] == [2, 3, 4] and d.drops == 2


def test_hooks_see_every_publication_and_every_step(graph):
    _, data, p = graph
    seen, steps = [], []
    run = InProcess(data, p, on_message=lambda topic, msg: seen.append(topic), trace=True)
    try:
        run.host.hooks.on_step_done.append(lambda step, t, info: steps.append((step, len(info["trace"]))))
        run.run_for(0.05)
    finally:
        run.close()
    assert [s for s, _ in steps] == list(range(6)) and sum(n for _, n in steps) == len(seen)
    assert {"src/out", "r1/out", "r2/out", "m/out", "sup/health"} <= set(seen)


class _NullInbox:
    def __init__(self, ipc_dir, host, token=b""):
        self.where = (str(ipc_dir), host, token)


def test_transports_are_found_by_name(tmp_path):
    assert {"sockets", "zmq"} <= set(dp.transports()) and dp.available("zmq")
    for kind in filter(dp.available, ("sockets", "zmq")):  # both give the one interface
        inbox, out = dp.open_inbox(kind, tmp_path, kind), dp.open_outlets(kind, tmp_path)
        try:
            assert isinstance(inbox, dp.Inbox) and isinstance(out, dp.Outlets)
        finally:
            out.close()
            inbox.close()
    dp.register_transport("null", dp.Transport(f"{__name__}:_NullInbox", f"{__name__}:_NullInbox"))
    try:
        assert dp.open_inbox("null", "/x", "h", b"t").where == ("/x", "h", b"t")
    finally:
        dp.registry._registered.pop("null")  # noqa: SLF001 - leave the registry as it was
    with pytest.raises(ValueError, match="unknown transport 'pigeon'"):
        dp.open_inbox("pigeon", "/x", "h")


def test_causes_build_the_texts_and_are_found_from_them():
    assert NodeFailure.MISSED_HEARTBEAT.text("(120 ms)") == "missed heartbeat (120 ms)"
    assert NodeFailure.STALE_INPUT.text("path,state") == "stale input path,state"
    assert NodeFailure.NAN_OUTPUT.text("") == "NaN output: "
    assert NodeFailure.of("stale input path") is NodeFailure.STALE_INPUT
    assert NodeFailure.of("no heartbeat") is NodeFailure.NO_HEARTBEAT and NodeFailure.of("nope") is None
    assert EmergencyCause.vcu_mismatch(AsState.READY) == "vcu_mismatch:READY"
    assert EmergencyCause.of("vcu_mismatch:READY") is EmergencyCause.VCU_MISMATCH
    assert [c for c in EmergencyCause if c.ai_side] == [EmergencyCause.CRITICAL_FAILURE,
                                                        EmergencyCause.VCU_MISMATCH]
    assert GatewayEstop.of("frame not encodable: boom") is GatewayEstop.NOT_ENCODABLE
    text = emergency_reason("critical_failure", ("ekf: missed heartbeat (130 ms)",
                                                 "planner: stale input state"))
    assert text == "critical_failure: ekf: missed heartbeat (130 ms); planner: stale input state"
    assert parse_emergency_reason(text) == (EmergencyCause.CRITICAL_FAILURE, (
        ("ekf", NodeFailure.MISSED_HEARTBEAT), ("planner", NodeFailure.STALE_INPUT)))
    assert parse_emergency_reason("vcu_mismatch:DRIVING") == (EmergencyCause.VCU_MISMATCH, ())


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The fsactors modules ``path`` imports anywhere (lazy imports too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
    return out & modules


def test_no_module_of_the_package_imports_itself_back():
    files = {".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__"): p
             for p in PACKAGE.rglob("*.py")}
    deps = {m: _imports(p, set(files)) - {m} for m, p in files.items()}
    try:
        graphlib.TopologicalSorter(deps).prepare()
    except graphlib.CycleError as e:
        pytest.fail(f"import cycle: {' -> '.join(e.args[1])}")
