"""The configuration files (missions, overlays, vehicles, cameras, tracks, sensors) shipped as
package data, and the search path that finds a user's own files before them.

The search path, first match wins: the folders in ``FSACTORS_CONFIG_PATH`` (``os.pathsep``
separated, as ``PATH``), then this package's folder. Each folder has the same layout as this
one (``missions/``, ``overlays/``, ``vehicles/``, ``cameras/``, ``tracks/``, ``sensors.yaml``);
any part may be missing. The CLI's ``--config-dir DIR`` puts ``DIR`` in front of the
environment variable, so Ray's workers, which inherit the environment, resolve names the same.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
ENV_VAR = "FSACTORS_CONFIG_PATH"


def config_dirs() -> list[Path]:
    """The folders searched, in order: the user's (``FSACTORS_CONFIG_PATH``), then the package's."""
    user = [Path(p).expanduser() for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    return [*user, PACKAGE_DIR]


def add_config_dir(path: str | Path) -> None:
    """Search ``path`` before every folder already on the search path (``--config-dir``)."""
    path = str(Path(path).expanduser().resolve())
    rest = os.environ.get(ENV_VAR, "")
    os.environ[ENV_VAR] = os.pathsep.join(p for p in (path, rest) if p)


def find_config(relative: str | Path) -> Path | None:
    """The first file ``DIR/relative`` on the search path, or None."""
    for d in config_dirs():
        p = d / relative
        if p.is_file():
            return p
    return None


def config_path(relative: str | Path) -> Path:
    """:func:`find_config`, or the package's path (that a missing-file message then names)."""
    return find_config(relative) or PACKAGE_DIR / relative


def named_config(folder: str, name_or_path: str | Path, suffix: str = ".yaml") -> Path:
    """A config given as a name (``ads-dv``: ``<folder>/<name><suffix>`` on the search path) or
    as a path (anything with a suffix, taken as it is)."""
    p = Path(name_or_path)
    return p if p.suffix else config_path(Path(folder) / f"{name_or_path}{suffix}")


def config_names(folder: str, pattern: str = "*.yaml") -> dict[str, Path]:
    """Stem -> file of every file in ``folder`` on the search path (a user's file shadows the
    package's of the same name); names starting with ``_`` (shared bases) left out."""
    found: dict[str, Path] = {}
    for d in reversed(config_dirs()):
        for p in sorted((d / folder).glob(pattern)):
            if not p.stem.startswith("_"):
                found[p.stem] = p
    return dict(sorted(found.items()))


def data_file(spec: str | Path) -> Path:
    """A file a graph's parameter names (``tracks/skidpad.csv``): the path as given where it
    exists (absolute, or from the working directory), else the first match on the search path
    (else the path as given, that a missing-file message then names)."""
    p = Path(spec)
    if p.is_absolute() or p.is_file():
        return p
    return find_config(p) or p
