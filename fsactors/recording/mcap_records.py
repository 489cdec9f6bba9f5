"""MCAP records of fsactors messages, made where the messages are, and the one file they go to.

A run's hosts encode their own outputs (:class:`RecordEncoder`): each holds the message objects
already (and mostly their pickles, made for the data plane), so nothing is pickled for the
driver only to be unpickled there, and the conversion runs in parallel across the hosts. A host
sends what it encoded in a record period to the driver as its messages' channel ids, log times
and payloads plus a small summary with the channels it defined (:meth:`RecordEncoder.take`),
which the driver's :class:`McapSink` logs as they come. Each encoder numbers its channels from
a range of its own (``first_id``, one range per host incarnation), so the driver tells any
number of hosts' channels apart.

The file is written by ``foxglove-sdk``'s MCAP writer (chunked, zstd, indexed: the summary
lists chunk indexes and statistics), which the same :class:`McapSink` can serve live to
Foxglove through the SDK's WebSocket server; see :mod:`fsactors.recording.recorder` for what a
crash keeps.
"""

from __future__ import annotations

import logging
import math
import pickle
from pathlib import Path
from typing import Any, NamedTuple

import foxglove
from foxglove.mcap import MCAPWriteOptions

from fsactors import messages as m
from fsactors.recording import foxglove as fx
from fsactors.recording import generic_json as gj
from fsactors.recording.generic_json import SchemaDef, fields_json

log = logging.getLogger("fsactors.recorder")
RAW_PREFIX = "/fsactors/raw"
RAW_ENCODING = "pickle"
IDS_PER_ENCODER = 1000  # channel ids an encoder may define, from its first_id
MAX_ID = 0xFFFF  # MCAP channel ids are uint16
# A chunk ends once it holds this many bytes (uncompressed) or at a flush; a killed recorder
# loses the one in progress. Larger chunks compress better (figures: bench/README.md).
CHUNK_BYTES = 1 << 20


def encoder_ids(incarnation: int) -> int:
    """The first id of a run's ``incarnation``-th host encoder (0, 1, ...; the ids below
    ``IDS_PER_ENCODER`` are the driver's own encoder's). ValueError when the ids run out."""
    first = 1 + IDS_PER_ENCODER * (incarnation + 1)
    if first + IDS_PER_ENCODER - 1 > MAX_ID:
        raise ValueError(f"MCAP ids run out at {incarnation} host incarnations in one recording")
    return first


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


class ChannelDef(NamedTuple):
    """A channel an encoder defined: its id (the encoder's), MCAP topic, message encoding and
    schema (None: schemaless)."""

    id: int
    topic: str
    message_encoding: str
    schema: SchemaDef | None


Records = tuple[list[int], list[int], list[bytes]]  # channel ids, log times (ns), payloads


class RecordEncoder:
    """Encodes messages as MCAP messages: Foxglove's schemas or JSON (see
    :mod:`fsactors.recording.foxglove`) and, with ``raw``, the pickle for replay (camera frames
    only with ``raw_images``).

    Channel ids ``first_id`` to ``first_id + IDS_PER_ENCODER - 1`` are this encoder's.
    :meth:`take` hands over the messages encoded since the last take, with the channels defined
    and the Foxglove conversions that failed (the raw copy is still kept); ``last_error`` is
    the latest. Not thread-safe.
    """

    def __init__(self, first_id: int = 1, raw: bool = True, raw_images: bool = False):
        if not 1 <= first_id <= MAX_ID - IDS_PER_ENCODER + 1:
            raise ValueError(f"first_id must be in 1..{MAX_ID - IDS_PER_ENCODER + 1}, got {first_id}")
        self.raw, self.raw_images = raw, raw_images
        self.last_error = ""
        self._next, self._end = first_id, first_id + IDS_PER_ENCODER
        self._channels: dict[tuple[str, SchemaDef | None], int] = {}  # (MCAP topic, schema) → id
        self._plans: dict[str, tuple[type, int | None, int | None]] = {}  # topic → _plan
        self._reset()

    def _reset(self) -> None:
        self._records: Records = ([], [], [])
        self._defs: list[ChannelDef] = []
        self._by_topic: dict[str, int] = {}
        self._new_errors: dict[str, int] = {}

    def _channel(self, topic: str, schema: SchemaDef | None) -> int:
        """The id of the channel of ``topic`` and ``schema`` (None: the raw pickles')."""
        key = (topic, schema)
        cid = self._channels.get(key)
        if cid is None:
            if self._next >= self._end:
                raise ValueError(f"more than {IDS_PER_ENCODER} MCAP channels from one recorder")
            cid = self._channels[key] = self._next
            self._next += 1
            enc = schema.message_encoding if schema is not None else RAW_ENCODING
            self._defs.append(ChannelDef(cid, topic, enc, schema))
        return cid

    def _plan(self, topic: str, cls: type) -> tuple[type, int | None, int | None]:
        """``(cls, JSON channel, raw channel)`` for ``topic``'s messages of class ``cls``: its
        JSON channel where the class has no Foxglove converter (else None: each message says
        its own), and its raw channel (None where those are not kept)."""
        json_cid = None
        if cls not in fx.CONVERTERS:
            json_cid = self._channel(fx.mcap_topic(topic), gj.json_schema(cls))
        keep_raw = self.raw and (self.raw_images or cls is not m.StereoFrame)
        raw_cid = self._channel(raw_topic(topic), None) if keep_raw else None
        plan = self._plans[topic] = (cls, json_cid, raw_cid)
        return plan

    def _failed(self, topic: str, e: Exception) -> None:
        self._new_errors[topic] = self._new_errors.get(topic, 0) + 1
        self.last_error = f"{topic}: {type(e).__name__}: {e}"
        log.warning("not recorded for Foxglove: %s", self.last_error)

    def encode(self, topic: str, msg: m.Message, log_ns: int, raw: bytes | None = None) -> None:
        """The MCAP messages of ``msg`` published on fsactors ``topic``, logged at ``log_ns``;
        ``raw``: its pickle if at hand (else it is pickled here). A message whose conversion
        fails is counted as an error and kept raw (not at all if its channels cannot be
        defined)."""
        plan = self._plans.get(topic)
        if plan is None or plan[0] is not type(msg):
            try:
                plan = self._plan(topic, type(msg))
            except ValueError as e:  # out of ids
                self._failed(topic, e)
                return
        _, json_cid, raw_cid = plan
        cids, times, datas = self._records
        try:
            if json_cid is not None:  # one JSON message of the dataclass, channel known
                cids.append(json_cid)
                datas.append(fields_json(msg))
            else:
                encoded = fx.to_foxglove(topic, msg)
                for e in encoded:
                    cids.append(self._channel(e.topic, e.schema))
                    datas.append(e.payload)
        except Exception as e:  # noqa: BLE001 - never let a bad message stop the recording
            del datas[len(times):]  # what this message began (its channels stay defined)
            del cids[len(times):]
            self._failed(topic, e)
        if raw_cid is not None:
            cids.append(raw_cid)
            datas.append(raw if raw is not None else pickle.dumps(msg, protocol=5))
        times += [log_ns] * (len(cids) - len(times))
        by_topic = self._by_topic
        by_topic[topic] = by_topic.get(topic, 0) + 1

    def take(self) -> tuple[tuple[Any, ...], Records]:
        """What was encoded since the last take: ``(summary, records)``, the records in order
        and the summary ``(channels defined, messages per topic, conversion errors per topic,
        last error)``, for :meth:`McapSink.add`."""
        summary = (self._defs, self._by_topic, self._new_errors,
                   self.last_error if self._new_errors else "")
        records = self._records
        self._reset()
        return summary, records


