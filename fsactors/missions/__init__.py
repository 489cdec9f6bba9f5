"""The FS missions, one module each. ``get_mission(name)`` returns its :class:`Mission`.

Two names every node shares: :class:`MissionName`, the mission a run drives (the master's and
the simulator's ``mission``), and :class:`PathMode`, the kind of path a driving node follows
(``path_mode`` of mapper, awareness, planner and controller; the EBS test drives the
acceleration lane).
"""

from __future__ import annotations

import importlib
from enum import Enum
from typing import Annotated, Any

from pydantic import AfterValidator

from fsactors.missions.base import Mission, RunEnd


class _StrEnum(str, Enum):
    """``enum.StrEnum`` (Python 3.11) for 3.10: a member formats and prints as its value."""

    __str__ = str.__str__
    __format__ = str.__format__


class MissionName(_StrEnum):
    """The FS missions."""

    ACCELERATION = "acceleration"
    SKIDPAD = "skidpad"
    AUTOCROSS = "autocross"
    TRACKDRIVE = "trackdrive"
    EBS_TEST = "ebs_test"
    INSPECTION = "inspection"


class PathMode(_StrEnum):
    """The path a driving node follows: a mission's layout, the inspection sequence, or a
    layout of no FS kind (``custom``)."""

    ACCELERATION = "acceleration"
    SKIDPAD = "skidpad"
    AUTOCROSS = "autocross"
    TRACKDRIVE = "trackdrive"
    INSPECTION = "inspection"
    CUSTOM = "custom"


NAMES = tuple(MissionName)


def path_modes(*modes: PathMode) -> Any:
    """The type of a node's ``path_mode`` field that takes only ``modes`` of :class:`PathMode`
    (a value outside them fails validation naming the supported ones)."""
    def check(v: PathMode) -> PathMode:
        if v not in modes:
            raise ValueError(f"path mode {v.value!r} is not supported by this node "
                             f"(supported: {', '.join(m.value for m in modes)})")
        return v

    return Annotated[PathMode, AfterValidator(check)]


def get_mission(name: str) -> Mission:
    if name not in NAMES:
        raise KeyError(f"unknown mission {name!r}; known: {', '.join(NAMES)}")
    return importlib.import_module(f"fsactors.missions.{name}").MISSION


__all__ = ["Mission", "MissionName", "NAMES", "PathMode", "RunEnd", "get_mission", "path_modes"]
