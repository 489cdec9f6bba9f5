"""Append-only, crash-safe MCAP recording of a run, viewable in Foxglove.

Each fsactors message on topic ``node/output`` becomes:

* one or more messages for Foxglove (see :mod:`fsactors.recording.foxglove`): the primary on
  ``/node/output`` (a ``foxglove.*`` well-known schema, protobuf, where one fits, otherwise
  JSON with a derived JSON Schema), plus ``/tf`` and ``/node/output/fields`` for states and
  fixes;
* the pickled original on ``/fsactors/raw/node/output`` (message encoding ``pickle``, no
  schema), for lossless replay with :func:`fsactors.recording.replay_io.read_raw`. Camera frames
  are not pickled unless ``raw_images=True`` (1280x720 stereo at 30 Hz is ~170 MB/s); their
  left image is always there as JPEG.

Who encodes: in a run (``RunInfo.record_mcap``), each host encodes its own outputs and
heartbeats and sends the records to the driver every ``RunInfo.record_period_s`` of run clock
(:mod:`fsactors.recording.mcap_records`), whose :class:`Recorder` appends them
(:meth:`Recorder.append`, the driver's ``on_records``): the driver unpickles and converts
nothing for them. It encodes only the topics it is sent for that, the camera frames
(:func:`~fsactors.recording.mcap_records.recorded_by_driver`: their JPEG encoding stays off the
camera host's loop), and whatever is given to :meth:`Recorder.write` or
:meth:`Recorder.callback`.

The file is ``foxglove-sdk``'s MCAP writer's (:class:`~fsactors.recording.mcap_records.McapSink`):
chunks of up to ``CHUNK_BYTES`` (1 MiB uncompressed), zstd-compressed, with message and chunk
indexes and statistics in the summary. With ``live_port`` the same messages go live to
Foxglove (its WebSocket server on 127.0.0.1).

Crash safety: a chunk reaches the file whole, when it is full or at a flush, which ends it:
after every message (or, for a run, by the driver whenever it has dispatched everything
received, once ``FLUSH_PERIOD_S`` of wall time has passed since the last flush, and whenever
nothing arrived for a while: :meth:`Recorder.on_drained` as the driver's ``on_drained``), so a
crash of the process (even SIGKILL) leaves a valid MCAP prefix of whole chunks holding every
message written and flushed; only the chunk in progress, the summary and the footer are
missing, which the readers here (and mcap's non-seeking reader) tolerate. A killed driver loses
at most its last chunk: what it received in its last ``FLUSH_PERIOD_S``.
A host that dies of an injected crash or whose loop fails sends its records first, and the
driver takes a hung host's before it kills it, so those lose nothing before the step they die
in; a host killed from outside (SIGKILL, a segfault) loses at most what its nodes published in
its last ``record_period_s`` (0.1 s), not yet sent. ``fsync=True`` also survives a power cut,
at a cost per flush. A run stopped by SIGINT/SIGTERM closes the file as on any other end.

Heartbeats (``node/heartbeat``, one per node per 10 ms step: a large share of a run's messages)
are recorded at ``heartbeat_period_s`` per node, and at once whenever a node's ``ok`` flag or
lifecycle changes (:class:`~fsactors.runtime.heartbeat_thinning.HeartbeatThinner`): the hosts
record and send the driver only those, and :meth:`Recorder.callback` applies the same rule to
whatever it is given, counting the ones it leaves out in ``heartbeats_thinned``. Every
data-plane topic is recorded in full.

Log times are run-clock seconds (simulated time in lockstep), stored as nanoseconds.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import pickle
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Collection, Iterator

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import MCAP0_MAGIC

from fsactors import messages as m
from fsactors.runtime.heartbeat_thinning import HeartbeatThinner
from fsactors.recording.mcap_records import (RAW_ENCODING, RAW_PREFIX, McapSink, RecordEncoder,
                                           Records, raw_topic, time_ns)

__all__ = ["RAW_ENCODING", "RAW_PREFIX", "FLUSH_PERIOD_S", "Recorder", "ReadStats",
           "iter_records", "raw_topic", "read_messages"]
log = logging.getLogger("fsactors.recorder")
# The longest a run's recorder keeps written messages in its chunk (wall s): each flush ends a
# chunk, and chunks much smaller than CHUNK_BYTES compress worse (a slow run makes more of them
# per simulated second).
FLUSH_PERIOD_S = 1.0


def _checked_ns(topic: str, msg: Any, log_time_s: float) -> int:
    """The log time (ns) of ``msg`` on ``topic``; TypeError for a non-message, ValueError for a
    bad time."""
    if not isinstance(msg, m.Message):
        raise TypeError(f"{topic}: expected an fsactors Message, got {type(msg).__name__}")
    return time_ns(log_time_s)


class Recorder:
    """Records messages to an MCAP file at ``path`` (created or truncated; None: no file), and
    with ``live_port`` serves them live to Foxglove (:attr:`port`): those given to
    :meth:`write` (or a :meth:`callback`) and the records the hosts encoded (:meth:`append`).

    ``counts``: messages recorded per fsactors topic; ``errors``: messages (per topic) whose
    Foxglove conversion failed (the raw copy is still written), ``last_error`` the latest.
    Thread-safe. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path: str | Path | None, *, raw: bool = True, raw_images: bool = False,
                 fsync: bool = False, metadata: dict[str, str] | None = None,
                 live_port: int | None = None):
        self.path = Path(path) if path is not None else None
        self.fsync = fsync
        self.counts: dict[str, int] = {}
        self.errors: dict[str, int] = {}
        self.last_error = ""
        self.heartbeats_thinned = 0
        self._lock = threading.RLock()
        # what callback queued: (topic, message, log time, its pickle or None)
        self._queued: list[tuple[str, m.Message, float, bytes | None]] = []
        self._encoder = RecordEncoder(1, raw=raw, raw_images=raw_images)
        self._file = McapSink(self.path, metadata, live_port=live_port)
        self.port = self._file.port  # of the live server (None without one)
        self.closed = False
        self._flush()  # the header and metadata: a file from the start

    def _flush(self) -> None:
        self._file.flush()
        self._flushed_at = time.monotonic()
        if self.fsync:
            self._sync_disk()

    def _sync_disk(self) -> None:
        if self.path is not None:
            fd = os.open(self.path, os.O_RDONLY)  # the writer's own descriptor is the SDK's
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def _add(self, summary: tuple[Any, ...], records: Records) -> None:
        """Log encoded records (:meth:`RecordEncoder.take`) and count them."""
        self._file.add(summary, records)
        _, by_topic, errors, last_error = summary
        counts = self.counts
        for topic, n in by_topic.items():
            counts[topic] = counts.get(topic, 0) + n
        if errors:
            for topic, n in errors.items():
                self.errors[topic] = self.errors.get(topic, 0) + n
            self.last_error = last_error

    # --- public --------------------------------------------------------------------------------

    def flush(self, max_age_s: float | None = None) -> None:
        """Write what :meth:`callback` queued and hand everything to the OS (and to the disk
        with ``fsync``); with ``max_age_s``, only if the last flush is at least that old (wall
        s)."""
        if max_age_s is not None and time.monotonic() - self._flushed_at < max_age_s:
            return  # (the driver asks after every batch it dispatched: no lock for a no)
        with self._lock:
            if not self.closed and (max_age_s is None
                                    or time.monotonic() - self._flushed_at >= max_age_s):
                self._write_queued()
                self._flush()

    def _write_queued(self) -> None:
        """Encode what :meth:`callback` queued (its times checked then), in one batch."""
        queued, self._queued = self._queued, []
        if queued:
            for topic, msg, t, raw in queued:
                self._encoder.encode(topic, msg, time_ns(t), raw)
            self._add(*self._encoder.take())

    def on_drained(self, idle: bool) -> None:
        """The driver's ``on_drained``: flush if the run is ``idle`` (nothing arrived for a
        while), else at most every ``FLUSH_PERIOD_S``."""
        self.flush(None if idle else FLUSH_PERIOD_S)

    def append(self, summary: bytes, records: bytes) -> None:
        """The driver's ``on_records``: a host's pickled ``summary`` and ``records``
        (:meth:`RecordEncoder.take`), reaching the file at the next flush. Raises ValueError on
        a closed recorder or an id defined twice (nothing written then)."""
        summary_t, records_t = pickle.loads(summary), pickle.loads(records)
        with self._lock:
            if self.closed:
                raise ValueError(f"recorder {self.path} is closed")
            self._add(summary_t, records_t)

    def write(self, topic: str, msg: m.Message, log_time_s: float,
              raw: bytes | None = None, flush: bool = True) -> None:
        """Record ``msg`` published on fsactors ``topic`` at run-clock ``log_time_s``; ``raw``:
        its pickle as received (saves pickling it again), else it is pickled here. With
        ``flush=False`` it reaches the file at the next :meth:`flush` (or write that flushes;
        each ends a chunk).

        Raises TypeError for a non-message, ValueError for a bad time or a closed recorder.
        A message whose Foxglove conversion fails is counted in ``errors`` and kept raw.
        """
        log_ns = _checked_ns(topic, msg, log_time_s)
        with self._lock:
            if self.closed:
                raise ValueError(f"recorder {self.path} is closed")
            self._encoder.encode(topic, msg, log_ns, raw)
            self._add(*self._encoder.take())
            if flush:
                self._flush()

    def callback(self, step_s: float | None = None, heartbeat_period_s: float = 0.1,
                 raw: Callable[[], bytes | None] | None = None, flush_each: bool = True,
                 topics: Collection[str] | None = None
                 ) -> Callable[[str, int, m.Message], None]:
        """A driver ``on_message(topic, step, msg)`` recording at ``step * step_s`` (lockstep)
        or, with ``step_s=None``, at the message's own stamp (a negative one at 0, a
        non-finite one at the last good stamp); heartbeats thinned (module doc).
        ``raw()``: the current message's pickle as received, if known (``Driver.last_raw``).
        ``flush_each=False``: the caller flushes (:meth:`on_drained`, :meth:`flush`), not every
        message (each flush is a system call), and plain messages (a pickle from ``raw()``, or
        a heartbeat) are queued and converted and written at the flush, together: less of the
        driver's time than one by one between its other work (``counts`` follow at the flush).
        A message without a pickle (one viewing shared memory, a camera frame) is written at
        once, after the queue. ``topics``: record only these (a run's driver: the ones its
        hosts do not record, :func:`~fsactors.recording.mcap_records.recorded_by_driver`)."""
        thinner = HeartbeatThinner(heartbeat_period_s)
        last_stamp = [0.0]

        def on_message(topic: str, step: int, msg: m.Message) -> None:
            if topics is not None and topic not in topics:
                return
            if step_s is not None:
                t = step * step_s
            else:  # a stamp before the run clock's zero (wall: nodes start early) or not a time
                t = getattr(msg, "stamp", None)  # is logged at zero or the last good one
                t = last_stamp[0] = max(t, 0.0) if isinstance(t, (int, float)) \
                    and math.isfinite(t) else last_stamp[0]
            beat = isinstance(msg, m.Heartbeat)
            if beat and not thinner.keep(msg, t):
                self.heartbeats_thinned += 1
                return
            pickled = raw() if raw is not None else None
            if not flush_each and (pickled is not None or beat):  # a plain message: queued
                _checked_ns(topic, msg, t)  # the caller's error now, not the flush's
                if self.closed:
                    raise ValueError(f"recorder {self.path} is closed")
                self._queued.append((topic, msg, t, pickled))
                return
            with self._lock:  # in its turn: it may view shared memory that will not stay
                self._write_queued()
                self.write(topic, msg, t, pickled, flush=flush_each)
        return on_message

    def close(self) -> None:
        """Write what is queued, the summary and the footer, close the file and stop the live
        server (idempotent)."""
        with self._lock:
            if self.closed:
                return
            try:
                self._write_queued()
            finally:
                self.closed = True
                self._file.close()
                if self.fsync:
                    self._sync_disk()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# --- reading -----------------------------------------------------------------------------------


