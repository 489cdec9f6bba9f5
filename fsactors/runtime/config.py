"""Mission graphs: YAML files built from a shared base plus overrides, validated before anything
starts.

A graph file::

    extends: base.yaml            # optional; paths relative to this file; lists allowed
    mission: skidpad
    clock: {mode: lockstep, step_s: 0.01}
    groups:                       # actors; nodes with the same group are co-located
      gateway: {resources: {incar: 1}}
    nodes:
      ekf:
        kind: ekf
        group: core
        params: {rate_hz: 100}
        inputs:
          imu: {from: sim/imu, policy: queue, depth: 64}
          gnss: gnss/fix          # shorthand: latest policy
        critical: true
      camera: null                # an override may remove a node

Overrides merge mappings key by key; ``null`` removes a key. Every problem found is reported as
one line naming the file, the node and the field; nothing is started on a graph with errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fsactors.actors import Input, NodeKindError, node_class
from fsactors.messages import LifecycleCommand, Message, ParamUpdate

CONFIG_DIR = Path(__file__).resolve().parent.parent.parent / "configs"
MISSIONS_DIR = CONFIG_DIR / "missions"
HEARTBEAT_INPUT = "heartbeat"
# Inputs every node has, handled by the host: activate/deactivate, initial-state parameters.
CONTROL_INPUTS: dict[str, Input] = {
    "lifecycle": Input(LifecycleCommand, required=False),
    "params": Input(ParamUpdate, required=False),
}


class ConfigError(Exception):
    """A graph that failed validation; ``problems`` holds one line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


