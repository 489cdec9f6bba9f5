"""Any message as plain JSON for MCAP: the record type (:class:`Encoded`), compact JSON
(orjson: numpy arrays and dataclasses in C, since a run records every
message of every topic), and every message dataclass as JSON with a JSON Schema derived
from its type hints (numpy arrays → nested lists, enums → names, bytes → base64, NaN/inf → null).
The types Foxglove draws get its own schemas instead (:mod:`fsactors.recording.foxglove`).
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import functools
import json
import math
import types
import typing
from typing import Any, Callable, NamedTuple

import numpy as np
import orjson

from fsactors import messages as m


class SchemaDef(NamedTuple):
    """An MCAP schema: its name, encoding (``protobuf`` or ``jsonschema``) and data."""

    name: str
    encoding: str
    data: bytes

    @property
    def message_encoding(self) -> str:
        """The encoding of the messages of this schema's channels."""
        return "protobuf" if self.encoding == "protobuf" else "json"


class Encoded(NamedTuple):
    """One MCAP message: topic, schema and encoded payload."""

    topic: str
    schema: SchemaDef
    payload: bytes


def dumps(value: Any) -> bytes:
    """Compact JSON of ``value``: NaN/inf → null, numpy arrays → nested lists, tuples → lists;
    other types through :func:`to_jsonable`."""
    return orjson.dumps(value, default=_not_native, option=orjson.OPT_SERIALIZE_NUMPY)


