"""The tutorial's example package (examples/my_planner), installed as a user would install it:
its planner drives the skidpad in simulation (one run, in one process) through
``kind: my_planner.node:MyPlanner``; its entry point resolves to the same class; its own tests
(the node on a local Ray cluster) pass."""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fsactors.messages import AsState
from fsactors.sim.tracks import point_in_polygon, skidpad

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "my_planner"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The example installed into a folder of its own, which is then on ``sys.path`` (as a
    venv's site-packages is): importlib.metadata sees its entry point."""
    tmp = tmp_path_factory.mktemp("my_planner")
    src, site = tmp / "src", tmp / "site"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(site), str(src)], check=True, capture_output=True, timeout=300)
    sys.path.insert(0, str(site))
    importlib.invalidate_caches()
    yield site, src
    sys.path.remove(str(site))
    for mod in [m for m in sys.modules if m == "my_planner" or m.startswith("my_planner.")]:
        del sys.modules[mod]


def _build(graph: str):
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph

    return build_graph(RunOptions(mission="skidpad", graph_file=EXAMPLE / "graphs" / graph, seed=1))


def test_the_entry_point_name_resolves_to_the_installed_class(installed):
    from typer.testing import CliRunner

    from fsactors.actors import node_class, node_kinds
    from fsactors.cli import app

    site, _ = installed
    cls = node_class("my_planner")
    assert cls is node_class("my_planner.node:MyPlanner")
    assert Path(sys.modules[cls.__module__].__file__).is_relative_to(site)
    assert node_kinds()["my_planner"] == "my_planner.node:MyPlanner"
    by_name, _ = _build("skidpad_entry_point.yaml")
    by_path, _ = _build("skidpad.yaml")
    assert by_name.node_class("planner") is by_path.node_class("planner") is cls
    assert by_name.params == by_path.params  # the same graph, the mission's v_max in both
    assert by_name.params["planner"].v_max == 10.0
    out = CliRunner().invoke(app, ["nodes", "my_planner"], env={"COLUMNS": "200"})
    assert out.exit_code == 0 and "cruise_speed" in out.output and "MyPlanner" in out.output


def test_my_planner_drives_the_skidpad(installed):
    from fsactors.runtime.inprocess import InProcess

    g, data = _build("skidpad.yaml")
    latest: dict = {}
    run = InProcess(data, g.path, on_message=lambda topic, msg: latest.__setitem__(topic, msg),
                    seed=1)
    try:
        assert type(run.nodes["planner"]).__name__ == "MyPlanner"
        run.run_for(90.0, until=lambda r: getattr(latest.get("master/as_status"), "state", None)
                    in (AsState.FINISHED, AsState.EMERGENCY))
    finally:
        run.close()
    assert latest["master/as_status"].state is AsState.FINISHED
    ref = latest["sim/referee"]
    # four laps at the constant 7 m/s on the 9.125 m circles (2 pi r / v = 8.2 s), 2nd and 4th timed
    assert [timed for _, timed in ref.laps] == [False, True, False, True]
    assert all(8.0 < t < 8.8 for t, _ in ref.laps), ref.laps
    assert ref.finished and not ref.dnf
    assert ref.cones_hit == 0 and ref.off_course == 0 and ref.penalties == ()
    car = latest["sim/truth"]
    assert car.v < 0.1 and point_in_polygon((car.x, car.y), skidpad().stop_zone), car


def test_the_examples_own_tests_pass(installed):
    """Its tests (the node alone and in a graph on a local Ray cluster) from its folder."""
    site, src = installed
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                       cwd=src, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "4 passed" in r.stdout
