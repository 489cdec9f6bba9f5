"""Pre-flight: every input of ``fsactors start`` and ``fsactors validate`` checked in the CLI's
own process, before Ray is imported or anything starts.

Each problem is one line naming the option (``--track: ...``) or the file, node and field
(``FILE: node 'sim': field 'params.track': ...``). The graph checked is the one a run builds
(:func:`fsactors.graph.loader.build_graph`: the mission's overlays, track and ``--set``), and the
files its parameters name are loaded with the loaders the nodes use, then checked against the
mission (:mod:`fsactors.sim.track_checks`).
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from pathlib import Path

from fsactors.app.mission_run import RunOptions, fault_problems
from fsactors.configs import data_file
from fsactors.graph.loader import NAMED_TRACKS, GraphRequest, build_graph
from fsactors.graph.spec import ConfigError, Graph
from fsactors.runtime.faults import Fault
from fsactors.sim.scenario import resolve_track
from fsactors.sim.track_checks import track_problems
from fsactors.sim.track_formats import TrackFormatError, load_track


def start_problems(opts: RunOptions) -> list[str]:
    """Everything wrong with the options of a run; an empty list means it may start. The output
    folder is probed only when nothing else is wrong."""
    problems = _time_problems(opts)
    faults = []
    for text in opts.faults:
        try:
            faults.append(Fault.parse(text))
        except ValueError as e:
            problems.append(f"--fault: {e}")
    if opts.graph_file is not None and not opts.graph_file.is_file():
        problems.append(f"--graph: no such file: {opts.graph_file}")
    if opts.track and (why := _track_spec_problem(opts.track)):
        problems.append(f"--track: {why}")
    if problems:
        return problems
    try:
        graph, _ = build_graph(opts)
    except ConfigError as e:
        return e.problems
    problems = fault_problems(graph, faults)
    problems += referenced_file_problems(graph, opts.seed, sim_track_label="--track" if opts.track else None)
    if not problems:
        problems += _out_problems(opts.out)
    return problems


def validate_problems(req: GraphRequest) -> tuple[Graph | None, list[str]]:
    """Check a graph as ``fsactors start`` resolves it (:func:`build_graph`: a graph file that
    names its ``mission`` gets that mission's node checks; one without is checked as a plain
    graph); returns the graph (None when it has problems) and one line per problem."""
    try:
        graph = build_graph(req)[0]
    except ConfigError as e:
        return None, e.problems
    problems = referenced_file_problems(graph, seed=0)
    return (None if problems else graph), problems


def referenced_file_problems(graph: Graph, seed: int, sim_track_label: str | None = None) -> list[str]:
    """The files a graph's parameters name (the simulator's track, the mapper's and the
    planner's layout, the synthetic camera's track), each loaded as its node loads it and
    checked. ``sim_track_label`` names the simulator's track in the message (e.g. the option
    it came from) instead of the graph's file, node and field."""
    problems: list[str] = []
    for name, ns in graph.spec.nodes.items():
        p = graph.params.get(name)
        where = f"{graph.path}: node {name!r}: field 'params."
        if ns.kind == "simulator":
            label = f"{sim_track_label}: " if sim_track_label else f"{where}track': "
            problems += [label + why for why in _sim_track_problems(p.track, p.mission, seed)]
        elif ns.kind == "mapper" and p.layout_path:
            problems += [f"{where}layout_path': {why}" for why in _layout_problems(_mapper_path(p.layout_path))]
        elif ns.kind == "planner" and p.layout_file:
            problems += [f"{where}layout_file': {why}" for why in _layout_problems(Path(p.layout_file))]
        elif ns.kind == "camera" and p.source == "sim" and p.track:
            problems += [f"{where}track': {why}" for why in _layout_problems(Path(p.track))]
    return problems


def _time_problems(opts: RunOptions) -> list[str]:
    """``--max-time``, ``--linger`` and ``--best-time`` (s): finite, and > 0, >= 0 and > 0
    (NaN compares false with any bound, so a plain range check would let it through)."""
    problems = []
    if opts.max_time_s is not None and not (math.isfinite(opts.max_time_s) and opts.max_time_s > 0):
        problems.append(f"--max-time: must be a finite number of seconds > 0, got {opts.max_time_s!r}")
    linger = opts.dashboard_linger_s
    if not (math.isfinite(linger) and linger >= 0):
        problems.append(f"--linger: must be a finite number of seconds >= 0, got {linger!r}")
    best = opts.best_time_s
    if best is not None and not (math.isfinite(best) and best > 0):
        problems.append(f"--best-time: must be a finite number of seconds > 0, got {best!r}")
    return problems


def _track_spec_problem(spec: str) -> str | None:
    """Syntax of ``--track``: a rule layout's name, ``generated[:SEED]`` or an existing file."""
    if spec in NAMED_TRACKS:
        return None
    if spec == "generated" or spec.startswith("generated:"):
        seed = spec.partition(":")[2]
        if spec != "generated" and not seed.isdigit():
            return f"generated:SEED needs a whole number >= 0 as SEED, got {seed!r}"
        return None
    p = Path(spec)
    if not p.exists():
        return f"track file not found: {spec}"
    if not p.is_file():
        return f"{spec}: not a file"
    return None


def _sim_track_problems(spec: str, mission: str, seed: int) -> list[str]:
    """The simulator's track resolved as the simulator resolves it, then checked for its mission."""
    try:
        track = resolve_track(spec, mission, seed)
    except (TrackFormatError, FileNotFoundError) as e:
        return [str(e)]
    except ValueError as e:  # a generated track's seed
        return [f"{spec}: {e}"]
    return [f"{spec}: {why}" for why in track_problems(track, mission)]


def _layout_problems(path: Path) -> list[str]:
    """A layout file (map frame) loaded as a node loads it; its geometry checked."""
    if not path.is_file():
        return [f"file not found: {path}"]
    try:
        track = load_track(path)
    except TrackFormatError as e:
        return [str(e)]
    return [f"{path}: {why}" for why in track_problems(track, None)]


def _mapper_path(layout_path: str) -> Path:
    """The mapper's reading of a relative ``layout_path``: the working directory, else the
    config search path (see :class:`fsactors.actors.mapper.MapperNode`)."""
    return data_file(layout_path)


def _out_problems(out: Path | None) -> list[str]:
    """The output folder: not a file, not under a file, and writable: created and probed with a
    temporary file, then what was created is removed again (the run makes it)."""
    if out is None:
        return []
    p = out.absolute()
    missing = [q for q in (p, *p.parents) if not q.exists()]  # deepest first
    existing = p.parents[len(missing) - 1] if missing else p
    if not existing.is_dir():
        what = "is a file" if existing == p else f"lies under {existing}, a file"
        return [f"--out: {out} {what}, not a folder"]
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        return [f"--out: cannot write to {out}: {e.strerror or e}"]
    finally:
        for q in missing:
            with contextlib.suppress(OSError):
                q.rmdir()
    return []
