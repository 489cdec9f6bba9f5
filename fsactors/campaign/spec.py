"""The campaign file (YAML), validated before anything runs.

::

    name: nightly                  # the results folder's default name
    missions: [autocross, {name: skidpad, tracks: [default]}]  # a mission's own tracks
    tracks: [generated:100-119, ../shared/tracks/, my.csv, default]
    seeds: [0, 1, "5-9"]
    perception: [model]            # model | vision
    params: {planner.v_max: [8.0, 10.0]}    # --set keys, each with its values (the sweep)
    sets: [controller.lookahead_gain=0.4]   # --set for every run: the setup under test
    faults: [[], [controller:nan@10.5]]     # fault sets (--fault syntax), [] = none
    include: [{mission: skidpad, seed: 3, faults: [ekf:crash@10.5]}]  # runs beside the grid
    max_time_s: 60                 # run seconds (simulated), the missions' own limit if unset
    timeout_s: 600                 # wall s per run, then it is stopped and recorded as failed
    runtime: auto                  # auto | inprocess | actors
    record: failed                 # failed | none | all: which runs keep run.mcap

Tracks: a rule layout's name (``skidpad``, ``acceleration``, ``default``: the mission's own),
``generated`` (seeded by the run's seed), ``generated:N`` or ``generated:A-B``, a track file, or
a folder (every ``.csv``/``.yaml``/``.yml`` in it); relative paths from the spec file's folder.

A run is named by its mission, track, perception, seed, ``params`` values and faults; ``sets``
(and ``fsactors campaign --set``) are not in the name: they are the setup the campaign tries,
so a campaign with other ``sets`` compares run by run with a baseline made without them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fsactors.graph.spec import ConfigError

RUNTIMES = ("auto", "inprocess", "actors")


def int_ranges(values: list[int | str], what: str) -> list[int]:
    """``[0, 1, "5-9"]`` → ``[0, 1, 5, 6, 7, 8, 9]`` (each >= 0, no repeats)."""
    out: list[int] = []
    for v in values:
        if isinstance(v, bool):
            raise ValueError(f"{what}: {v!r} is not a whole number")
        if isinstance(v, int):
            lo = hi = v
        else:
            a, sep, b = str(v).partition("-")
            if not (a.strip().isdigit() and (not sep or b.strip().isdigit())):
                raise ValueError(f"{what}: {v!r} is neither a whole number nor a range A-B")
            lo, hi = int(a), int(b) if sep else int(a)
            if hi < lo:
                raise ValueError(f"{what}: range {v!r} runs backwards")
        if lo < 0:
            raise ValueError(f"{what}: {v!r} is negative")
        out += [i for i in range(lo, hi + 1) if i not in out]
    return out


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class MissionEntry(_Strict):
    """A mission with tracks of its own (instead of the campaign's ``tracks``)."""

    name: str
    tracks: list[str] = Field(min_length=1)


class RunEntry(_Strict):
    """One run beside the grid; what it leaves out is the campaign's first value."""

    mission: str
    track: str = "default"
    seed: int = Field(0, ge=0)
    perception: Literal["model", "vision"] = "model"
    params: dict[str, Any] = Field(default_factory=dict)
    faults: list[str] = Field(default_factory=list)
    runtime: Literal["auto", "inprocess", "actors"] | None = None


class CampaignSpec(_Strict):
    """A campaign file's content (see the module's doc)."""

    name: str = Field("campaign", pattern=r"^[A-Za-z0-9_.-]+$")
    missions: list[str | MissionEntry] = Field(min_length=1)
    tracks: list[str] = Field(default_factory=lambda: ["default"], min_length=1)
    seeds: list[int | str] = Field(default_factory=lambda: [0], min_length=1)
    perception: list[Literal["model", "vision"]] = Field(default_factory=lambda: ["model"], min_length=1)
    params: dict[str, list[Any]] = Field(default_factory=dict)
    sets: list[str] = Field(default_factory=list)
    faults: list[list[str] | str] = Field(default_factory=lambda: [[]], min_length=1)
    include: list[RunEntry] = Field(default_factory=list)
    max_time_s: float | None = Field(None, gt=0)
    timeout_s: float = Field(600.0, gt=0)
    runtime: Literal["auto", "inprocess", "actors"] = "auto"
    record: Literal["failed", "none", "all"] = "failed"

    @field_validator("seeds")
    @classmethod
    def _seed_ranges(cls, v: list[int | str]) -> list[int | str]:
        int_ranges(v, "seeds")
        return v

    @field_validator("params")
    @classmethod
    def _param_lists(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for key, values in v.items():
            node, dot, param = key.partition(".")
            if not (node and dot and param) or "." in param:
                raise ValueError(f"{key!r}: expected NODE.PARAM")
            if not values:
                raise ValueError(f"{key!r}: needs at least one value")
        return v

    @field_validator("max_time_s", "timeout_s")
    @classmethod
    def _finite(cls, v: float | None) -> float | None:
        if v is not None and not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @property
    def seed_list(self) -> list[int]:
        return int_ranges(self.seeds, "seeds")

    @property
    def fault_sets(self) -> list[tuple[str, ...]]:
        """Each entry of ``faults`` as a tuple (a single string is a set of one)."""
        return [tuple([f] if isinstance(f, str) and f else [] if isinstance(f, str) else f)
                for f in self.faults]


def load_spec(path: Path) -> CampaignSpec:
    """The campaign file at ``path``; ConfigError with one line per problem (file and field)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as e:
        raise ConfigError([f"{path}: cannot read: {e.strerror or e}"]) from None
    except yaml.YAMLError as e:
        raise ConfigError([f"{path}: not YAML: {getattr(e, 'problem', e)}"]) from None
    if not isinstance(data, dict):
        raise ConfigError([f"{path}: expected a mapping (missions:, tracks:, seeds:, ...)"])
    try:
        return CampaignSpec.model_validate(data)
    except ValidationError as e:
        raise ConfigError([f"{path}: field '{'.'.join(map(str, err['loc']))}': "
                           f"{err['msg'].removeprefix('Value error, ')}"
                           for err in e.errors()]) from None
