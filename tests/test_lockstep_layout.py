"""Lockstep on Ray, without Ray: which groups share a host (fsactors.runtime.layout), the graph
those hosts run, and when the driver hands on what the hosts reported."""

from __future__ import annotations

import pickle
import textwrap

import pytest

from fsactors import dataplane as dp
from fsactors.app.mission_run import RunOptions
from fsactors.graph.loader import build_graph
from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.runtime.faults import Fault
from fsactors.runtime.layout import cycles, group_edges, hosted_data, loop_hosts
from fsactors.runtime.runs import cleanup_run, make_run
from tests.test_runtime import CHAIN

LOOP = "core+gateway+master+sim"


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    p = tmp_path_factory.mktemp("g") / "g.yaml"
    p.write_text(textwrap.dedent(CHAIN) + textwrap.dedent("""
        groups:
          b: {max_restarts: 2}
          c: {resources: {onboard: 2}, max_restarts: 5}
        """))
    data, origin = load_merged(p)
    return validate_graph(data, p.resolve(), origin), data


@pytest.fixture(scope="module")
def skidpad():
    return build_graph(RunOptions(mission="skidpad"))


def test_the_groups_of_a_cycle_share_a_host_the_others_keep_theirs(chain):
    g, _ = chain
    # a feeds b; b's r2 feeds c's m, whose output b's sink takes: b and c wait on each other
    assert group_edges(g) == {"a": {"b"}, "b": {"c"}, "c": {"b"}}
    assert loop_hosts(g) == {"a": ("a",), "b+c": ("b", "c")}


def test_the_hosted_graph_has_the_merged_groups_nodes_in_order_and_their_needs(chain):
    g, data = chain
    h = validate_graph(hosted_data(data, g, loop_hosts(g)), g.path)
    assert h.groups == {"a": ["src", "r1"], "b+c": ["r2", "m", "sink"]}
    assert h.order == g.order
    spec = h.spec.groups["b+c"]
    assert spec.resources == {"onboard": 2} and spec.max_restarts == 2
    assert "b" not in h.spec.groups and "c" not in h.spec.groups
    assert data["nodes"]["r2"]["group"] == "b"  # the caller's data is left as it was


def test_the_simulated_car_is_one_loop(skidpad):
    g, _ = skidpad
    assert cycles(group_edges(g)) == [["sim", "master", "core", "gateway"]]
    assert loop_hosts(g) == {LOOP: ("sim", "master", "core", "gateway")}


def test_groups_that_cannot_share_a_ray_node_stay_apart_those_that_ask_alike_merge(skidpad):
    g, _ = skidpad
    # two computers: no node has both incar and onboard
    hosts = loop_hosts(g, fits=lambda res: len(res) < 2)
    assert hosts == {"core+master+sim": ("sim", "master", "core"), "gateway": ("gateway",)}


def test_a_process_fault_keeps_its_group_alone_a_nan_does_not(skidpad):
    g, _ = skidpad
    assert loop_hosts(g, [Fault("ekf", "crash", 1.0)]) == {
        "gateway+master+sim": ("sim", "master", "gateway"), "core": ("core",)}
    assert loop_hosts(g, [Fault("can_gateway", "hang", 1.0)])["gateway"] == ("gateway",)
    assert loop_hosts(g, [Fault("ekf", "nan", 1.0)]) == loop_hosts(g)


def test_the_driver_hands_on_a_steps_messages_once_the_step_is_complete(chain):
    """Whatever the hosts batch with DONE, ``on_message`` sees step k's messages (host by host
    in name order) when k is complete, and nothing of later steps."""
    from fsactors.messages import Heartbeat
    from fsactors.runtime.driver import Driver

    g, data = chain
    run = make_run(g)
    seen: list[tuple[str, int]] = []
    d = Driver(g, data, run, on_message=lambda topic, step, msg: seen.append((topic, step)))
    d.out = dp.open_outlets(run.transport, run.ipc_dir, run.token.encode())
    try:
        def done(host: str, steps: list[int], topic: str) -> list[bytes]:
            frames = [f for k in steps for f in (topic.encode(), dp.pack_step(k),
                                                 d.codec.dumps(Heartbeat(stamp=k * 0.01, node=topic)))]
            return [b"K", host.encode(), pickle.dumps([(k, {}) for k in steps]), *frames]

        d._dispatch(done("c", [0, 1], "m/out"))
        d._dispatch(done("a", [0], "r1/out"))
        assert seen == []
        d.step_once()  # (no hosts: complete at once)
        assert seen == [("r1/out", 0), ("m/out", 0)]
        d.step_once()
        assert seen[2:] == [("m/out", 1)]
    finally:
        d.out.close()
        d.inbox.close()
        cleanup_run(run)


def test_a_mission_run_names_an_unknown_hosts_layout_in_one_line(tmp_path):
    from fsactors.app.mission_run import RunError, run_mission

    with pytest.raises(RunError, match="lockstep_hosts: must be one of loop, groups, not 'one'"):
        run_mission(RunOptions(mission="skidpad", lockstep_hosts="one", out=tmp_path / "run"))
    assert not (tmp_path / "run").exists()
