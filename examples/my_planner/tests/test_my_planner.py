"""MyPlanner: its geometry alone, the node driven by hand, and the node in a small graph on a
local Ray cluster (each node in its own actor) fed by fsactors' test nodes."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from fsactors.messages import Path, VehicleState
from fsactors.graph.spec import ConfigError
from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import load_merged
from fsactors.runtime.runs import run_graph

from my_planner.figure_eight import RADIUS_M, arc_length, constant_speed, figure_eight, skidpad_from_pose
from my_planner.node import MyPlanner


def test_the_figure_of_eight_runs_right_twice_then_left_twice_and_stops_past_the_centre():
    right, left, yaw = skidpad_from_pose(0.0, 0.0, 0.0, entry_m=15.0)
    assert np.allclose(right, [15.0, -RADIUS_M]) and np.allclose(left, [15.0, RADIUS_M])
    xy, kappa, stop_s = figure_eight(right, left, yaw, entry_m=15.0, stop_m=12.0, spacing=0.25)
    s = arc_length(xy)
    assert np.allclose(xy[0], [0.0, 0.0])
    ring = 2 * math.pi * RADIUS_M
    assert stop_s == pytest.approx(15.0 + 4 * ring + 12.0, abs=0.3)
    on_right, on_left = kappa < 0, kappa > 0
    assert np.allclose(np.hypot(*(xy[on_right] - right).T), RADIUS_M)
    assert np.allclose(np.hypot(*(xy[on_left] - left).T), RADIUS_M)
    assert s[on_right].max() < s[on_left].min()  # right circle first
    assert np.ptp(s[on_right]) == pytest.approx(2 * ring, abs=0.5)
    assert np.all(np.hypot(*np.diff(xy, axis=0).T) < 0.3)  # no jump between the parts

    v = constant_speed(xy, kappa, cruise=7.0, a_lat_max=6.0, decel=3.0, stop_s=stop_s)
    assert np.allclose(v[kappa != 0], 7.0)  # 7 m/s needs 5.4 m/s² on the circles
    assert v[s >= stop_s].max() == 0.0 and v[0] == 7.0
    slower = constant_speed(xy, kappa, cruise=9.0, a_lat_max=6.0, decel=3.0, stop_s=stop_s)
    assert np.allclose(slower[kappa != 0], math.sqrt(6.0 * RADIUS_M))  # the grip limit


def test_the_node_sends_its_path_only_when_active_and_rebuilds_it_on_a_new_layout():
    node = MyPlanner("planner", {"cruise_speed": 12.0, "v_max": 5.0})
    node.configure()
    node.on_input("state", VehicleState(stamp=0.0, x=1.0, y=2.0, yaw=0.5), now=0.0)
    node.on_timer(0.1)
    assert node.drain() == []  # inactive until the master activates it
    node.activate()
    node.on_timer(0.2)
    [(port, path)] = node.drain()
    assert port == "path" and isinstance(path, Path)
    assert np.max(path.speed) == 5.0  # the mission's cap wins over the cruise speed
    right, left = (19.125, -10.0), (0.875, -10.0)  # a layout entered along +y
    node.on_params({"skidpad_centers": (right, left), "entry_yaw": math.pi / 2})
    node.on_timer(0.3)
    [(_, moved)] = node.drain()
    assert np.min(np.hypot(*(moved.xy - right).T)) == pytest.approx(RADIUS_M, abs=1e-6)
    assert node.health() == {"layout_updates": 1, "waypoints": len(moved.xy)}


def _graph(tmp_path, text):
    p = tmp_path / "g.yaml"
    p.write_text(textwrap.dedent(text))
    data, origin = load_merged(p)
    return validate_graph(data, p.resolve(), origin), data


GRAPH = """
clock: {mode: lockstep, step_s: 0.01}
nodes:
  ekf: {kind: pose_source, params: {x: 0.0, y: 0.0, yaw: 0.0, v: 2.0}}
  planner:
    kind: my_planner
    autostart: true  # no master here to activate it
    params: {cruise_speed: 6.0}
    inputs: {state: ekf/state}
  sink: {kind: sink, inputs: {in: planner/path}}
"""


def test_a_bad_parameter_is_one_line_naming_the_node_and_field(tmp_path):
    with pytest.raises(ConfigError) as e:
        _graph(tmp_path, GRAPH.replace("cruise_speed: 6.0", "cruise_speed: -1"))
    [line] = e.value.problems
    assert "node 'planner'" in line and "params.cruise_speed" in line


@pytest.mark.usefixtures("ray_cluster")
def test_on_ray_the_planner_sends_a_path_from_the_cars_start_at_its_rate(tmp_path):
    g, data = _graph(tmp_path, GRAPH)
    res = run_graph(g, data, sim_time_s=1.0, record=("planner/path",))
    assert res.counts["planner/path"] == 11  # 10 Hz, t = 0 to 1 s
    path = res.latest["planner/path"]
    assert np.allclose(path.xy[0], [-2.0, 0.0], atol=0.05)  # 2 m behind the car at its start
    assert path.speed.max() == 6.0
    stats = res.node_stats["planner"]
    assert stats["lifecycle"] == "active" and stats["errors"] == 0
    assert res.node_stats["sink"]["inputs"]["in"] == 11
