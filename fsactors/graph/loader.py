"""The one mission loader: the graph a run drives, built the same way by ``fsactors start``,
``validate`` and ``explain``, the benchmarks and the tests.

A mission's graph file (found on the config search path, :mod:`fsactors.configs`) or a given
graph file, then, each recorded with where it came from: the overlays the options ask for
(``overlays/vision.yaml``, ``car.yaml`` and ``car_vision.yaml``, ``wall.yaml`` and
``wall_mapping.yaml``), the car file's values (``--car``, with ``--hardware car``:
:mod:`fsactors.graph.car_file`), the simulator's track
(``--track``), and ``--set node.param=value`` overrides. Mission limits (the planner's speed
cap, the run's time limit) are in the mission files; the loader adds none of its own.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from fsactors.actors import NodeKindError, node_class
from fsactors.graph.car_file import DEFAULT_CAR, CarFile, load_car
from fsactors.configs import config_names, config_path
from fsactors.graph.spec import ConfigError, Graph, GraphSpec, NodeSpec
from fsactors.graph.validate import validate_graph
from fsactors.graph.yaml_io import KeyPath, Layered, Mark, load_layered
from fsactors.missions import get_mission

PERCEPTIONS = ("model", "vision")
HARDWARE = ("sim", "car")
CLOCKS = ("lockstep", "wall")
NAMED_TRACKS = ("skidpad", "acceleration", "default")
# node fields a --set may name besides its parameters (inputs and kind are the graph's wiring)
NODE_FIELDS = tuple(f for f in NodeSpec.model_fields if f not in ("kind", "params", "inputs"))


@dataclass
class GraphRequest:
    """What the graph of a run is built from (the CLI's options of the same names)."""

    mission: str = "skidpad"  # "" with a graph file: the file's own, or none (a plain graph)
    graph_file: Path | None = None  # a graph file instead of the mission's
    perception: str = "model"  # model | vision
    hardware: str = "sim"  # sim | car
    car: str | None = None  # with hardware "car": a cars/ name or a car file (None: ads-dv)
    clock: str = "lockstep"  # lockstep | wall
    track: str | None = None
    sets: tuple[str, ...] = ()  # "node.param=value", applied last


def list_missions() -> list[str]:
    """The missions on the config search path (``missions/<name>.yaml``)."""
    return list(config_names("missions"))


def mission_path(mission: str) -> Path:
    """The graph file of a mission name; ConfigError for a name that is not one (a path such as
    ``../missions/skidpad`` included)."""
    found = config_names("missions")
    if mission not in found:
        raise ConfigError([f"unknown mission {mission!r} (known: {', '.join(found)}); "
                           "see 'fsactors missions'"])
    return found[mission]


def parse_set(text: str) -> tuple[str, str, Any]:
    """``node.param=value`` -> (node, param, value); the value is read as YAML (``8``, ``true``,
    ``[1, 2]``, ``name``). ValueError naming what is wrong."""
    key, sep, raw = text.partition("=")
    node, dot, param = key.strip().partition(".")
    if not sep or not dot or not node or not param or "." in param:
        raise ValueError(f"--set {text}: expected NODE.PARAM=VALUE")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as e:
        raise ValueError(f"--set {text}: value is not YAML ({getattr(e, 'problem', e)})") from None
    return node, param, value


def set_path(data: dict[str, Any], node: str, name: str) -> KeyPath:
    """The key path of a node's parameter or node field (``critical``, ``heartbeat_timeout_s``,
    ``group``, ...); ConfigError for a node the graph lacks or a name its kind does not have."""
    nodes = data.get("nodes") or {}
    if node not in nodes:
        raise ConfigError([f"no node {node!r} in this graph (nodes: {', '.join(nodes)})"])
    if name in NODE_FIELDS:
        return ("nodes", node, name)
    kind = (nodes[node] or {}).get("kind")
    cls = _kind_class(kind)
    if cls is not None:
        fields = cls.Params.model_fields
        if name not in fields:
            raise ConfigError([f"node {node!r} (kind {kind!r}) has no parameter {name!r} "
                               f"(has: {', '.join(fields) or 'none'}; node fields: "
                               f"{', '.join(NODE_FIELDS)})"])
    return ("nodes", node, "params", name)


def resolve(req: GraphRequest) -> Layered:
    """The merged graph mapping of a request with the mark of every value (not yet validated)."""
    for opt, value, allowed in (("--perception", req.perception, PERCEPTIONS),
                                ("--hardware", req.hardware, HARDWARE),
                                ("--clock", req.clock, CLOCKS)):
        if value not in allowed:
            raise ConfigError([f"{opt} must be {' or '.join(allowed)}, not {value!r}"])
    if req.car is not None and req.hardware != "car":
        raise ConfigError([f"--car {req.car}: only with --hardware car"])
    path = req.graph_file or mission_path(req.mission)
    if not path.is_file():
        raise ConfigError([f"--graph: no such file: {path}"])
    layered = load_layered(path)
    overlays = []
    # inspection maps no cones: nothing for the vision pipeline to perceive
    maps_cones = "mapper" in (layered.data.get("nodes") or {})
    car = None
    if req.hardware == "car":  # a car perceives by what its car file says, whatever --perception
        car, car_file = load_car(req.car or DEFAULT_CAR)
        cones = "car_vision" if car.perception.source == "camera" else "car_cone_link"
        # the car is on the wall clock: its mapping host apart from the control path, as below
        overlays += ["car", cones, "wall_mapping"] if maps_cones else ["car"]
    elif req.perception == "vision" and maps_cones:
        overlays.append("vision")
    if req.clock == "wall" and req.hardware == "sim":  # the simulator on the real transports
        overlays += ["wall", "wall_mapping"] if maps_cones else ["wall"]
    for name in overlays:
        ov = config_path(f"overlays/{name}.yaml")
        if not ov.is_file():
            raise ConfigError([f"{ov.name}: this configuration is not available yet ({ov} missing)"])
        o = load_layered(ov)
        layered.merge(o.data, o.marks, o.origin)
    if car is not None:
        _apply_car(layered, car, car_file)
    if req.track:
        if req.track not in NAMED_TRACKS and not req.track.startswith("generated") \
                and not Path(req.track).is_file():
            raise ConfigError([f"track file not found: {req.track}"])
        if "sim" in (layered.data.get("nodes") or {}):
            layered.set(("nodes", "sim", "params", "track"), str(req.track), Mark("--track"))
    for text in req.sets:
        try:
            node, name, value = parse_set(text)
            key = set_path(layered.data, node, name)
        except ValueError as e:
            raise ConfigError([str(e)]) from None
        except ConfigError as e:
            raise ConfigError([f"--set {text}: {p}" for p in e.problems]) from None
        layered.set(key, value, Mark(f"--set {text}"))
    _check_sets(layered, req.sets)
    mission = layered.data.get("mission") or req.mission
    if not mission:  # a plain graph: no mission's rules to check it against
        return layered
    try:
        rules = get_mission(mission)
    except KeyError as e:
        where = f"{path.resolve()}: field 'mission': " if layered.data.get("mission") else ""
        raise ConfigError([where + str(e.args[0])]) from None
    missing = [n for n in rules.needs if n not in layered.data.get("nodes", {})]
    if missing:
        raise ConfigError([f"{path}: mission {mission!r} needs node(s) {', '.join(missing)}"])
    return layered


def _apply_car(layered: Layered, car: CarFile, path: Path) -> None:
    """Set the car file's parameters on the graph's nodes (those it has), each marked with the
    car file."""
    nodes = layered.data.get("nodes") or {}
    camera = nodes.get("camera")
    try:
        overlay = car.overlay(camera_group=(camera.get("group") or "camera") if camera else None)
    except ValueError as e:
        raise ConfigError([f"{path}: {e}"]) from None
    for node, spec in overlay["nodes"].items():
        if node in nodes:
            for key in ("kind", "group", "heartbeat_timeout_s"):
                if key in spec:
                    layered.set(("nodes", node, key), spec[key], Mark(f"car file {path}"))
            for name, value in spec.get("inputs", {}).items():
                layered.set(("nodes", node, "inputs", name), value, Mark(f"car file {path}"))
            for name, value in spec["params"].items():
                layered.set(("nodes", node, "params", name), value, Mark(f"car file {path}"))


def _kind_class(kind: Any):
    """The node class of ``kind``, or None where it names none (validation then says why)."""
    try:
        return node_class(kind) if isinstance(kind, str) else None
    except NodeKindError:
        return None


def _check_sets(layered: Layered, sets: tuple[str, ...]) -> None:
    """A ``--set`` value its parameter's model refuses: one line naming the ``--set``."""
    problems = []
    for text in sets:
        node, name, _ = parse_set(text)
        spec = layered.data["nodes"][node]
        if name in NODE_FIELDS:
            model, values = NodeSpec, spec
        elif (cls := _kind_class(spec.get("kind"))) is not None:
            model, values = cls.Params, spec.get("params") or {}
        else:
            continue  # an unknown kind: validation names it
        try:
            model(**values)
        except ValidationError as e:
            problems += [f"--set {text}: {err['msg']}" for err in e.errors()
                         if err["loc"] and err["loc"][0] == name]
    if problems:
        raise ConfigError(problems)


def build_graph(req: GraphRequest) -> tuple[Graph, dict[str, Any]]:
    """The validated graph of a request and its merged mapping (what the recording stores)."""
    layered = resolve(req)
    return validate_graph(layered.data, layered.path, layered.origin), layered.data


def explain(req: GraphRequest, key: str) -> tuple[Any, str]:
    """The value of ``node.param`` (or a node field, or a graph field such as
    ``max_sim_time_s``) in the request's graph and where it comes from: ``FILE:LINE``, the
    option that set it, or its default in the code."""
    node, dot, name = key.partition(".")
    if not dot and key in GraphSpec.model_fields and key != "nodes":
        layered = resolve(req)
        graph = validate_graph(layered.data, layered.path, layered.origin)
        mark = layered.marks.get((key,))
        where = str(mark) if mark else f"default of {GraphSpec.__module__}.GraphSpec.{key} " \
                                        f"({_field_line(GraphSpec, key)})"
        return getattr(graph.spec, key), where
    if not dot or not node or not name or "." in name:
        raise ConfigError([f"{key}: expected NODE.PARAM (e.g. planner.v_max) or a graph field "
                           f"({', '.join(f for f in GraphSpec.model_fields if f != 'nodes')})"])
    layered = resolve(req)
    path = set_path(layered.data, node, name)
    graph = validate_graph(layered.data, layered.path, layered.origin)
    if path[2] == "params":
        value = getattr(graph.params[node], name)
    else:
        value = getattr(graph.spec.nodes[node], name)
    mark = layered.marks.get(path)
    if mark is not None:
        return value, str(mark)
    model = graph.node_class(node).Params if path[2] == "params" else NodeSpec
    return value, f"default of {model.__module__}.{model.__qualname__}.{name} ({_field_line(model, name)})"


def _field_line(model: type, name: str) -> str:
    """``FILE:LINE`` of a field's declaration in a pydantic model's class body."""
    for cls in model.__mro__:
        if name in getattr(cls, "__annotations__", {}):
            lines, start = inspect.getsourcelines(cls)
            for i, line in enumerate(lines):
                if line.strip().startswith(f"{name}:"):
                    return f"{inspect.getsourcefile(cls)}:{start + i}"
    return inspect.getsourcefile(model) or model.__module__