@dataclass
class ReadStats:
    """What a read saw: messages per MCAP topic, undecodable messages, and whether the file ended
    before its footer (the writer was killed or is still writing)."""

    counts: dict[str, int] = field(default_factory=dict)
    bad: int = 0
    truncated: bool = False
    schema: dict[str, str] = field(default_factory=dict)  # topic → schema name ("" if none)


def _iter(path: str | Path, stats: ReadStats) -> Iterator[tuple[Any, Any, Any]]:
    """``(schema, channel, message)`` records of the file in file order, up to where it ends
    early (``stats.truncated``)."""
    with open(path, "rb") as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise ValueError(f"{path} is not an MCAP file (bad magic)")
        f.seek(0)
        it = NonSeekingReader(f).iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, msg = next(it)
            except StopIteration:
                return
            except (McapError, struct.error, EOFError) as e:  # EndOfFile is an McapError
                stats.truncated = True
                log.info("%s ends early (%s): read up to the last whole chunk", path,
                         type(e).__name__)
                return
            stats.counts[channel.topic] = stats.counts.get(channel.topic, 0) + 1
            stats.schema.setdefault(channel.topic, schema.name if schema is not None else "")
            yield schema, channel, msg


def iter_records(path: str | Path, stats: ReadStats | None = None
                 ) -> Iterator[tuple[str, str, str, int, bytes]]:
    """Every message in file order as ``(topic, schema_name, message_encoding, log_time_ns,
    data)``, tolerating a missing footer or a truncated last chunk (``stats.truncated``)."""
    for schema, channel, msg in _iter(path, stats if stats is not None else ReadStats()):
        yield (channel.topic, schema.name if schema is not None else "",
               channel.message_encoding, msg.log_time, msg.data)


