"""Export a recording as a ROS 2 bag: CDR-encoded messages in rosbag2's MCAP layout, which
``ros2 bag play`` and the ROS 2 tools read without fsactors (and without ROS installed here).

The messages come from the recording's raw channel (:func:`~fsactors.recording.replay_io.read_raw`,
through the ``mcap`` library's reader: chunked or not, a file cut short by a crash reads up to
its last whole message), become ROS 2 messages as :mod:`fsactors.recording.ros2_convert` maps
them (IMU, GNSS fix, odometry and ``/tf`` of the estimate and the truth, cone arrays, Ackermann
commands), and are written in log-time order, as a player publishes them.

The bag is a folder: ``<name>_0.mcap`` (schemas ``ros2msg``, messages ``cdr``, chunked and zstd
compressed by ``mcap-ros2-support``'s writer) and the ``metadata.yaml`` that ``ros2 bag play
<folder>`` reads (rosbag2 bag format version 5, storage ``mcap``).
"""

from __future__ import annotations

import contextlib
import heapq
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import yaml
from mcap.records import Schema
from mcap_ros2.writer import Writer

from fsactors import messages as m
from fsactors.recording import ros2_msgs as rm
from fsactors.recording.recorder import RAW_PREFIX, ReadStats
from fsactors.recording.replay_io import read_raw
from fsactors.recording.ros2_convert import CONVERTERS, to_ros2

BAG_VERSION = 5  # rosbag2's metadata.yaml format of Humble, which later distros still read
HORIZON_NS = 1_000_000_000  # how far (log time) a message may come after newer ones and still
# be written in order: the hosts send their records every 0.1 s of run clock


class Ros2ExportError(Exception):
    """A recording that cannot be exported, or an output that cannot be written (one line)."""


@dataclass
class ExportResult:
    """What an export wrote: the bag folder, its MCAP file, messages per ROS 2 topic (with its
    type), and what the read of the recording saw (``source.truncated``: the file ended early,
    ``source.bad``: undecodable records skipped)."""

    bag_dir: Path
    mcap: Path
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    source: ReadStats = field(default_factory=ReadStats)


class _BagWriter:
    """CDR messages into an MCAP file in log-time order (each held until the recording is
    ``HORIZON_NS`` past it), counting them per topic."""

    def __init__(self, stream: Any):
        self._writer = Writer(stream)
        self._schemas: dict[str, Schema] = {}
        self._held: list[tuple[int, int, str, str, dict[str, Any]]] = []
        self._seq = 0
        self.newest = -1
        self.oldest = -1
        self.topics: dict[str, tuple[str, int]] = {}

    def add(self, topic: str, type_name: str, log_ns: int, payload: dict[str, Any]) -> None:
        heapq.heappush(self._held, (log_ns, self._seq, topic, type_name, payload))
        self._seq += 1
        self.newest = max(self.newest, log_ns)
        while self._held[0][0] <= self.newest - HORIZON_NS:
            self._write(*heapq.heappop(self._held))

    def _write(self, log_ns: int, _seq: int, topic: str, type_name: str,
               payload: dict[str, Any]) -> None:
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._writer.register_msgdef(
                type_name, rm.schema_text(type_name))
        _, n = self.topics.get(topic, (type_name, 0))
        self.topics[topic] = (type_name, n + 1)
        self.oldest = log_ns if self.oldest < 0 else min(self.oldest, log_ns)
        self._writer.write_message(topic, schema, payload, log_time=log_ns, publish_time=log_ns,
                                   sequence=n)

    def finish(self) -> None:
        while self._held:
            self._write(*heapq.heappop(self._held))
        self._writer.finish()


