"""Node kinds from outside fsactors: ``package.module:Class``, the ``fsactors.nodes`` entry
points, ``register_node``; what a kind that names no usable class says; ``fsactors nodes``; an
outside node on Ray, validated, activated, watched, crashed, restarted and recorded as the
project's own are; and track readers from the ``fsactors.track_formats`` entry points."""

from __future__ import annotations

import importlib
import sys
import textwrap

import pytest
from typer.testing import CliRunner

from fsactors.actors import (ENTRY_POINT_GROUP, NodeKindError, node_class, node_kinds,
                             register_node)
from fsactors.actors.testing import SinkNode
from fsactors.graph.spec import ConfigError
from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.sim.track_formats import READER_GROUP, TrackFormatError, load_track

OUTSIDE = "tests.helpers.outside_node:Scale"


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    """An installed distribution ``fake-nodes`` (a dist-info on sys.path) whose entry points
    name a good node, a module that fails on import and a target that is no class path."""
    (tmp_path / "fake_nodes.py").write_text(textwrap.dedent("""
        from fsactors.actors.testing import RelayNode

        class Echo(RelayNode):
            kind = "echo"
        """))
    (tmp_path / "broken_nodes.py").write_text("raise RuntimeError('needs a GPU')\n")
    (tmp_path / "fake_tracks.py").write_text(textwrap.dedent("""
        from fsactors.sim.tracks import skidpad

        def read(path, kind):
            if path.read_text() != "skidpad":
                raise KeyError(path.read_text())
            return skidpad(name=f"{kind} from {path.name}")

        def not_a_track(path, kind):
            return "skidpad"
        """))
    dist = tmp_path / "fake_nodes-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-nodes\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\necho = fake_nodes:Echo\nbroken = broken_nodes:Node\n"
        "malformed = fake_nodes\n"
        f"[{READER_GROUP}]\ntrk = fake_tracks:read\nstr = fake_tracks:not_a_track\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    yield
    for mod in ("fake_nodes", "broken_nodes", "fake_tracks"):
        sys.modules.pop(mod, None)


def _validate(tmp_path, nodes: str):
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(nodes))
    data, origin = load_merged(p)
    return validate_graph(data, p.resolve(), origin)


def test_a_kind_is_a_builtin_a_class_path_or_an_entry_point(plugins):
    assert node_class("sink") is SinkNode
    assert node_class("fsactors.actors.testing:SinkNode") is SinkNode
    assert node_class("echo").__module__ == "fake_nodes"
    kinds = node_kinds()
    assert kinds["echo"] == "fake_nodes:Echo" and kinds["planner"].endswith(":PlannerNode")
    assert list(kinds) == sorted(kinds)


@pytest.mark.parametrize("kind,why", [
    ("nosuch", "unknown node kind 'nosuch' (known: "),
    ("nosuch_module:Node", "no module 'nosuch_module'"),
    ("fsactors.actors.testing:Nothing", "module 'fsactors.actors.testing' has no 'Nothing'"),
    ("fsactors.messages:Path", "fsactors.messages:Path is not a subclass of fsactors.actors.Node"),
    ("fsactors.actors.testing:SourceParams", "is not a subclass of fsactors.actors.Node"),
    ("a:b:c", "target 'a:b:c' is not 'module:Class'"),
    ("broken", "importing 'broken_nodes' failed: RuntimeError: needs a GPU"),
    ("malformed", "target 'fake_nodes' is not 'module:Class'"),
])
def test_a_kind_that_names_no_node_class_is_one_line_saying_why(plugins, tmp_path, kind, why):
    with pytest.raises(ConfigError) as e:
        _validate(tmp_path, f"nodes: {{a: {{kind: '{kind}'}}, b: {{kind: sink, inputs: {{in: a/out}}}}}}")
    [line] = e.value.problems  # b's input from the unusable node is not a second problem
    assert f"node 'a': field 'kind': " in line and why in line, line
    assert "\n" not in line


def test_an_outside_nodes_ports_and_parameters_are_validated_as_ours(tmp_path):
    with pytest.raises(ConfigError) as e:
        _validate(tmp_path, f"""
        nodes:
          src: {{kind: source}}
          x: {{kind: '{OUTSIDE}', params: {{gain: -1, offset: 1}}, inputs: {{in: src/out, extra: src/out}}}}
          y: {{kind: sink, inputs: {{in: x/nothing}}}}
        """)
    assert sorted(e.value.problems) == sorted([
        f"{tmp_path / 'g.yaml'}: node 'x': field 'params.gain': Input should be greater than 0",
        f"{tmp_path / 'g.yaml'}: node 'x': field 'params.offset': Extra inputs are not permitted",
        f"{tmp_path / 'g.yaml'}: node 'x': field 'inputs.extra': unknown input (kind '{OUTSIDE}' has: in)",
        f"{tmp_path / 'g.yaml'}: node 'y': field 'inputs.in': node 'x' has no output 'nothing' (has: out)",
    ])


def test_register_node_names_a_class_in_this_process():
    from fsactors.actors import _registered  # noqa: PLC2701 - undo the registration below

    register_node("test_scale", OUTSIDE)
    try:
        register_node("test_scale", OUTSIDE)  # again, the same: fine
        assert node_class("test_scale").__name__ == "Scale"
        assert node_kinds()["test_scale"] == OUTSIDE
        with pytest.raises(ValueError, match="already registered"):
            register_node("test_scale", SinkNode)
        with pytest.raises(ValueError, match="is built in"):
            register_node("planner", OUTSIDE)
        with pytest.raises(ValueError, match="not a Node subclass"):
            register_node("test_str", str)
        with pytest.raises(ValueError, match="not a name"):
            register_node("a:b", OUTSIDE)
    finally:
        _registered.pop("test_scale", None)


