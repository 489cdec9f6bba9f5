"""Replay a recorded run: the recorded outputs of some nodes (by default the simulator, i.e. every
sensor) stand in for those nodes, the rest of the graph runs again in lockstep, and every output
is compared with the recording. Unchanged nodes reproduce their recorded outputs exactly; a team
that changed perception or planning sees where its outputs start to differ."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fsactors.graph.spec import ConfigError
from fsactors.graph.validate import validate_graph
from fsactors.messages import digest
from fsactors.runtime.driver import Driver
from fsactors.runtime.runs import cleanup_run, make_run
from fsactors.recording.mcap_records import recorded_by_driver
from fsactors.recording.recorder import Recorder
from fsactors.recording.replay_io import read_raw, read_run_metadata


class ReplayError(Exception):
    """A recording that cannot be replayed (one clear line for the user)."""


@dataclass
class TopicDiff:
    recorded: int
    replayed: int
    first_difference: int | None  # index of the first differing message, None if identical


@dataclass
class ReplayResult:
    steps: int
    replaced: tuple[str, ...]
    topics: dict[str, TopicDiff] = field(default_factory=dict)

    @property
    def identical(self) -> bool:
        return all(d.first_difference is None for d in self.topics.values())


def _digests(path: Path, skip: set[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for topic, _, msg in read_raw(path):
        if topic.partition("/")[0] not in skip and not topic.endswith("/heartbeat"):
            out.setdefault(topic, []).append(digest(msg))
    return out


def replay(recording: str | Path, replace: tuple[str, ...] = ("sim",), out: str | Path | None = None,
           params: dict[str, dict[str, Any]] | None = None) -> ReplayResult:
    """Re-run the graph of ``recording`` with ``replace``'s outputs taken from it; ``params``
    overrides node parameters (``{node: {param: value}}``) for what-if runs."""
    recording = Path(recording)
    if not recording.is_file():
        raise ReplayError(f"recording not found: {recording}")
    meta = read_run_metadata(recording)
    if "graph" not in meta:
        raise ReplayError(f"{recording}: no fsactors run metadata (not recorded by fsactors start?)")
    if meta.get("clock") != "lockstep":
        raise ReplayError(f"{recording}: only lockstep recordings replay exactly")
    data = json.loads(meta["graph"])
    for node, values in (params or {}).items():
        data["nodes"][node].setdefault("params", {}).update(values)
    try:
        graph = validate_graph(data, Path(meta.get("graph_path", recording)))
    except ConfigError as e:
        raise ReplayError("recorded graph is invalid:\n" + "\n".join(e.problems)) from None
    unknown = [n for n in replace if n not in graph.spec.nodes]
    if unknown:
        raise ReplayError(f"--replace names no node of the recorded graph: {', '.join(unknown)}")
    step_s = float(meta["step_s"])
    last_t = max((t for _, t, _ in read_raw(recording, topics={"master/as_status"})), default=0.0)
    steps = round(last_t / step_s)
    out = Path(out or recording.with_name("replay"))
    out.mkdir(parents=True, exist_ok=True)
    run = make_run(graph, seed=int(meta.get("seed", 0)), record_mcap=True, replay=str(recording),
                   replayed=tuple(replace), run_dir=str(out.resolve()))
    rec = Recorder(out / "replay.mcap", metadata={**meta, "replay_of": str(recording)})
    write = rec.callback(step_s, raw=lambda: driver.last_raw, flush_each=False,
                         topics=recorded_by_driver(graph))  # the hosts record the rest
    driver = Driver(graph, data, run, on_message=write, on_drained=rec.on_drained,
                    on_records=rec.append)
    try:
        driver.start()
        driver.run_lockstep(lambda d: False, steps * step_s)
    finally:
        driver.shutdown()
        cleanup_run(run)
        rec.close()
    before = _digests(recording, set(replace))
    after = _digests(out / "replay.mcap", set(replace))
    result = ReplayResult(steps=driver.stats.steps, replaced=tuple(replace))
    for topic in sorted(before):
        a, b = before[topic], after.get(topic, [])
        n = min(len(a), len(b))
        first = next((i for i in range(n) if a[i] != b[i]), None)
        if first is None and len(b) < len(a) - 3:  # the recording may run ahead by a few steps
            first = len(b)
        result.topics[topic] = TopicDiff(len(a), len(b), first)
    return result
