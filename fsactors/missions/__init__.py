"""The FS missions, one module each. ``get_mission(name)`` returns its :class:`Mission`."""

from __future__ import annotations

import importlib

from fsactors.missions.base import Mission

NAMES = ("acceleration", "skidpad", "autocross", "trackdrive", "ebs_test", "inspection")


def get_mission(name: str) -> Mission:
    if name not in NAMES:
        raise KeyError(f"unknown mission {name!r}; known: {', '.join(NAMES)}")
    return importlib.import_module(f"fsactors.missions.{name}").MISSION


__all__ = ["Mission", "NAMES", "get_mission"]
