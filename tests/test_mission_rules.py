"""What the missions decide and what every node shares: the run-end rule and the restart policy
(fsactors.missions), one mission name and one path mode for every node, and the vehicle file
reaching the nodes through their context."""

from __future__ import annotations

import pytest
import yaml
from pydantic import ValidationError

from fsactors.actors.awareness import AwarenessNode
from fsactors.actors.base import NodeContext
from fsactors.actors.controller import ControllerNode
from fsactors.actors.ekf import EkfNode
from fsactors.actors.mapper import MapperNode
from fsactors.actors.master import MasterNode
from fsactors.actors.planner import PlannerNode
from fsactors.actors.simulator import SimulatorNode
from fsactors.configs import PACKAGE_DIR
from fsactors.graph.loader import GraphRequest, build_graph
from fsactors.messages import AsState
from fsactors.missions import NAMES, MissionName, PathMode, get_mission
from fsactors.vehicle import VehicleParams, load_vehicle

OFF, READY, DRIVING, FINISHED, EMERGENCY = (AsState.OFF, AsState.READY, AsState.DRIVING,
                                            AsState.FINISHED, AsState.EMERGENCY)


def test_restart_only_before_as_driving():
    for name in NAMES:
        m = get_mission(name)
        assert [m.may_restart(s) for s in (OFF, READY, DRIVING, FINISHED, EMERGENCY)] == \
            [True, True, False, False, False], name


def test_run_end_rule():
    end = get_mission("skidpad").run_end()
    assert not end(1.0, DRIVING, DRIVING, False, 5.0, False)
    assert end(1.0, DRIVING, DRIVING, False, 5.0, True)  # the referee's DNF
    assert end(1.0, FINISHED, None, False, 0.0, False)  # no VCU state yet: the master's
    assert not end(1.0, FINISHED, DRIVING, False, 0.0, False)  # the VCU's word decides
    assert end(1.0, DRIVING, FINISHED, False, 0.0, False)
    # AS Emergency ends the run once the car stood still for standstill_s (1 s)
    end = get_mission("ebs_test").run_end()
    assert not end(10.0, EMERGENCY, EMERGENCY, True, 3.0, False)  # still braking
    assert not end(11.0, EMERGENCY, EMERGENCY, True, 0.0, False)
    assert not end(12.0, EMERGENCY, EMERGENCY, True, 0.0, False)
    assert end(12.01, DRIVING, None, True, None, False)  # the VCU's emergency alone, speed unknown
    assert get_mission("ebs_test").run_end()(0.0, OFF, None, False, None, False) is False


def test_one_mission_name_and_one_path_mode_for_every_node():
    assert tuple(m.value for m in MissionName) == NAMES
    for cls in (MasterNode, SimulatorNode):
        assert cls.Params.model_fields["mission"].annotation is MissionName
        with pytest.raises(ValidationError, match="ebs_tset"):
            cls.Params(mission="ebs_tset")
    for cls in (MapperNode, AwarenessNode, PlannerNode, ControllerNode):
        assert "mission" not in cls.Params.model_fields
        assert cls.Params(path_mode="skidpad").path_mode is PathMode.SKIDPAD
    with pytest.raises(ValidationError, match="path mode 'custom' is not supported by this node"):
        PlannerNode.Params(path_mode="custom")
    with pytest.raises(ValidationError, match="path mode 'inspection' is not supported"):
        MapperNode.Params(path_mode="inspection")
    # the EBS test runs the acceleration lane
    g, _ = build_graph(GraphRequest(mission="ebs_test"))
    assert g.params["master"].mission is MissionName.EBS_TEST
    assert {g.params[n].path_mode for n in ("mapper", "awareness", "planner")} == {PathMode.ACCELERATION}


def test_the_vehicle_file_reaches_the_nodes(tmp_path):
    car = yaml.safe_load((PACKAGE_DIR / "vehicles" / "ads-dv.yaml").read_text())
    car.update(wheelbase=1.7, wheel_radius=0.25)
    (tmp_path / "long.yaml").write_text(yaml.safe_dump(car))
    graph = tmp_path / "graph.yaml"
    graph.write_text(f"extends: {PACKAGE_DIR / 'missions' / 'skidpad.yaml'}\n"
                     f"vehicle: {tmp_path / 'long.yaml'}\n")
    g, _ = build_graph(GraphRequest(mission="", graph_file=graph))
    assert g.vehicle == load_vehicle(tmp_path / "long.yaml") and g.vehicle.wheelbase == 1.7
    assert build_graph(GraphRequest(mission="skidpad"))[0].vehicle == load_vehicle("ads-dv")
    ctx = NodeContext(vehicle=g.vehicle)
    nodes = {n: cls(n, g.params[n]) for n, cls in (("ekf", EkfNode), ("planner", PlannerNode),
                                                    ("controller", ControllerNode))}
    for node in nodes.values():
        node.configure(ctx)
    assert (nodes["ekf"].ekf.wheelbase, nodes["ekf"].ekf.wheel_radius) == (1.7, 0.25)
    assert nodes["planner"].limits.wheelbase == nodes["controller"].pursuit.p.wheelbase == 1.7
    for cls in (EkfNode, PlannerNode, ControllerNode):  # no node keeps its own copy
        assert not {"wheelbase", "wheel_radius"} & set(cls.Params.model_fields)
    assert NodeContext().vehicle == VehicleParams()


def test_the_vehicle_files_limits_reach_planner_and_controller_unless_tighter_ones_are_set(tmp_path):
    car = yaml.safe_load((PACKAGE_DIR / "vehicles" / "ads-dv.yaml").read_text())
    car.update(steer_max=0.4, steer_rate_max=1.2, lat_accel_max=8.0, accel_max=3.0, decel_max=5.0)
    (tmp_path / "soft.yaml").write_text(yaml.safe_dump(car))
    graph = tmp_path / "graph.yaml"
    graph.write_text(f"extends: {PACKAGE_DIR / 'missions' / 'autocross.yaml'}\n"
                     f"vehicle: {tmp_path / 'soft.yaml'}\n")
    for sets, planner_steer, controller_brake in (((), 0.4, 5.0),
                                                  (("planner.steer_max=0.3",
                                                    "controller.a_brake=4.5"), 0.3, 4.5)):
        g, _ = build_graph(GraphRequest(mission="", graph_file=graph, sets=sets))
        ctx = NodeContext(vehicle=g.vehicle)
        planner, controller = PlannerNode("planner", g.params["planner"]), \
            ControllerNode("controller", g.params["controller"])
        planner.configure(ctx)
        controller.configure(ctx)
        lim = planner.limits
        assert (lim.steer_max, lim.steer_rate_max, lim.a_lat_max, lim.a_accel, lim.a_brake) == \
            (planner_steer, 1.2, 8.0, 3.0, 5.0)
        assert controller.steer_max == controller.pursuit.p.steer_max == 0.4
        assert controller.inspection.steer_rate_max == 1.2
        assert (controller.speed.a_accel, controller.speed.a_brake) == (3.0, controller_brake)
