"""Nodes, one module per kind, and the registry that finds a graph's ``kind`` by name.

A graph's ``kind`` is one of:

- a built-in name (``planner``, ``ekf``, ... below);
- ``package.module:Class``: any importable :class:`~fsactors.actors.base.Node` subclass;
- a name an installed package declares in the entry-point group ``fsactors.nodes``
  (``my_planner = "my_planner.node:MyPlanner"`` in its ``pyproject.toml``);
- a name given to :func:`register_node` in this process.

Classes are imported lazily, on first use, so validating a graph does not import torch or open
devices. Every process resolves kinds on its own (a Ray host actor included): use the first three
forms for graphs that run on Ray, :func:`register_node` for one process (a test, a script whose
module every host imports).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re

from fsactors.actors.base import Input, Node, NodeContext, Params

ENTRY_POINT_GROUP = "fsactors.nodes"

_BUILTIN: dict[str, str] = {
    "simulator": "fsactors.actors.simulator:SimulatorNode",
    "can_gateway": "fsactors.actors.can_gateway:CanGatewayNode",
    "gnss": "fsactors.actors.gnss:GnssNode",
    "pcan_gps": "fsactors.actors.pcan_gps:PcanGpsNode",
    "zed_imu": "fsactors.actors.zed_imu:ZedImuNode",
    "camera": "fsactors.actors.camera:CameraNode",
    "cone_link": "fsactors.actors.cone_link:ConeLinkNode",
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
    "paced": "fsactors.actors.testing:PacedNode",
    "phased": "fsactors.actors.testing:PhasedNode",
    "pose_source": "fsactors.actors.testing:PoseSourceNode",
}
_registered: dict[str, str | type[Node]] = {}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")
_TARGET = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")


class NodeKindError(LookupError):
    """A ``kind`` that names no usable node class; the message says why, in one line."""


def register_node(kind: str, target: str | type[Node]) -> None:
    """Name a node class in this process: ``target`` is a class or ``"module:Class"`` (imported
    when first used). Registering the same target again is a no-op; ValueError for a name that
    is built in, taken by another target, or not a plain name."""
    if not _NAME.fullmatch(kind):
        raise ValueError(f"node kind {kind!r}: not a name (letters, digits, '_', '.', '-')")
    if kind in _BUILTIN:
        raise ValueError(f"node kind {kind!r} is built in ({_BUILTIN[kind]})")
    if isinstance(target, str) and not _TARGET.fullmatch(target):
        raise ValueError(f"node kind {kind!r}: target must be 'module:Class', got {target!r}")
    if not isinstance(target, str) and not (isinstance(target, type) and issubclass(target, Node)):
        raise ValueError(f"node kind {kind!r}: {target!r} is not a Node subclass")
    if _registered.get(kind, target) != target:
        raise ValueError(f"node kind {kind!r} is already registered ({_describe(_registered[kind])})")
    _registered[kind] = target


def node_kinds() -> dict[str, str]:
    """Every kind known by name, sorted: kind -> ``module:Class`` (built-in, registered, entry
    points; a name earlier in that list hides the same name later)."""
    found = {ep.name: ep.value for ep in _entry_points()}
    found.update({k: _describe(t) for k, t in _registered.items()})
    found.update(_BUILTIN)
    return dict(sorted(found.items()))


def node_class(kind: str) -> type[Node]:
    """The node class of a graph's ``kind``; :class:`NodeKindError` saying why there is none
    (unknown name, malformed ``module:Class``, module or class not found, an import that failed,
    not a Node subclass)."""
    target: str | type[Node] | None = _BUILTIN.get(kind) or _registered.get(kind)
    if target is None and ":" in kind:
        target = kind
    if target is None:
        target = next((ep.value for ep in _entry_points() if ep.name == kind), None)
    if target is None:
        raise NodeKindError(f"unknown node kind {kind!r} (known: {', '.join(node_kinds())}; "
                            "or 'package.module:Class')")
    if isinstance(target, str) and not _TARGET.fullmatch(target):  # a malformed entry point
        raise NodeKindError(f"node kind {kind!r}: target {target!r} is not 'module:Class'")
    cls = target if isinstance(target, type) else _import(kind, target)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise NodeKindError(f"node kind {kind!r}: {_describe(target)} is not a subclass of "
                            "fsactors.actors.Node")
    if not (isinstance(cls.Params, type) and issubclass(cls.Params, Params)):
        raise NodeKindError(f"node kind {kind!r}: {_describe(target)}.Params is not a subclass "
                            "of fsactors.actors.Params")
    return cls


def _import(kind: str, target: str) -> object:
    module, _, attr = target.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and (module == e.name or module.startswith(e.name + ".")):  # it, not a dependency
            raise NodeKindError(f"node kind {kind!r}: no module {module!r}") from None
        raise NodeKindError(f"node kind {kind!r}: importing {module!r} failed: {e}") from None
    except Exception as e:  # noqa: BLE001 - a broken plug-in module is a config error, not a crash
        raise NodeKindError(f"node kind {kind!r}: importing {module!r} failed: "
                            f"{type(e).__name__}: {e}") from None
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise NodeKindError(f"node kind {kind!r}: module {module!r} has no {attr!r}") from None


def _entry_points() -> tuple[importlib.metadata.EntryPoint, ...]:
    """The ``fsactors.nodes`` entry points of the installed packages, read at each call (a
    package put on ``sys.path`` later is seen; built-in kinds never get here)."""
    return tuple(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))


def _describe(target: str | type[Node]) -> str:
    return target if isinstance(target, str) else f"{target.__module__}:{target.__qualname__}"


__all__ = ["ENTRY_POINT_GROUP", "Input", "Node", "NodeContext", "NodeKindError", "Params",
           "node_class", "node_kinds", "register_node"]
