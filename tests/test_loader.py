"""The one mission loader (fsactors.graph.loader): validate, start and explain build the same
graph; --set overrides with the graph's validation; own config folders on the search path."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from fsactors.app.mission_run import RunOptions
from fsactors.app.preflight import start_problems, validate_problems
from fsactors.cli import app
from fsactors.configs import ENV_VAR, PACKAGE_DIR, add_config_dir, config_names
from fsactors.graph.loader import GraphRequest, build_graph, explain, list_missions, mission_path
from fsactors.graph.spec import ConfigError
from fsactors.graph.yaml_io import load_layered
from fsactors.missions import NAMES
from fsactors.vehicle import load_vehicle


@pytest.fixture(autouse=True)
def _no_user_dirs(monkeypatch):
    """Each test starts with the package's configs only (the CLI's --config-dir edits the env)."""
    monkeypatch.delenv(ENV_VAR, raising=False)


def _everything(graph) -> dict:
    """Every node's kind, placement, health contract, wiring and validated parameters."""
    return {n: (ns.kind, ns.group, ns.critical, ns.heartbeat_timeout_s,
                {k: i.model_dump() for k, i in ns.inputs.items()}, graph.params[n].model_dump())
            for n, ns in graph.spec.nodes.items()}


@pytest.mark.parametrize("perception", ["model", "vision"])
def test_validate_and_start_build_the_same_graph_for_every_mission(perception, tmp_path):
    assert sorted(list_missions()) == sorted(NAMES)
    for m in NAMES:
        start, _ = build_graph(RunOptions(mission=m, perception=perception, out=tmp_path / m))
        assert start_problems(RunOptions(mission=m, perception=perception, out=tmp_path / m)) == []
        validated, problems = validate_problems(
            GraphRequest(mission="", graph_file=mission_path(m), perception=perception))
        assert problems == [], m
        assert _everything(validated) == _everything(start), m
        assert validated.spec.model_dump() == start.spec.model_dump(), m


def test_explain_names_the_mission_file_and_line_of_the_speed_cap():
    value, origin = explain(GraphRequest(mission="skidpad"), "planner.v_max")
    assert value == 10.0
    file, line = origin.rsplit(":", 1)
    assert Path(file) == PACKAGE_DIR / "missions" / "skidpad.yaml"
    assert "v_max: 10.0" in Path(file).read_text().splitlines()[int(line) - 1]
    assert build_graph(GraphRequest(mission="skidpad"))[0].params["planner"].v_max == value
    # each mission's cap is its own file's, as the planner gets it
    for m in ("acceleration", "trackdrive"):
        v, where = explain(GraphRequest(mission=m), "planner.v_max")
        assert where.startswith(str(mission_path(m))) and v == build_graph(
            GraphRequest(mission=m))[0].params["planner"].v_max


def test_explain_a_graph_field_the_runs_time_limit():
    value, origin = explain(GraphRequest(mission="skidpad"), "max_sim_time_s")
    assert value == 120.0 and origin == f"{PACKAGE_DIR / 'missions' / 'skidpad.yaml'}:13"
    value, origin = explain(GraphRequest(mission="skidpad"), "vehicle")
    assert value == "ads-dv" and origin.startswith(f"{PACKAGE_DIR / 'missions' / '_base.yaml'}:")


def test_explain_origins_base_default_overlay_and_set():
    _, base = explain(GraphRequest(mission="skidpad"), "ekf.heartbeat_timeout_s")
    assert base.startswith(str(PACKAGE_DIR / "missions" / "_base.yaml") + ":")
    value, default = explain(GraphRequest(mission="skidpad"), "planner.a_lat_max")
    assert "default of fsactors.actors.planner" in default and "planner.py:" in default
    _, overlay = explain(GraphRequest(mission="skidpad", perception="vision"), "mapper.max_range")
    assert "default of" in overlay  # the overlay rewires the mapper but sets no range
    _, wired = explain(GraphRequest(mission="skidpad", perception="vision"), "camera.rate_hz")
    assert wired.startswith(str(PACKAGE_DIR / "overlays" / "vision.yaml") + ":")
    v, by_set = explain(GraphRequest(mission="skidpad", sets=("planner.v_max=8",)), "planner.v_max")
    assert (v, by_set) == (8.0, "--set planner.v_max=8")
    _, by_track = explain(GraphRequest(mission="autocross", track="generated:3"), "sim.track")
    assert by_track == "--track"


def test_set_overrides_a_parameter_and_a_node_field():
    g, data = build_graph(GraphRequest(mission="skidpad", sets=(
        "planner.v_max=7.5", "ekf.critical=false", "controller.lookahead_mode=speed")))
    assert g.params["planner"].v_max == 7.5
    assert g.spec.nodes["ekf"].critical is False
    assert g.params["controller"].lookahead_mode == "speed"
    assert data["nodes"]["planner"]["params"]["v_max"] == 7.5


