"""What a node kind declares (for ``fsactors nodes``): its ports from the class's
``inputs``/``outputs`` and its parameters from the pydantic ``Params`` model, as plain rows and
as rich tables."""

from __future__ import annotations

import sys
import typing
from dataclasses import dataclass

from pydantic.fields import FieldInfo
from rich.table import Column, Table
from rich.text import Text

from fsactors.actors import Node, NodeKindError, node_class, node_kinds

_BOUNDS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))  # pydantic's Field bounds


@dataclass(frozen=True)
class Port:
    name: str
    type: str
    required: bool = True
    doc: str = ""


@dataclass(frozen=True)
class Param:
    name: str
    type: str
    default: str  # "required" for a parameter without a default
    bounds: str  # e.g. "> 0, <= 40"
    description: str


@dataclass(frozen=True)
class KindInfo:
    kind: str
    target: str  # module:Class
    summary: str  # the first paragraph of the class's docstring (else its module's)
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    params: tuple[Param, ...]
    timer_hz: float | None
    autostart: bool
    fault_kinds: tuple[str, ...]


def describe(kind: str) -> KindInfo:
    """The declaration of ``kind``; :class:`~fsactors.actors.NodeKindError` if it has none."""
    cls: type[Node] = node_class(kind)
    doc = (cls.__doc__ or sys.modules[cls.__module__].__doc__ or "").strip().split("\n\n")[0]
    return KindInfo(
        kind=kind,
        target=f"{cls.__module__}:{cls.__qualname__}",
        summary=" ".join(doc.split()),
        inputs=tuple(Port(n, type_name(i.type), i.required, i.doc) for n, i in cls.inputs.items()),
        outputs=tuple(Port(n, type_name(t)) for n, t in cls.outputs.items()),
        params=tuple(_param(n, f) for n, f in cls.Params.model_fields.items()),
        timer_hz=cls.timer_hz,
        autostart=cls.autostart,
        fault_kinds=tuple(cls.fault_kinds),
    )


def type_name(t: object) -> str:
    """A short readable type: ``float``, ``float | None``, ``'a' | 'b'`` for a Literal."""
    if isinstance(t, type) and not typing.get_args(t):
        return t.__name__
    if typing.get_origin(t) is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(t))
    return str(t).replace("typing.", "").replace("NoneType", "None")


def _param(name: str, f: FieldInfo) -> Param:
    default = "required" if f.is_required() else repr(f.get_default(call_default_factory=True))
    bounds = [f"{op} {getattr(m, attr)}" for m in f.metadata for attr, op in _BOUNDS
              if getattr(m, attr, None) is not None]
    return Param(name, type_name(f.annotation), default, ", ".join(bounds), f.description or "")


def overview() -> Table:
    """One row per kind :func:`~fsactors.actors.node_kinds` knows: class, port and parameter
    names; a kind that cannot be loaded shows why instead."""
    table = Table("kind", Column("class", overflow="fold"), "inputs", "outputs", "parameters",
                  caption="'fsactors nodes KIND': types, defaults and ranges")
    for name in node_kinds():
        try:
            info = describe(name)
        except NodeKindError as e:  # a broken installed plug-in: show it, list the others
            table.add_row(name, Text(str(e), style="red"))
            continue
        table.add_row(*map(Text, (name, info.target, ", ".join(p.name for p in info.inputs),
                                  ", ".join(p.name for p in info.outputs),
                                  ", ".join(p.name for p in info.params))))
    return table


def detail(info: KindInfo) -> list[Text | Table]:
    """A heading (kind, class, summary, timer, lifecycle, faults) and the tables of its inputs,
    outputs and parameters (those it has)."""
    notes = [f"timer {info.timer_hz} Hz" if info.timer_hz else "",
             "" if info.autostart else "starts inactive (activated by the master)",
             f"faults: {', '.join(info.fault_kinds)}" if info.fault_kinds else ""]
    head = Text(info.kind, style="bold")
    head.append("" if info.target == info.kind else f"  {info.target}", style="")
    head.append(f"\n{info.summary}" + "".join(f"\n{n}" for n in notes if n))
    ports = Table("input", "type", "required", "doc", title="inputs", title_justify="left")
    for p in info.inputs:
        ports.add_row(*map(Text, (p.name, p.type, "yes" if p.required else "no", p.doc)))
    outs = Table("output", "type", title="outputs", title_justify="left")
    for p in info.outputs:
        outs.add_row(Text(p.name), Text(p.type))
    params = Table("parameter", "type", "default", "range", "description", title="parameters",
                   title_justify="left")
    for p in info.params:
        params.add_row(*map(Text, (p.name, p.type, p.default, p.bounds, p.description)))
    return [head, *(t for t in (ports, outs, params) if t.row_count)]