def finite(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def to_jsonable(v: Any) -> Any:
    """A JSON-able view: dataclass → dict, ndarray → nested lists, enum → name, bytes → base64,
    sets → sorted lists, non-finite floats → None. Dispatch by exact type, the handler of each
    type found once (a recording converts every message of a run)."""
    handler = _HANDLERS.get(type(v))
    if handler is None:
        handler = _HANDLERS[type(v)] = _handler_for(type(v))
    return handler(v)


def _array(v: np.ndarray) -> Any:
    """Nested lists; non-finite floats → None."""
    if v.dtype.kind == "f":
        bad = ~np.isfinite(v)
        if bad.any():
            o = v.astype(object)
            o[bad] = None
            return o.tolist()
    return v.tolist()


def _handler_for(tp: type) -> Callable[[Any], Any]:
    """The converter of values of exactly type ``tp`` (checks in the order that matters:
    IntEnum before int, bool is an int)."""
    if issubclass(tp, enum.Enum):
        return lambda v: v.name
    if issubclass(tp, (bool, int, str)) or tp is type(None):
        return lambda v: v
    if issubclass(tp, (float, np.floating)):
        return finite
    if issubclass(tp, np.ndarray):
        return _array
    if issubclass(tp, np.generic):
        return lambda v: to_jsonable(v.item())
    if dataclasses.is_dataclass(tp):
        names = tuple(f.name for f in dataclasses.fields(tp))
        return lambda v: {n: to_jsonable(getattr(v, n)) for n in names}
    if issubclass(tp, (bytes, bytearray, memoryview)):
        return lambda v: base64.b64encode(bytes(v)).decode("ascii")
    if issubclass(tp, (frozenset, set)):
        return lambda v: sorted((to_jsonable(x) for x in v), key=repr)
    if issubclass(tp, (tuple, list)):
        return lambda v: [to_jsonable(x) for x in v]
    if issubclass(tp, dict):
        return lambda v: {str(k): to_jsonable(x) for k, x in v.items()}
    return repr


_HANDLERS: dict[type, Callable[[Any], Any]] = {}


def _type_schema(tp: Any) -> dict[str, Any]:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return {}
    if origin in (typing.Union, types.UnionType):
        return {"anyOf": [_type_schema(a) for a in args]}
    if tp is type(None):
        return {"type": "null"}
    if isinstance(tp, type):
        if issubclass(tp, enum.Enum):
            return {"type": "string", "enum": [e.name for e in tp]}
        if tp is bool:
            return {"type": "boolean"}
        if tp is int:
            return {"type": "integer"}
        if tp is float:
            return {"type": ["number", "null"]}
        if tp is str:
            return {"type": "string"}
        if tp is bytes:
            return {"type": "string", "contentEncoding": "base64"}
        if tp is np.ndarray:
            return {"type": "array", "description": "numpy array as nested lists"}
        if dataclasses.is_dataclass(tp):
            return dataclass_schema(tp)
    if origin in (tuple, list, frozenset, set):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return {"type": "array", "prefixItems": [_type_schema(a) for a in args],
                    "minItems": len(args), "maxItems": len(args)}
        return {"type": "array", "items": _type_schema(args[0]) if args else {}}
    return {}


_SCHEMA_CACHE: dict[type, dict[str, Any]] = {}


def dataclass_schema(cls: type) -> dict[str, Any]:
    """JSON Schema of the JSON view (:func:`to_jsonable`) of a dataclass, from its type hints."""
    if cls not in _SCHEMA_CACHE:
        hints = typing.get_type_hints(cls, vars(m))
        _SCHEMA_CACHE[cls] = {
            "title": f"fsactors.{cls.__name__}", "type": "object",
            "description": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "",
            "properties": {f.name: _type_schema(hints.get(f.name, Any))
                           for f in dataclasses.fields(cls)}}
    return _SCHEMA_CACHE[cls]


def _not_native(v: Any) -> Any:
    """orjson's fallback for the types it does not serialize itself (sets, bytes, object or
    non-contiguous arrays, ...)."""
    out = to_jsonable(v)
    if type(out) is type(v):
        raise TypeError(f"not JSON-serializable: {type(v).__name__}")
    return out


def _plain_hint(tp: Any) -> bool:
    """Whether values of type hint ``tp`` come out of orjson as :func:`to_jsonable` makes them
    (numbers, strings, arrays and tuples of those; not enums, bytes, sets or dataclasses)."""
    if tp in (float, int, str, bool, np.ndarray) or tp is type(None):
        return True
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple or origin in (typing.Union, types.UnionType):
        return all(a is Ellipsis or _plain_hint(a) for a in args)
    return False


def _enum_hint(tp: Any) -> bool:
    """Whether ``tp`` is an enum type, or an optional one."""
    args = [a for a in typing.get_args(tp) if a is not type(None)] \
        if typing.get_origin(tp) in (typing.Union, types.UnionType) else [tp]
    return len(args) == 1 and isinstance(args[0], type) and issubclass(args[0], enum.Enum)


def _enum_name(v: Any) -> Any:
    return v.name if isinstance(v, enum.Enum) else to_jsonable(v)


def _b64(v: bytes) -> str:
    return base64.b64encode(v).decode("ascii")


def _converter(tp: Any) -> Callable[[Any], Any] | None:
    """What a value of type hint ``tp`` needs before orjson: None (nothing), enum → name, a
    dataclass (or a tuple of them) → dict(s), bytes → base64, else :func:`to_jsonable`."""
    if _plain_hint(tp):
        return None
    if _enum_hint(tp):
        return _enum_name
    if tp is bytes:
        return _b64
    if dataclasses.is_dataclass(tp):
        return _fields_dict
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and len(args) == 2 and args[1] is Ellipsis \
            and dataclasses.is_dataclass(args[0]):
        return lambda v: [_fields_dict(x) for x in v]
    return to_jsonable


@functools.lru_cache(maxsize=None)
def _field_plan(cls: type) -> tuple[tuple[str, ...], tuple[tuple[str, Callable[[Any], Any]], ...]]:
    """Of dataclass ``cls``: its field names, and the fields whose values need a converter
    (:func:`_converter`) with that converter."""
    hints = typing.get_type_hints(cls, vars(m))
    names = tuple(f.name for f in dataclasses.fields(cls))
    convs = tuple((n, c) for n in names if (c := _converter(hints.get(n, Any))) is not None)
    return names, convs


def _fields_dict(msg: Any) -> dict[str, Any]:
    """A dataclass as the dict orjson turns into the same document as ``to_jsonable(msg)``:
    its ``__dict__`` (the fields, in order) with the fields that need it converted. A value off
    its type hint takes orjson's own rules (numpy scalars and odd arrays through
    :func:`to_jsonable`; but an enum in a field not hinted as one is written as its value)."""
    if not dataclasses.is_dataclass(msg):
        return to_jsonable(msg)
    names, convs = _field_plan(type(msg))
    d = getattr(msg, "__dict__", None)
    if d is None or len(d) != len(names):  # slots, or attributes besides the fields
        d = {n: getattr(msg, n) for n in names}
    elif not convs:
        return d  # read only: orjson serializes it as it is
    else:
        d = d.copy()
    for name, conv in convs:
        d[name] = conv(d[name])
    return d


def fields_json(msg: Any) -> bytes:
    """The JSON of a message dataclass: the same document as ``to_jsonable(msg)``."""
    return dumps(_fields_dict(msg))


@functools.lru_cache(maxsize=None)
def json_schema(cls: type) -> SchemaDef:
    """The MCAP schema of dataclass ``cls``'s JSON (:func:`dataclass_schema`)."""
    schema = dataclass_schema(cls)
    return SchemaDef(schema["title"], "jsonschema", json.dumps(schema).encode())


def generic_json(topic: str, msg: Any) -> Encoded:
    """Any message dataclass → JSON with its derived schema, named ``fsactors.<Class>``."""
    if not (dataclasses.is_dataclass(msg) and not isinstance(msg, type)):
        raise TypeError(f"expected a message dataclass, got {type(msg).__name__}")
    return Encoded(topic, json_schema(type(msg)), fields_json(msg))