def bag_metadata(mcap_name: str, topics: dict[str, tuple[str, int]], start_ns: int,
                 end_ns: int) -> dict[str, Any]:
    """rosbag2's ``metadata.yaml`` content for one MCAP file of ``topics`` (topic → type,
    messages) logged from ``start_ns`` to ``end_ns``."""
    count = sum(n for _, n in topics.values())

    def span() -> dict[str, Any]:  # a new dict each time: no YAML anchors in the file
        return {"starting_time": {"nanoseconds_since_epoch": start_ns},
                "duration": {"nanoseconds": end_ns - start_ns}}

    return {"rosbag2_bagfile_information": {
        "version": BAG_VERSION, "storage_identifier": "mcap",
        "relative_file_paths": [mcap_name], **span(), "message_count": count,
        "topics_with_message_count": [
            # no recorded QoS offers (the MCAP channels have none either): the player
            # publishes with rosbag2's default profile
            {"topic_metadata": {"name": topic, "type": type_name, "serialization_format": "cdr",
                                "offered_qos_profiles": ""},
             "message_count": n} for topic, (type_name, n) in sorted(topics.items())],
        "compression_format": "", "compression_mode": "",
        "files": [{"path": mcap_name, **span(), "message_count": count}]}}


def export_ros2(recording: str | Path, out_dir: str | Path | None = None) -> ExportResult:
    """Write the ROS 2 bag of ``recording`` (an fsactors MCAP recording) to the folder
    ``out_dir`` (default: ``ros2/`` beside the recording), replacing an earlier export there.

    Raises :class:`Ros2ExportError` for a missing or non-MCAP file, a recording without the
    raw channel or without any message the export maps, and an output that cannot be written;
    an earlier export in ``out_dir`` is then left as it was.
    """
    recording = Path(recording)
    if not recording.is_file():
        raise Ros2ExportError(f"recording not found: {recording}")
    out = Path(out_dir) if out_dir is not None else recording.parent / "ros2"
    if out.exists() and not out.is_dir():
        raise Ros2ExportError(f"--out: {out} is a file, not a folder for the bag")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise Ros2ExportError(f"--out: cannot create {out}: {e.strerror or e}") from None
    result = ExportResult(out, out / f"{out.resolve().name}_0.mcap")
    part = result.mcap.with_name(result.mcap.name + ".part")
    try:
        _write_bag(recording, result, part)
    except BaseException:  # (a KeyboardInterrupt too) no partial bag is left behind
        part.unlink(missing_ok=True)
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    return result


def _write_bag(recording: Path, result: ExportResult, part: Path) -> None:
    """Convert into ``part``, then move it to ``result.mcap`` and write the metadata.yaml."""
    try:
        with open(part, "wb") as f:
            bag = _BagWriter(f)
            for topic, t_s, msg in _read(recording, result.source):
                for payload in to_ros2(topic, msg, round(t_s * 1e9)):
                    bag.add(*payload)
            bag.finish()
        _check_source(recording, result.source, bag.topics)
        os.replace(part, result.mcap)
        meta = bag_metadata(result.mcap.name, bag.topics, max(bag.oldest, 0), bag.newest)
        (result.bag_dir / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    except OSError as e:
        raise Ros2ExportError(f"--out: cannot write the bag in {result.bag_dir}: "
                              f"{e.strerror or e}") from None
    result.topics = bag.topics


def _read(recording: Path, stats: ReadStats) -> Iterator[tuple[str, float, m.Message]]:
    """The recording's raw messages; Ros2ExportError for a file that is not MCAP or unreadable."""
    try:
        yield from read_raw(recording, stats=stats)
    except ValueError as e:  # the reader's: not an MCAP file
        raise Ros2ExportError(str(e)) from None
    except OSError as e:
        raise Ros2ExportError(f"cannot read {recording}: {e.strerror or e}") from None


def _check_source(recording: Path, source: ReadStats, written: dict[str, Any]) -> None:
    """Ros2ExportError unless the recording had raw messages of a class the export maps."""
    if not any(topic.startswith(RAW_PREFIX + "/") for topic in source.counts):
        raise Ros2ExportError(f"{recording}: no {RAW_PREFIX}/ channel (recorded without the "
                              "raw messages, or not an fsactors recording)")
    if not written:
        names = ", ".join(sorted(cls.__name__ for cls in CONVERTERS))
        raise Ros2ExportError(f"{recording}: no message to export (none of {names})")