@functools.lru_cache(maxsize=64)
def _protobuf_class(name: str, descriptors: bytes) -> type:
    """The protobuf message class ``name`` of a schema's FileDescriptorSet."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(descriptors).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decode_protobuf(name: str, descriptors: bytes, data: bytes) -> dict[str, Any]:
    """A protobuf message of schema ``name`` (its FileDescriptorSet ``descriptors``) as a dict
    with every field (proto field names; enums by name, timestamps as RFC 3339 text)."""
    msg = _protobuf_class(name, descriptors).FromString(data)
    return json_format.MessageToDict(msg, preserving_proto_field_name=True,
                                     always_print_fields_with_no_presence=True)


def read_messages(path: str | Path, topics: set[str] | None = None,
                  stats: ReadStats | None = None) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """The Foxglove channels of a recording (JSON and protobuf) as ``(mcap_topic, log_time_s,
    decoded dict)``, in file order; a message that does not decode is counted in ``stats.bad``
    and skipped."""
    stats = stats if stats is not None else ReadStats()
    for schema, channel, msg in _iter(path, stats):
        enc, topic = channel.message_encoding, channel.topic
        if enc not in ("json", "protobuf") or (topics is not None and topic not in topics):
            continue
        try:
            yield topic, msg.log_time / 1e9, (
                json.loads(msg.data) if enc == "json"
                else decode_protobuf(schema.name, schema.data, msg.data))
        except Exception:  # noqa: BLE001 - json, protobuf and schema errors alike: a bad message
            stats.bad += 1
