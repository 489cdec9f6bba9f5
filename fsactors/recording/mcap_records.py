"""MCAP records of fsactors messages, made where the messages are, and the one file they go to.

A run's hosts encode their own outputs (:class:`RecordEncoder`): each holds the message objects
already (and mostly their pickles, made for the data plane), so nothing is pickled for the
driver only to be unpickled there, and the conversion runs in parallel across the hosts. A host
sends what it encoded in a record period to the driver as one blob of whole MCAP records plus a
small summary (:meth:`RecordEncoder.take`), which the driver's :class:`McapFile` appends as it
comes. Each encoder defines its own Schema and Channel records
inline, before their first message, with ids from a range of its own (``first_id``, one range
per host incarnation), so blobs from any number of hosts make one valid file, and the driver
needs the definitions only for the summary.

The file is unchunked and append-only: a crash leaves a readable prefix (only the summary and
footer are missing); see :mod:`fsactors.recording.recorder`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import pickle
import struct
import zlib
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

from fsactors import messages as m
from fsactors.recording import foxglove as fx
from fsactors.recording import generic_json as gj
from fsactors.recording.generic_json import fields_json

log = logging.getLogger("fsactors.recorder")
RAW_PREFIX = "/fsactors/raw"
RAW_ENCODING = "pickle"
IDS_PER_ENCODER = 1000  # schema and channel ids an encoder may define, from its first_id
MAX_ID = 0xFFFF  # schema and channel ids are uint16


def encoder_ids(incarnation: int) -> int:
    """The first id of a run's ``incarnation``-th host encoder (0, 1, ...; the ids below
    ``IDS_PER_ENCODER`` are the driver's own encoder's). ValueError when the ids run out."""
    first = 1 + IDS_PER_ENCODER * (incarnation + 1)
    if first + IDS_PER_ENCODER - 1 > MAX_ID:
        raise ValueError(f"MCAP ids run out at {incarnation} host incarnations in one recording")
    return first


# A Message record's head: opcode 0x05, content length, channel id, sequence, log and publish
# time (ns); the data follows.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_CONTENT = _MESSAGE_HEAD.size - 9  # the content's fixed part (after opcode and length)
_BUFFER_BYTES = 1 << 20  # the file's buffer

# Messages that view shared memory (camera frames): their topics go to the driver, which records
# them (the camera's host would pay each frame's JPEG encoding in its loop).
RECORDED_BY_DRIVER = (m.StereoFrame,)


def raw_topic(topic: str) -> str:
    """MCAP topic of the lossless pickle channel of fsactors ``topic``."""
    return RAW_PREFIX + fx.mcap_topic(topic)


def recorded_by_driver(graph: Any) -> frozenset[str]:
    """The topics of ``graph`` (a validated Graph) whose messages the driver records."""
    return frozenset(f"{n}/{port}" for n in graph.order
                     for port, cls in graph.node_class(n).outputs.items()
                     if isinstance(cls, type) and issubclass(cls, RECORDED_BY_DRIVER))


def time_ns(t_s: float) -> int:
    """Run-clock seconds as MCAP nanoseconds (ValueError unless finite and >= 0)."""
    if not isinstance(t_s, (int, float)) or not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"log_time_s must be a finite number >= 0, got {t_s!r}")
    return round(t_s * 1e9)


def publish_ns(stamp: Any, log_ns: int) -> int:
    """Publish time (ns) of a message stamped ``stamp`` (s): its log time where the stamp is not
    a finite number >= 0."""
    ok = isinstance(stamp, (int, float)) and math.isfinite(stamp) and stamp >= 0
    return round(stamp * 1e9) if ok else log_ns


def _record(rec: Schema | Channel) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


class RecordEncoder:
    """Encodes messages as MCAP records: JSON for Foxglove (see :mod:`fsactors.recording.foxglove`)
    and, with ``raw``, the pickle for replay (camera frames only with ``raw_images``).

    Ids ``first_id`` to ``first_id + IDS_PER_ENCODER - 1`` are this encoder's. :meth:`take`
    hands over the records made since the last take, with the Foxglove conversions that failed
    (the raw copy is still kept); ``last_error`` is the latest. Not thread-safe.
    """

    def __init__(self, first_id: int = 1, raw: bool = True, raw_images: bool = False):
        if not 1 <= first_id <= MAX_ID - IDS_PER_ENCODER + 1:
            raise ValueError(f"first_id must be in 1..{MAX_ID - IDS_PER_ENCODER + 1}, got {first_id}")
        self.raw, self.raw_images = raw, raw_images
        self.last_error = ""
        self._end = first_id + IDS_PER_ENCODER
        self._next = {"schema": first_id, "channel": first_id}
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}  # (MCAP topic, schema name) → id
        self._plans: dict[str, tuple[type, int | None, int | None]] = {}  # topic → _plan
        self._seq: dict[int, int] = {}  # channel id → messages encoded (the next sequence)
        self._reset()

    def _reset(self) -> None:
        self._out: list[bytes] = []
        self._defs: list[Schema | Channel] = []
        self._by_channel: dict[int, int] = {}
        self._by_topic: dict[str, int] = {}
        self._new_errors: dict[str, int] = {}
        self._t = [-1, -1]  # least and greatest log time (ns)

    def _id(self, kind: str) -> int:
        i = self._next[kind]
        if i >= self._end:
            raise ValueError(f"more than {IDS_PER_ENCODER} MCAP {kind}s from one recorder")
        self._next[kind] = i + 1
        return i

    def _define(self, rec: Schema | Channel) -> None:
        self._out.append(_record(rec))
        self._defs.append(rec)

    def _channel(self, topic: str, schema_name: str, schema: dict[str, Any] | None,
                 encoding: str) -> int:
        key = (topic, schema_name)
        cid = self._channels.get(key)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = self._schemas.get(schema_name, 0)
                if not sid:
                    sid = self._id("schema")
                    self._define(Schema(id=sid, name=schema_name, encoding="jsonschema",
                                        data=json.dumps(schema).encode()))
                    self._schemas[schema_name] = sid
            cid = self._id("channel")
            self._define(Channel(id=cid, topic=topic, message_encoding=encoding, metadata={},
                                 schema_id=sid))
            self._channels[key] = cid
            self._seq[cid] = 0
        return cid

    def _plan(self, topic: str, cls: type) -> tuple[type, int | None, int | None]:
        """``(cls, JSON channel, raw channel)`` for ``topic``'s messages of class ``cls``: its
        JSON channel where the class has no Foxglove converter (else None: each message says
        its own), and its raw channel (None where those are not kept)."""
        json_cid = None
        if cls not in fx.CONVERTERS:
            schema = gj.dataclass_schema(cls)
            json_cid = self._channel(fx.mcap_topic(topic), schema["title"], schema, "json")
        keep_raw = self.raw and (self.raw_images or cls is not m.StereoFrame)
        raw_cid = self._channel(raw_topic(topic), "", None, RAW_ENCODING) if keep_raw else None
        plan = self._plans[topic] = (cls, json_cid, raw_cid)
        return plan

    def _failed(self, topic: str, e: Exception) -> None:
        self._new_errors[topic] = self._new_errors.get(topic, 0) + 1
        self.last_error = f"{topic}: {type(e).__name__}: {e}"
        log.warning("not recorded for Foxglove: %s", self.last_error)

    def encode(self, topic: str, msg: m.Message, log_ns: int, raw: bytes | None = None) -> None:
        """The records of ``msg`` published on fsactors ``topic``, logged at ``log_ns``; ``raw``:
        its pickle if at hand (else it is pickled here). A message whose conversion fails is
        counted as an error and kept raw (not at all if its channels cannot be defined)."""
        stamp = msg.stamp
        pub_ns = round(stamp * 1e9) if type(stamp) is float and 0.0 <= stamp < math.inf \
            else publish_ns(stamp, log_ns)
        plan = self._plans.get(topic)
        if plan is None or plan[0] is not type(msg):
            try:
                plan = self._plan(topic, type(msg))
            except ValueError as e:  # out of ids
                self._failed(topic, e)
                return
        _, json_cid, raw_cid = plan
        try:
            if json_cid is not None:  # one JSON message of the dataclass, channel known
                records = [(json_cid, fields_json(msg))]
            else:
                records = [(self._channel(e.topic, e.schema_name, e.schema, "json"),
                            gj.payload_bytes(e)) for e in fx.to_foxglove(topic, msg)]
        except Exception as e:  # noqa: BLE001 - never let a bad message stop the recording
            records = []
            self._failed(topic, e)
        if raw_cid is not None:
            records.append((raw_cid, raw if raw is not None else pickle.dumps(msg, protocol=5)))
        out, seq_of, by_channel, pack = self._out, self._seq, self._by_channel, _MESSAGE_HEAD.pack
        for cid, data in records:
            seq = seq_of[cid]
            seq_of[cid] = seq + 1
            by_channel[cid] = by_channel.get(cid, 0) + 1
            out += (pack(0x05, _MESSAGE_CONTENT + len(data), cid, seq, log_ns, pub_ns), data)
        by_topic = self._by_topic
        by_topic[topic] = by_topic.get(topic, 0) + 1
        t = self._t
        if log_ns > t[1]:
            t[1] = log_ns
            if t[0] < 0:
                t[0] = log_ns
        elif log_ns < t[0]:
            t[0] = log_ns

    def take(self) -> tuple[tuple[Any, ...], list[bytes]]:
        """What was encoded since the last take: ``(summary, chunks)``, the chunks being whole
        records to write in order and the summary ``(definitions, messages per channel,
        messages per topic, conversion errors per topic, last error, least and greatest log
        time ns)``, for :meth:`McapFile.add`."""
        summary = (self._defs, self._by_channel, self._by_topic, self._new_errors,
                   self.last_error if self._new_errors else "", self._t[0], self._t[1])
        chunks = self._out
        self._reset()
        return summary, chunks


class McapFile:
    """An unchunked MCAP file written append-only: header and ``metadata`` (name
    ``metadata_name``) first, then whole records as :meth:`add` is given them; :meth:`close`
    writes the summary (schemas, channels, statistics, metadata index) and footer."""

    def __init__(self, path: Any, metadata: dict[str, str] | None = None,
                 metadata_name: str = "fsactors.run"):
        self._file = open(path, "wb", buffering=_BUFFER_BYTES)  # noqa: SIM115 - closed in close()
        b = RecordBuilder()
        Header(profile="", library="fsactors").write(b)
        self._file.write(MCAP0_MAGIC + b.end())
        self._meta_index: list[MetadataIndex] = []
        if metadata:
            offset = self._file.tell()
            Metadata(name=metadata_name, metadata={str(k): str(v) for k, v in metadata.items()}
                     ).write(b)
            data = b.end()
            self._file.write(data)
            self._meta_index.append(MetadataIndex(offset=offset, length=len(data),
                                                  name=metadata_name))
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.channel_counts: dict[int, int] = {}
        self._t = [-1, -1]
        self.closed = False

    def fileno(self) -> int:
        return self._file.fileno()

    def _define(self, defs: list[Schema | Channel]) -> None:
        tables = [self.schemas if isinstance(rec, Schema) else self.channels for rec in defs]
        for rec, table in zip(defs, tables):
            old = table.get(rec.id)
            if old is not None and old != rec:
                raise ValueError(f"MCAP {type(rec).__name__.lower()} id {rec.id} defined twice "
                                 f"({old} and {rec})")
        for rec, table in zip(defs, tables):
            table[rec.id] = rec

    def add(self, summary: tuple[Any, ...], chunks: list[bytes] | bytes) -> None:
        """Append one :meth:`RecordEncoder.take` (``chunks`` joined or not). ValueError (and
        nothing written) if it redefines an id differently."""
        if self.closed:
            raise ValueError("MCAP file is closed")
        defs, by_channel, _, _, _, t0, t1 = summary
        if defs:
            self._define(defs)
        if isinstance(chunks, (bytes, bytearray, memoryview)):
            self._file.write(chunks)
        else:
            self._file.writelines(chunks)
        counts = self.channel_counts
        for cid, n in by_channel.items():
            counts[cid] = counts.get(cid, 0) + n
        t = self._t
        if t0 >= 0 and (t[0] < 0 or t0 < t[0]):
            t[0] = t0
        if t1 > t[1]:
            t[1] = t1

    def flush(self) -> None:
        self._file.flush()

    def close(self, fsync: bool = False) -> None:
        """Write the summary and footer and close the file (idempotent); ``fsync``: and wait
        for the disk."""
        if self.closed:
            return
        self.closed = True
        try:
            b = RecordBuilder()
            DataEnd(data_section_crc=0).write(b)
            self._file.write(b.end())
            start = self._file.tell()
            offsets = []
            groups = [(Opcode.SCHEMA, [self.schemas[i] for i in sorted(self.schemas)]),
                      (Opcode.CHANNEL, [self.channels[i] for i in sorted(self.channels)]),
                      (Opcode.STATISTICS, [self._statistics()]),
                      (Opcode.METADATA_INDEX, self._meta_index)]
            for opcode, records in groups:
                at = b.count
                for rec in records:
                    rec.write(b)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=start + at,
                                             group_length=b.count - at))
            offset_start = start + b.count
            for off in offsets:
                off.write(b)
            summary = b.end()
            crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, start, offset_start),
                             zlib.crc32(summary))
            Footer(summary_start=start, summary_offset_start=offset_start,
                   summary_crc=crc).write(b)
            self._file.write(summary + b.end() + MCAP0_MAGIC)
            self._file.flush()
            if fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def _statistics(self) -> Statistics:
        counts = {cid: n for cid, n in sorted(self.channel_counts.items()) if n}
        return Statistics(
            message_count=sum(counts.values()), schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=0,
            metadata_count=len(self._meta_index), chunk_count=0,
            message_start_time=max(self._t[0], 0), message_end_time=max(self._t[1], 0),
            channel_message_counts=counts)