class McapSink:
    """Where recorded messages go: the MCAP file at ``path`` (created or truncated; ``None``:
    no file) with ``metadata`` (name ``metadata_name``) first, and, with ``live_port``, the
    Foxglove WebSocket server on 127.0.0.1 (0: a free port; :attr:`port` says which), both
    through ``foxglove-sdk`` on a context of their own. :meth:`add` logs one
    :meth:`RecordEncoder.take`; :meth:`close` writes the summary and footer."""

    def __init__(self, path: str | Path | None, metadata: dict[str, str] | None = None,
                 metadata_name: str = "fsactors.run", live_port: int | None = None):
        self._context = foxglove.Context()
        self._writer = None
        self.server = None
        self.port: int | None = None
        if path is not None:
            Path(path).unlink(missing_ok=True)  # the SDK creates; this recorder truncates
            # without seeking, a chunk is written whole once it ends (with seeking the SDK
            # streams it to the file and writes its length last): a crash leaves whole chunks
            self._writer = foxglove.open_mcap(path, context=self._context,
                                              writer_options=MCAPWriteOptions(
                                                  chunk_size=CHUNK_BYTES, compression_threads=0,
                                                  disable_seeking=True))
            if metadata:
                self._writer.write_metadata(metadata_name, {str(k): str(v)
                                                            for k, v in metadata.items()})
        if live_port is not None:
            self.server = foxglove.start_server(  # the raw pickles are for replay only
                name="fsactors", host="127.0.0.1", port=live_port, context=self._context,
                channel_filter=lambda ch: not ch.topic.startswith(RAW_PREFIX + "/"))
            self.port = self.server.port
        self.defs: dict[int, ChannelDef] = {}
        self._log: dict[int, Any] = {}  # channel id → its SDK channel's log(data, log_ns)
        self._keep: list[Any] = []  # the SDK channels (closing one unadvertises)
        self.closed = False

    def _define(self, defs: list[ChannelDef]) -> None:
        for d in defs:
            old = self.defs.get(d.id)
            if old is not None and old != d:
                raise ValueError(f"MCAP channel id {d.id} defined twice ({old} and {d})")
        for d in defs:
            if d.id in self.defs:
                continue
            schema = None if d.schema is None else foxglove.Schema(
                name=d.schema.name, encoding=d.schema.encoding, data=d.schema.data)
            # (the SDK's Channel takes a schemaless channel for JSON only: its context's own
            # constructor takes any)
            channel = self._context._create_channel(d.topic, message_encoding=d.message_encoding,
                                                    schema=schema)
            self._keep.append(channel)
            self._log[d.id] = channel.log
            self.defs[d.id] = d

    def add(self, summary: tuple[Any, ...], records: Records) -> None:
        """Log one :meth:`RecordEncoder.take`. ValueError (and nothing logged) if it
        redefines a channel id differently or logs on one never defined."""
        if self.closed:
            raise ValueError("MCAP file is closed")
        defs = summary[0]
        if defs:
            self._define(defs)
        cids, times, datas = records
        log_of = self._log
        unknown = set(cids) - log_of.keys()
        if unknown:
            raise ValueError(f"MCAP channel ids never defined: {sorted(unknown)}")
        for cid, t, data in zip(cids, times, datas):
            log_of[cid](data, t)

    def flush(self) -> None:
        """End the chunk in progress and hand the file to the OS."""
        if self._writer is not None and not self.closed:
            self._writer.flush()

    def close(self) -> None:
        """Write the summary and footer, close the file and stop the server (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            if self._writer is not None:
                self._writer.close()
        finally:
            if self.server is not None:
                self.server.stop()