# --- YAML with duplicate-key detection ---------------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    pass


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None,
                f"duplicate key {key!r} (first at line {seen[key] + 1})",
                key_node.start_mark,
            )
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: Path) -> dict[str, Any]:
    """Parse a YAML mapping; duplicate keys and syntax errors raise ConfigError naming the line."""
    if not path.is_file():
        raise ConfigError([f"{path}: file not found"])
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError([f"{path}: unreadable, not a YAML text file ({e})"]) from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (safe loader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError([f"{path}:{where}: {getattr(e, 'problem', None) or e}"]) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError([f"{path}: top level must be a mapping"])
    return data


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Merge ``over`` into a copy of ``base``: mappings recursively, ``None`` deletes a key."""
    out = dict(base)
    for k, v in over.items():
        if v is None:
            out.pop(k, None)
        elif isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_merged(path: Path, _chain: tuple[Path, ...] = ()) -> tuple[dict[str, Any], dict[str, Path]]:
    """Load a graph file with its ``extends`` chain. Returns the merged mapping and, per node,
    the file that last defined it (for error messages)."""
    path = path.resolve()
    if path in _chain:
        raise ConfigError([f"{path}: 'extends' cycle through {' -> '.join(p.name for p in _chain)}"])
    data = read_yaml(path)
    parents = data.pop("extends", None) or []
    if isinstance(parents, str):
        parents = [parents]
    if not isinstance(parents, list) or not all(isinstance(p, str) for p in parents):
        raise ConfigError([f"{path}: field 'extends': must be a file name or a list of them, "
                           f"not {parents!r}"])
    if not isinstance(data.get("nodes") or {}, dict):
        raise ConfigError([f"{path}: field 'nodes': must be a mapping of node names"])
    merged: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    for parent in parents:
        pdata, porigin = load_merged(path.parent / parent, _chain + (path,))
        merged = deep_merge(merged, pdata)
        origin.update(porigin)
    merged = deep_merge(merged, data)
    for name in data.get("nodes") or {}:
        origin[name] = path
    return merged, origin


# --- schema --------------------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class InputSpec(_Strict):
    """Where an input comes from and how it is buffered."""

    source: str = Field(alias="from")
    policy: Literal["latest", "queue"] = "latest"
    depth: int = Field(16, ge=1, le=100_000)
    deadline_s: float | None = Field(None, gt=0)
    feedback: bool = False  # crosses a step boundary (breaks a cycle, e.g. controller -> sim)

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    @field_validator("source")
    @classmethod
    def _topic(cls, v: str) -> str:
        node, sep, out = v.partition("/")
        if not sep or not node or not out or "/" in out:
            raise ValueError(f"must be 'node/output', got {v!r}")
        return v

    @property
    def node(self) -> str:
        return self.source.partition("/")[0]

    @property
    def output(self) -> str:
        return self.source.partition("/")[2]


class NodeSpec(_Strict):
    kind: str
    group: str | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    inputs: dict[str, InputSpec] = Field(default_factory=dict)
    critical: bool = True  # a failure in AS Driving triggers the EBS
    heartbeat_timeout_s: float = Field(0.03, gt=0, le=10)
    autostart: bool | None = None

    @field_validator("inputs", mode="before")
    @classmethod
    def _shorthand(cls, v: Any) -> Any:
        if isinstance(v, dict):
            return {k: ({"from": s} if isinstance(s, str) else s) for k, s in v.items()}
        return v


class GroupSpec(_Strict):
    resources: dict[str, float] = Field(default_factory=dict)
    max_restarts: int = Field(3, ge=0, le=100)


class ClockSpec(_Strict):
    mode: Literal["lockstep", "wall"] = "lockstep"
    step_s: float = Field(0.01, gt=0.0, le=0.1)


class GraphSpec(_Strict):
    name: str = ""
    mission: str = ""
    description: str = ""
    clock: ClockSpec = Field(default_factory=ClockSpec)
    default_resources: dict[str, float] = Field(default_factory=lambda: {"onboard": 1})
    groups: dict[str, GroupSpec] = Field(default_factory=dict)
    nodes: dict[str, NodeSpec]
    max_sim_time_s: float = Field(300.0, gt=0)


@dataclass
class Graph:
    """A validated graph: the spec, each node's parameters as its model, and the order."""

    spec: GraphSpec
    path: Path
    params: dict[str, Any]  # node name -> validated Params instance
    order: list[str]  # topological order over forward edges
    groups: dict[str, list[str]]  # group -> node names in topological order
    subscribers: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    # topic -> [(node, input)]

    def group_of(self, node: str) -> str:
        return self.spec.nodes[node].group or node

    def resources(self, group: str) -> dict[str, float]:
        g = self.spec.groups.get(group)
        return dict(g.resources) if g and g.resources else dict(self.spec.default_resources)

    def node_class(self, node: str):
        return node_class(self.spec.nodes[node].kind)


def _loc(err: dict[str, Any]) -> str:
    return ".".join(str(p) for p in err["loc"])


def validate_graph(data: dict[str, Any], path: Path, origin: dict[str, Path] | None = None) -> Graph:
    """Check a merged graph mapping; raise ConfigError listing every problem."""
    origin = origin or {}
    problems: list[str] = []

    def where(node: str | None) -> Path:
        return origin.get(node, path) if node else path

    nodes_raw = data.get("nodes")
    if isinstance(nodes_raw, dict):
        for name, spec in nodes_raw.items():
            if spec is not None and not isinstance(spec, dict):
                problems.append(f"{where(name)}: node {name!r}: must be a mapping")
    try:
        spec = GraphSpec(**data)
    except ValidationError as e:
        for err in e.errors():
            loc = err["loc"]
            if len(loc) >= 2 and loc[0] == "nodes":
                node = str(loc[1])
                fld = ".".join(str(p) for p in loc[2:]) or "(node)"
                problems.append(f"{where(node)}: node {node!r}: field {fld!r}: {err['msg']}")
            else:
                problems.append(f"{path}: field {_loc(err)!r}: {err['msg']}")
        raise ConfigError(problems) from None

    params: dict[str, Any] = {}
    classes = {}
    for name, ns in spec.nodes.items():
        if "/" in name or not name:
            problems.append(f"{where(name)}: node {name!r}: invalid name (no '/')")
        try:
            cls = node_class(ns.kind)
        except NodeKindError as e:
            problems.append(f"{where(name)}: node {name!r}: field 'kind': {e}")
            continue
        classes[name] = cls
        try:
            params[name] = cls.Params(**ns.params)
        except ValidationError as e:
            for err in e.errors():
                problems.append(f"{where(name)}: node {name!r}: field 'params.{_loc(err)}': {err['msg']}")

    subscribers: dict[str, list[tuple[str, str]]] = {}
    forward: dict[str, set[str]] = {n: set() for n in spec.nodes}
    for name, cls in classes.items():
        ns = spec.nodes[name]
        for inp, ispec in ns.inputs.items():
            declared = cls.inputs.get(inp) or CONTROL_INPUTS.get(inp)
            if declared is None:
                problems.append(
                    f"{where(name)}: node {name!r}: field 'inputs.{inp}': unknown input "
                    f"(kind {ns.kind!r} has: {', '.join(cls.inputs) or 'none'})"
                )
                continue
            src = ispec.node
            if src not in spec.nodes:
                problems.append(f"{where(name)}: node {name!r}: field 'inputs.{inp}': dangling input: no node {src!r}")
                continue
            if src not in classes:
                continue
            out_type = classes[src].outputs.get(ispec.output)
            if out_type is None:
                problems.append(
                    f"{where(name)}: node {name!r}: field 'inputs.{inp}': node {src!r} has no output "
                    f"{ispec.output!r} (has: {', '.join(classes[src].outputs) or 'none'})"
                )
                continue
            if out_type is not Message and not issubclass(out_type, declared.type):
                problems.append(
                    f"{where(name)}: node {name!r}: field 'inputs.{inp}': type mismatch: "
                    f"{ispec.source} is {out_type.__name__}, input takes {declared.type.__name__}"
                )
                continue
            subscribers.setdefault(ispec.source, []).append((name, inp))
            if not ispec.feedback:
                forward[name].add(src)
        for inp, declared in cls.inputs.items():
            if declared.required and inp not in ns.inputs and inp != HEARTBEAT_INPUT:
                problems.append(f"{where(name)}: node {name!r}: field 'inputs.{inp}': required input not wired")

    for g in spec.groups:
        if not any((ns.group or n) == g for n, ns in spec.nodes.items()):
            problems.append(f"{path}: field 'groups.{g}': no node is placed in this group")

    order = _toposort(forward, problems, path)
    if problems:
        raise ConfigError(problems)
    groups: dict[str, list[str]] = {}
    for n in order:
        groups.setdefault(spec.nodes[n].group or n, []).append(n)
    return Graph(spec=spec, path=path, params=params, order=order, groups=groups, subscribers=subscribers)


def _toposort(deps: dict[str, set[str]], problems: list[str], path: Path) -> list[str]:
    """Kahn's algorithm, ties broken by name so the order is deterministic."""
    remaining = {n: set(d) for n, d in deps.items()}
    order: list[str] = []
    while remaining:
        ready = sorted(n for n, d in remaining.items() if not d)
        if not ready:
            cycle = ", ".join(sorted(remaining))
            problems.append(f"{path}: cycle without a feedback edge among nodes: {cycle} "
                            "(mark one input of the cycle 'feedback: true')")
            return order
        for n in ready:
            order.append(n)
            del remaining[n]
        for d in remaining.values():
            d.difference_update(ready)
    return order


def load_graph(path: str | Path, overlays: list[dict[str, Any]] | None = None) -> Graph:
    """Load, merge, overlay (e.g. CLI options) and validate a graph file."""
    path = Path(path)
    data, origin = load_merged(path)
    for ov in overlays or []:
        data = deep_merge(data, ov)
    return validate_graph(data, path.resolve(), origin)


def mission_path(mission: str) -> Path:
    """The graph file of a mission name (``configs/missions/<name>.yaml``); ConfigError for a
    name that is not one (a path such as ``../missions/skidpad`` included)."""
    known = list_missions()
    if mission not in known:
        raise ConfigError([f"unknown mission {mission!r} (known: {', '.join(known)}); "
                           "see 'fsactors missions'"])
    return MISSIONS_DIR / f"{mission}.yaml"


def list_missions() -> list[str]:
    return sorted(p.stem for p in MISSIONS_DIR.glob("*.yaml") if not p.stem.startswith("_"))
