"""Validation of a merged graph mapping: the schema, node kinds and their parameters, the wiring
(dangling inputs, type mismatches, required inputs), groups and the order of the nodes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from fsactors.actors import NodeKindError, node_class
from fsactors.graph.spec import CONTROL_INPUTS, HEARTBEAT_INPUT, ConfigError, Graph, GraphSpec
from fsactors.graph.yaml_io import deep_merge, load_merged
from fsactors.messages import Message
from fsactors.vehicle import load_vehicle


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
    return Graph(spec=spec, path=path, params=params, order=order, groups=groups,
                 subscribers=subscribers, vehicle=load_vehicle(spec.vehicle))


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
    """Load, merge, overlay and validate a graph file as it is, with nothing a mission adds
    (:func:`fsactors.graph.loader.build_graph` is the mission loader)."""
    path = Path(path)
    data, origin = load_merged(path)
    for ov in overlays or []:
        data = deep_merge(data, ov)
    return validate_graph(data, path.resolve(), origin)
