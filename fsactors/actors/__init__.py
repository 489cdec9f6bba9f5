"""Nodes, one module per kind. ``NODE_KINDS`` maps a config ``kind`` to its class (imported lazily,
so validating a graph does not import torch or open devices)."""

from __future__ import annotations

import importlib

from fsactors.actors.base import Input, Node, NodeContext, Params

NODE_KINDS: dict[str, str] = {
    "simulator": "fsactors.actors.simulator:SimulatorNode",
    "can_gateway": "fsactors.actors.can_gateway:CanGatewayNode",
    "gnss": "fsactors.actors.gnss:GnssNode",
    "camera": "fsactors.actors.camera:CameraNode",
    "detector": "fsactors.actors.detector:DetectorNode",
    "tracker": "fsactors.actors.tracker:TrackerNode",
    "positioning": "fsactors.actors.positioning:PositioningNode",
    "ekf": "fsactors.actors.ekf:EkfNode",
    "mapper": "fsactors.actors.mapper:MapperNode",
    "awareness": "fsactors.actors.awareness:AwarenessNode",
    "planner": "fsactors.actors.planner:PlannerNode",
    "controller": "fsactors.actors.controller:ControllerNode",
    "master": "fsactors.actors.master:MasterNode",
    "supervisor": "fsactors.actors.supervisor:SupervisorNode",
    "sim_bridge_rx": "fsactors.actors.sim_bridge:SimBridgeRxNode",
    "sim_bridge_tx": "fsactors.actors.sim_bridge:SimBridgeTxNode",
    # test and benchmark nodes
    "relay": "fsactors.actors.testing:RelayNode",
    "source": "fsactors.actors.testing:SourceNode",
    "frame_source": "fsactors.actors.testing:FrameSourceNode",
    "sink": "fsactors.actors.testing:SinkNode",
    "merge": "fsactors.actors.testing:MergeNode",
}


def node_class(kind: str) -> type[Node]:
    """The node class for a config ``kind``; KeyError for an unknown kind."""
    if kind not in NODE_KINDS:
        raise KeyError(kind)
    module, _, cls = NODE_KINDS[kind].partition(":")
    return getattr(importlib.import_module(module), cls)


__all__ = ["NODE_KINDS", "Input", "Node", "NodeContext", "Params", "node_class"]