def test_fsactors_nodes_lists_every_kind_and_shows_one_in_detail(plugins):
    from fsactors.cli import app

    runner = CliRunner()
    listing = runner.invoke(app, ["nodes"], env={"COLUMNS": "200"})
    assert listing.exit_code == 0, listing.output
    rows = {line.split("│")[1].strip(): line for line in listing.output.splitlines()
            if line.startswith("│") and line.split("│")[1].strip()}
    assert {"planner", "echo", "broken", "pose_source"} <= set(rows)
    assert "fake_nodes:Echo" in rows["echo"]
    assert "node kind 'broken': importing" in rows["broken"] and "RuntimeError" in listing.output
    one = runner.invoke(app, ["nodes", "pose_source"], env={"COLUMNS": "200"})
    assert one.exit_code == 0, one.output
    assert "VehicleState" in one.output and "fsactors.actors.testing:PoseSourceNode" in one.output
    [v] = [line for line in one.output.splitlines() if line.startswith("│ v ")]
    assert [c.strip() for c in v.split("│")[1:5]] == ["v", "float", "0.0", ">= 0.0, <= 50.0"]
    bad = runner.invoke(app, ["nodes", "nosuch_module:Node"])
    assert bad.exit_code == 2 and bad.output.strip() == \
        "error: node kind 'nosuch_module:Node': no module 'nosuch_module'"


def test_an_installed_package_reads_track_files_by_their_extension(plugins, tmp_path):
    (tmp_path / "a.trk").write_text("skidpad")
    assert load_track(tmp_path / "a.trk").name == "custom from a.trk"
    assert load_track(tmp_path / "a.trk", kind="skidpad").name == "skidpad from a.trk"
    (tmp_path / "b.trk").write_text("oval")
    with pytest.raises(TrackFormatError, match=r"b.trk: the 'trk' track reader "
                                               r"fake_tracks:read failed: KeyError: 'oval'"):
        load_track(tmp_path / "b.trk")
    (tmp_path / "c.str").write_text("skidpad")
    with pytest.raises(TrackFormatError, match="returned str, not a Track"):
        load_track(tmp_path / "c.str")
    (tmp_path / "d.txt").write_text("skidpad")
    with pytest.raises(TrackFormatError, match=r"unknown extension '.txt' \(expected one of "
                                               r"csv, yaml, yml, str, trk\)"):
        load_track(tmp_path / "d.txt")


@pytest.mark.usefixtures("ray_cluster")
def test_an_outside_node_on_ray_is_activated_watched_crashed_restarted_and_recorded(tmp_path):
    from fsactors.recording.recorder import Recorder
    from fsactors.recording.replay_io import read_raw
    from fsactors.runtime.driver import Driver
    from fsactors.runtime.faults import Fault
    from fsactors.runtime.runs import cleanup_run, make_run

    g = _validate(tmp_path, f"""
    clock: {{mode: lockstep, step_s: 0.01}}
    nodes:
      src: {{kind: source, group: a, params: {{rate_hz: 100}}}}
      x: {{kind: '{OUTSIDE}', group: b, autostart: false, critical: false, params: {{gain: 2.0}},
          inputs: {{in: src/out}}}}
      sup: {{kind: supervisor, group: a, params: {{startup_grace_s: 0.05}}}}
    """)
    data = load_merged(tmp_path / "g.yaml")[0]
    run = make_run(g, record_mcap=True, faults=(Fault.parse("x:crash@0.3"),))
    rec = Recorder(tmp_path / "run.mcap")
    driver = Driver(g, data, run, on_records=rec.append, on_drained=rec.on_drained,
                    restart_policy=lambda group, t: True)
    try:
        driver.start()
        driver.run_lockstep(lambda d: False, 0.1)
        driver.lifecycle("x", "activate")
        driver.run_lockstep(lambda d: False, 0.5)  # crashes at 0.3, restarted (inactive)
        driver.lifecycle("x", "activate")
        driver.run_lockstep(lambda d: False, 0.7)
    finally:
        driver.shutdown()
        cleanup_run(run)
        rec.close()
    assert [(e.group, e.what) for e in driver.stats.events] == [("b", "died"), ("b", "restarted")]
    records = list(read_raw(tmp_path / "run.mcap"))
    out = [(t, m.steer) for topic, t, m in records if topic == "x/out"]
    sent = {m.steer for topic, _, m in records if topic == "src/out"}  # the counter 1, 2, ...
    assert all(steer / 2.0 in sent for _, steer in out)  # its parameter, its outputs recorded
    times = [t for t, _ in out]
    assert min(times) > 0.1 - 1e-9 and any(t < 0.3 for t in times)  # activated at 0.1 s
    assert not any(0.3 <= t < 0.5 for t in times) and any(t > 0.5 for t in times)  # crash, back
    beats = [m for topic, _, m in records if topic == "x/heartbeat"]
    assert any(dict(b.extra).get("scaled", 0) > 10 for b in beats)  # its own health fields
    assert {b.lifecycle.value for b in beats} >= {"inactive", "active"}
    health = [m for topic, _, m in records if topic == "sup/health"]
    assert any(("x", "fail") in h.nodes for h in health)  # the supervisor saw it die
    assert ("x", "ok") in health[-1].nodes and not health[-1].critical
