"""A campaign's runs: every combination of its spec, each with a stable id (what ``--resume``
and ``--baseline`` match runs by), checked as ``fsactors start`` checks its options."""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fsactors.campaign.spec import CampaignSpec, MissionEntry, int_ranges
from fsactors.graph.spec import ConfigError
from fsactors.runtime.faults import Fault

TRACK_SUFFIXES = (".csv", ".yaml", ".yml")
NAMED = ("default", "skidpad", "acceleration", "generated")
HOST_KILLING = ("crash", "hang")  # faults that take their host's process down (or stall it)


@dataclass(frozen=True)
class Run:
    """One run. ``track``: as ``run_mission`` takes it (a file's absolute path); ``label``:
    the track's name in the id (a file's name); ``params``: sorted (key, value) pairs."""

    mission: str
    track: str
    label: str
    seed: int
    perception: str = "model"
    params: tuple[tuple[str, Any], ...] = ()
    faults: tuple[str, ...] = ()
    runtime: str = "inprocess"
    setup: tuple[str, ...] = ()  # --set values of every run of the campaign (not in the id)

    @property
    def id(self) -> str:
        """``mission/track/perception/sSEED[/k=v,...][/faults]``: the same run in another
        campaign (another runtime included) has the same id."""
        parts = [self.mission, self.label, self.perception, f"s{self.seed}"]
        if self.params:
            parts.append(",".join(f"{k}={json.dumps(v)}" for k, v in self.params))
        if self.faults:
            parts.append("+".join(self.faults))
        return "/".join(parts)

    @property
    def folder(self) -> str:
        """A folder name for the run: its id made safe, and short, with a hash of the id."""
        safe = re.sub(r"[^A-Za-z0-9_.=+-]+", "_", self.id.replace("/", "__"))[:120]
        return f"{safe}-{hashlib.blake2b(self.id.encode(), digest_size=4).hexdigest()}"

    @property
    def sets(self) -> tuple[str, ...]:
        """The setup's and the parameters' ``--set`` values (the parameters last: they win)."""
        return self.setup + tuple(f"{k}={json.dumps(v)}" for k, v in self.params)


def runtime_for(wanted: str, faults: tuple[str, ...]) -> str:
    """``auto``: in process, unless a fault would take the process down with it (``crash``,
    ``hang``: the actor layout survives them, and the AS reacts)."""
    if wanted != "auto":
        return wanted
    kinds = {Fault.parse(f).kind for f in faults}
    return "actors" if kinds & set(HOST_KILLING) else "inprocess"


def expand_tracks(entries: list[str], base: Path) -> list[tuple[str, str]]:
    """(track for run_mission, label) per entry: names as they are, ``generated:A-B`` one per
    seed, a file by its path, a folder by each track file in it. ConfigError for a path that
    is missing, or two files of one name."""
    out: list[tuple[str, str]] = []
    files: dict[str, Path] = {}
    problems: list[str] = []

    def add_file(p: Path) -> None:
        if p.name in files and files[p.name] != p:
            problems.append(f"tracks: {p}: a track of this name is also in {files[p.name].parent}")
            return
        files[p.name] = p
        out.append((str(p), p.name))

    for e in entries:
        if e in NAMED:
            out.append((e, e))
        elif e.startswith("generated:"):
            try:
                seeds = int_ranges([e.partition(":")[2]], f"tracks: {e}")
            except ValueError as err:
                problems.append(str(err))
                continue
            out += [(f"generated:{s}", f"generated:{s}") for s in seeds]
        else:
            p = (base / e).resolve()
            if p.is_dir():
                found = sorted(f for f in p.iterdir() if f.suffix.lower() in TRACK_SUFFIXES)
                if not found:
                    problems.append(f"tracks: {e}: no track files (.csv, .yaml, .yml) in it")
                for f in found:
                    add_file(f)
            elif p.is_file():
                add_file(p)
            else:
                problems.append(f"tracks: {e}: no such file or folder")
    if problems:
        raise ConfigError(problems)
    return list(dict.fromkeys(out))


def expand(spec: CampaignSpec, base: Path, runtime: str | None = None,
           sets: tuple[str, ...] = ()) -> list[Run]:
    """Every run of ``spec`` (relative paths from ``base``), grid first, then ``include``;
    ``runtime`` overrides the spec's, ``sets`` go after the spec's. ConfigError for bad tracks,
    faults or sets."""
    from fsactors.graph.loader import parse_set

    wanted = runtime or spec.runtime
    setup = tuple(spec.sets) + tuple(sets)
    problems = []
    for text in setup:
        try:
            parse_set(text)
        except ValueError as e:
            problems.append(f"sets: {e}")
    for f in {f for fs in spec.fault_sets for f in fs} | {f for r in spec.include for f in r.faults}:
        try:
            Fault.parse(f)
        except ValueError as e:
            problems.append(f"faults: {e}")
    if problems:
        raise ConfigError(problems)
    keys = sorted(spec.params)
    grid = [tuple(zip(keys, values)) for values in itertools.product(*(spec.params[k] for k in keys))]
    runs: list[Run] = []
    for m in spec.missions:
        name, tracks = (m.name, m.tracks) if isinstance(m, MissionEntry) else (m, spec.tracks)
        for (track, label), perception, params, faults, seed in itertools.product(
                expand_tracks(tracks, base), spec.perception, grid, spec.fault_sets, spec.seed_list):
            runs.append(Run(name, track, label, seed, perception, params, faults,
                            runtime_for(wanted, faults), setup))
    for r in spec.include:
        found = expand_tracks([r.track], base)
        if len(found) != 1:
            raise ConfigError([f"include: {r.track}: names {len(found)} tracks, not one"])
        (track, label), = found
        faults = tuple(r.faults)
        runs.append(Run(r.mission, track, label, r.seed, r.perception, tuple(sorted(r.params.items())),
                        faults, runtime_for(runtime or r.runtime or spec.runtime, faults), setup))
    seen: dict[str, Run] = {}
    for r in runs:  # one id per run: a repeat would overwrite the other's row and folder
        seen.setdefault(r.id, r)
    return list(seen.values())


def check_runs(runs: list[Run]) -> list[str]:
    """What ``fsactors start`` would refuse in each distinct run setup (the graph, its ``--set``
    values, the faults' nodes, the track against the mission), one line each, named by run."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.app.preflight import start_problems

    problems: list[str] = []
    checked: set[tuple] = set()
    for r in runs:
        key = (r.mission, r.track, r.perception, r.params, r.faults, r.setup,
               r.seed if r.track == "generated" else None)
        if key in checked:
            continue
        checked.add(key)
        opts = RunOptions(mission=r.mission, track=r.track, seed=r.seed, perception=r.perception,
                          sets=r.sets, faults=r.faults)
        problems += [f"{r.id}: {p}" for p in start_problems(opts)]
    return problems
