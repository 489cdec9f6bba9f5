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
    end = get_mission("ebs_test").run_end()
    assert not end(10.0, EMERGENCY, EMERGENCY, True, 0.0, False)
    assert not end(10.5, EMERGENCY, EMERGENCY, True, 2.0, False)  # rolling again
    assert not end(11.2, EMERGENCY, EMERGENCY, True, 0.0, False)  # the standstill starts over
    assert end(12.3, EMERGENCY, EMERGENCY, True, 0.0, False)
    # the ASMS switched off (after it had been on) ends the run in any state
    assert get_mission("skidpad").run_end()(3.0, READY, READY, False, 0.0, False, asms_off=True)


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
