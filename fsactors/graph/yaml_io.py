"""Graph files read and merged: YAML with duplicate-key detection, ``extends`` chains (a path
relative to the file, else on the config search path), ``null`` deletes, and the file and line
each value was last written at (for ``fsactors explain``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from fsactors.configs import find_config
from fsactors.graph.spec import ConfigError

KeyPath = tuple[str, ...]  # ("nodes", "planner", "params", "v_max")


@dataclass(frozen=True)
class Mark:
    """Where a value was set: a file and its line (1-based), or another origin (``line`` 0),
    e.g. ``--set`` or the loader's track option."""

    file: str
    line: int = 0

    def __str__(self) -> str:
        return f"{self.file}:{self.line}" if self.line else self.file


@dataclass
class Layered:
    """A merged graph mapping, the file that last defined each node (for error messages) and
    the mark of each key path still present."""

    data: dict[str, Any]
    origin: dict[str, Path] = field(default_factory=dict)
    marks: dict[KeyPath, Mark] = field(default_factory=dict)
    path: Path | None = None  # the graph file (overlays merged into it keep it)

    def merge(self, over: dict[str, Any], marks: dict[KeyPath, Mark], origin: dict[str, Path]) -> None:
        """Merge an overlay (``None`` deletes); its marks win where it wrote a value."""
        self.data = deep_merge(self.data, over)
        self.origin.update(origin)
        self.marks.update(marks)
        self.marks = {k: m for k, m in self.marks.items() if _present(self.data, k)}

    def set(self, path: KeyPath, value: Any, mark: Mark) -> None:
        """Set one value (creating the mappings above it) and record where it came from."""
        over: dict[str, Any] = {path[-1]: value}
        for key in reversed(path[:-1]):
            over = {key: over}
        self.merge(over, {path: mark}, {})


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


def _marks(node: yaml.Node, file: str, prefix: KeyPath = ()) -> dict[KeyPath, Mark]:
    """The line of every mapping key under ``node`` (keys as strings)."""
    out: dict[KeyPath, Mark] = {}
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            path = (*prefix, str(key_node.value))
            out[path] = Mark(file, key_node.start_mark.line + 1)
            out.update(_marks(value_node, file, path))
    return out


def read_yaml_marked(path: Path) -> tuple[dict[str, Any], dict[KeyPath, Mark]]:
    """Parse a YAML mapping and the line of each key; duplicate keys and syntax errors raise
    ConfigError naming the line."""
    if not path.is_file():
        raise ConfigError([f"{path}: file not found"])
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError([f"{path}: unreadable, not a YAML text file ({e})"]) from None
    loader = _UniqueKeyLoader(text)
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise ConfigError([f"{path}:{where}: {getattr(e, 'problem', None) or e}"]) from None
    finally:
        loader.dispose()
    if data is None:
        return {}, {}
    if not isinstance(data, dict):
        raise ConfigError([f"{path}: top level must be a mapping"])
    return data, _marks(node, str(path))


def read_yaml(path: Path) -> dict[str, Any]:
    """Parse a YAML mapping (see :func:`read_yaml_marked`)."""
    return read_yaml_marked(path)[0]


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


def _present(data: Any, path: KeyPath) -> bool:
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return False
        data = data[key]
    return True


def _parent_file(child: Path, parent: str) -> Path:
    """An ``extends`` entry: relative to the file that names it, else on the config search path
    (``missions/skidpad.yaml`` from a user's folder)."""
    local = child.parent / parent
    if local.is_file():
        return local
    return find_config(parent) or local


def load_layered(path: Path, _chain: tuple[Path, ...] = ()) -> Layered:
    """Load a graph file with its ``extends`` chain (parents first, then the file itself)."""
    path = path.resolve()
    if path in _chain:
        raise ConfigError([f"{path}: 'extends' cycle through {' -> '.join(p.name for p in _chain)}"])
    data, marks = read_yaml_marked(path)
    parents = data.pop("extends", None) or []
    marks.pop(("extends",), None)
    if isinstance(parents, str):
        parents = [parents]
    if not isinstance(parents, list) or not all(isinstance(p, str) for p in parents):
        raise ConfigError([f"{path}: field 'extends': must be a file name or a list of them, "
                           f"not {parents!r}"])
    if not isinstance(data.get("nodes") or {}, dict):
        raise ConfigError([f"{path}: field 'nodes': must be a mapping of node names"])
    out = Layered({}, path=path)
    for parent in parents:
        p = load_layered(_parent_file(path, parent), _chain + (path,))
        out.merge(p.data, p.marks, p.origin)
    out.merge(data, marks, {name: path for name in data.get("nodes") or {}})
    return out


def load_merged(path: Path) -> tuple[dict[str, Any], dict[str, Path]]:
    """Load a graph file with its ``extends`` chain. Returns the merged mapping and, per node,
    the file that last defined it (for error messages)."""
    layered = load_layered(path)
    return layered.data, layered.origin