@pytest.mark.parametrize("text,fragment", [
    ("planner.v_max=-1", "--set planner.v_max=-1: Input should be greater than 0"),
    ("planner.v_max=fast", "--set planner.v_max=fast: Input should be a valid number"),
    ("planner.nosuch=1", "--set planner.nosuch=1: node 'planner' (kind 'planner') has no parameter 'nosuch'"),
    ("nobody.v_max=1", "--set nobody.v_max=1: no node 'nobody' in this graph"),
    ("planner=1", "--set planner=1: expected NODE.PARAM=VALUE"),
    ("planner.v_max", "--set planner.v_max: expected NODE.PARAM=VALUE"),
    ("ekf.heartbeat_timeout_s=0", "--set ekf.heartbeat_timeout_s=0: Input should be greater than 0"),
])
def test_a_bad_set_is_one_line(text, fragment):
    with pytest.raises(ConfigError) as e:
        build_graph(GraphRequest(mission="skidpad", sets=(text,)))
    assert len(e.value.problems) == 1 and e.value.problems[0].startswith(fragment), e.value.problems


def test_the_cli_explains_and_refuses_a_bad_set_in_one_line():
    runner = CliRunner()
    r = runner.invoke(app, ["explain", "skidpad", "planner.v_max"])
    assert r.exit_code == 0 and r.stdout.startswith("planner.v_max = 10.0  (") and "skidpad.yaml:" in r.stdout
    for cmd in (["start", "--mission", "skidpad"], ["validate", "skidpad"], ["explain", "skidpad", "planner.v_max"]):
        r = runner.invoke(app, [*cmd, "--set", "planner.v_max=-1"])
        assert r.exit_code == 2, cmd
        assert r.stderr.strip().splitlines() == ["error: --set planner.v_max=-1: Input should be greater than 0"], cmd
    r = runner.invoke(app, ["explain", "skidpad", "planner"])
    assert r.exit_code == 2 and r.stderr.startswith("error: planner: expected NODE.PARAM (e.g. planner.v_max)")


def test_marks_follow_overrides_and_deletes(tmp_path):
    (tmp_path / "base.yaml").write_text("nodes:\n  a:\n    kind: ekf\n    params: {rate_hz: 50}\n"
                                        "  b:\n    kind: gnss\n")
    (tmp_path / "child.yaml").write_text("extends: base.yaml\nnodes:\n  b: null\n"
                                         "  a:\n    params:\n      rate_hz: 80\n")
    lay = load_layered(tmp_path / "child.yaml")
    assert str(lay.marks[("nodes", "a", "params", "rate_hz")]) == f"{tmp_path / 'child.yaml'}:6"
    assert str(lay.marks[("nodes", "a", "kind")]) == f"{tmp_path / 'base.yaml'}:3"
    assert not any(k[:2] == ("nodes", "b") for k in lay.marks) and "b" not in lay.data["nodes"]


def test_own_config_folder_is_searched_first(tmp_path, monkeypatch):
    own = tmp_path / "own"
    (own / "missions").mkdir(parents=True)
    (own / "vehicles").mkdir()
    (own / "missions" / "night_skidpad.yaml").write_text(
        "extends: missions/skidpad.yaml\nnodes:\n  planner: {params: {v_max: 6.0}}\n")
    car = yaml.safe_load((PACKAGE_DIR / "vehicles" / "ads-dv.yaml").read_text())
    (own / "vehicles" / "ads-dv.yaml").write_text(yaml.safe_dump({**car, "mass": 300.0}))
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "elsewhere"))
    add_config_dir(own)
    assert config_names("missions")["night_skidpad"] == own / "missions" / "night_skidpad.yaml"
    assert "night_skidpad" in list_missions() and "skidpad" in list_missions()
    assert load_vehicle("ads-dv").mass == 300.0  # the user's file shadows the package's
    value, origin = explain(GraphRequest(mission="night_skidpad"), "planner.v_max")
    assert value == 6.0 and origin == f"{own / 'missions' / 'night_skidpad.yaml'}:3"
    g, _ = build_graph(GraphRequest(mission="night_skidpad"))
    assert g.spec.mission == "skidpad" and g.params["mapper"].layout_path == "tracks/skidpad.csv"


def test_the_cli_finds_missions_in_a_config_dir(tmp_path):
    (tmp_path / "missions").mkdir()
    (tmp_path / "missions" / "mine.yaml").write_text("extends: missions/acceleration.yaml\n")
    runner = CliRunner()
    r = runner.invoke(app, ["missions", "--config-dir", str(tmp_path)])
    assert r.exit_code == 0 and f"mine           {tmp_path / 'missions' / 'mine.yaml'}" in r.stdout
    r = runner.invoke(app, ["start", "--mission", "mine", "--max-time", "-1"])
    assert r.exit_code == 2 and "--mission" not in r.stderr  # a known mission now
    r = runner.invoke(app, ["start", "--mission", "nosuch"])
    assert r.exit_code == 2 and r.stderr.startswith("error: --mission: 'nosuch' is not one of")
