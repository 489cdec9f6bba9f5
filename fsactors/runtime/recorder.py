"""Append-only, crash-safe MCAP recording of a run, viewable in Foxglove.

Each fsactors message on topic ``node/output`` becomes:

* one or more JSON messages for Foxglove (see :mod:`fsactors.runtime.foxglove`): the primary
  on ``/node/output`` (a ``foxglove.*`` well-known schema where one fits, otherwise JSON with a
  derived JSON Schema), plus ``/tf`` and ``/node/output/fields`` for states and fixes;
* the pickled original on ``/fsactors/raw/node/output`` (message encoding ``pickle``, no
  schema), for lossless replay with :func:`fsactors.runtime.replay_io.read_raw`. Camera frames
  are not pickled unless ``raw_images=True`` (1280x720 stereo at 30 Hz is ~170 MB/s); their
  left image is always there as JPEG.

Crash safety: the file is written without chunks and flushed to the OS after every message
(or, for a run, by the driver whenever it has dispatched everything received, once
``FLUSH_PERIOD_S`` of wall time has passed since the last flush, and whenever nothing arrived
for a while: :meth:`Recorder.callback` with ``flush_each=False`` and :meth:`Recorder.on_drained`
as the driver's ``on_drained``), so a crash of the process (even SIGKILL) leaves a valid MCAP prefix
holding every message written and flushed; only the summary/footer is missing, which the
readers here tolerate. A killed driver loses at most what it received in its last
``FLUSH_PERIOD_S`` (held in its queue or the file's buffer); a killed node loses nothing it
sent. ``fsync=True`` also survives a power cut, at a cost per flush.

Heartbeats (``node/heartbeat``, one per node per 10 ms step: over a third of a run's messages)
are recorded at ``heartbeat_period_s`` per node, and at once whenever a node's ``ok`` flag or
lifecycle changes (:class:`~fsactors.runtime.heartbeat_thinning.HeartbeatThinner`): the hosts
send the driver only those, and :meth:`Recorder.callback` applies the same rule to whatever it
is given, counting the ones it leaves out in ``heartbeats_thinned``. Every data-plane topic is
recorded in full.

Log times are run-clock seconds (simulated time in lockstep), stored as nanoseconds.
"""

from __future__ import annotations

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
from typing import Any, Callable, Iterator

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from fsactors import messages as m
from fsactors.runtime import foxglove as fx
from fsactors.runtime.heartbeat_thinning import HeartbeatThinner

log = logging.getLogger("fsactors.recorder")
RAW_PREFIX = "/fsactors/raw"
RAW_ENCODING = "pickle"
# An MCAP Message record's head: opcode 0x05, content length, channel id, sequence, log time and
# publish time (ns); the data follows. A channel's first message goes through mcap's Writer
# (which then writes the pending Schema and Channel records before it); the rest are written here
# directly: Writer.add_message costs ~6x more and a run records ~2·10⁵ messages. The writer is
# made without data CRCs, so bytes written past it keep its DataEnd record valid.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_CONTENT = _MESSAGE_HEAD.size - 9  # the content's fixed part (after opcode and length)
FLUSH_PERIOD_S = 0.05  # the longest a run's recorder keeps written messages from the OS (wall s)
_BUFFER_BYTES = 1 << 20  # the file's buffer: what a flush period holds (~7 MB/s at most here)


def raw_topic(topic: str) -> str:
    """MCAP topic of the lossless pickle channel of fsactors ``topic``."""
    return RAW_PREFIX + fx.mcap_topic(topic)


def _ns(t_s: float) -> int:
    if not isinstance(t_s, (int, float)) or not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"log_time_s must be a finite number >= 0, got {t_s!r}")
    return round(t_s * 1e9)


def _checked_ns(topic: str, msg: Any, log_time_s: float) -> int:
    """The log time (ns) of ``msg`` on ``topic``; TypeError for a non-message, ValueError for a
    bad time."""
    if not isinstance(msg, m.Message):
        raise TypeError(f"{topic}: expected an fsactors Message, got {type(msg).__name__}")
    return _ns(log_time_s)


def _pub_ns(stamp: Any, log_ns: int) -> int:
    """Publish time (ns) of a message stamped ``stamp`` (s): its log time where the stamp is not
    a finite number >= 0."""
    ok = isinstance(stamp, (int, float)) and math.isfinite(stamp) and stamp >= 0
    return round(stamp * 1e9) if ok else log_ns


class Recorder:
    """Records messages to an MCAP file at ``path`` (created or truncated).

    ``counts``: messages recorded per fsactors topic; ``errors``: messages (per topic) whose
    Foxglove conversion failed (the raw copy is still written), ``last_error`` the latest.
    Thread-safe. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path: str | Path, *, raw: bool = True, raw_images: bool = False,
                 fsync: bool = False, metadata: dict[str, str] | None = None):
        self.path = Path(path)
        self.raw = raw
        self.raw_images = raw_images
        self.fsync = fsync
        self.counts: dict[str, int] = {}
        self.errors: dict[str, int] = {}
        self.last_error = ""
        self.heartbeats_thinned = 0
        self.bytes_written = 0
        self._lock = threading.RLock()
        # what callback queued: (topic, message, log time, its pickle or None)
        self._queued: list[tuple[str, m.Message, float, bytes | None]] = []
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}  # (MCAP topic, schema name) → id
        self._plans: dict[tuple[str, type], tuple[int | None, int | None]] = {}  # _plan
        self._seq: dict[int, int] = {}  # channel id → messages written (the next sequence)
        self._log_ns = [-1, -1]  # first and last log time written
        self._file = open(self.path, "wb", buffering=_BUFFER_BYTES)  # noqa: SIM115 - closed in close()
        self._flushed_at = time.monotonic()
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE,
                              enable_data_crcs=False)
        self._writer.start(profile="", library="fsactors")
        if metadata:
            self._writer.add_metadata("fsactors.run", {str(k): str(v) for k, v in metadata.items()})
        self._flush()
        self.closed = False

    # --- channels ------------------------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str, schema: dict[str, Any] | None,
                 encoding: str) -> int:
        key = (topic, schema_name)
        cid = self._channels.get(key)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = self._schemas.get(schema_name, 0)
                if not sid:
                    sid = self._writer.register_schema(schema_name, "jsonschema",
                                                       json.dumps(schema).encode())
                    self._schemas[schema_name] = sid
            cid = self._writer.register_channel(topic, encoding, sid)
            self._channels[key] = cid
            self._seq[cid] = 0
        return cid

    def _add(self, records: list[tuple[int, bytes]], log_ns: int, pub_ns: int) -> None:
        """Write one message's MCAP messages ``(channel id, data)``."""
        seq_of, chunks = self._seq, []
        for cid, data in records:
            seq = seq_of[cid]
            seq_of[cid] = seq + 1
            self.bytes_written += len(data)
            if seq == 0:  # through the writer: it writes the channel's pending records first
                self._file.writelines(chunks)
                chunks = []
                self._writer.add_message(cid, log_ns, data, pub_ns, seq)
            else:
                chunks += (_MESSAGE_HEAD.pack(0x05, _MESSAGE_CONTENT + len(data), cid, seq,
                                              log_ns, pub_ns), data)
        if not chunks:
            return
        self._file.writelines(chunks)
        t = self._log_ns
        if log_ns > t[1]:  # the run clock only goes forward: the first is the least
            t[1] = log_ns
            if t[0] < 0:
                t[0] = log_ns
        elif log_ns < t[0]:
            t[0] = log_ns

    def _count_messages(self) -> None:
        """Put the messages :meth:`_add` wrote itself into the summary's Statistics record (the
        writer counts only each channel's first)."""
        st = self._writer._Writer__statistics  # noqa: SLF001 - mcap keeps no public setter
        written = {cid: n for cid, n in self._seq.items() if n}
        for cid, n in written.items():
            st.channel_message_counts[cid] += n - 1
        st.message_count += sum(written.values()) - len(written)
        if self._log_ns[0] >= 0:
            st.message_start_time = min(st.message_start_time, self._log_ns[0])
            st.message_end_time = max(st.message_end_time, self._log_ns[1])

    def _flush(self) -> None:
        self._file.flush()
        self._flushed_at = time.monotonic()
        if self.fsync:
            os.fsync(self._file.fileno())

    # --- public --------------------------------------------------------------------------------

    def flush(self, max_age_s: float | None = None) -> None:
        """Write what :meth:`callback` queued and hand everything to the OS (and to the disk
        with ``fsync``); with ``max_age_s``, only if the last flush is at least that old (wall
        s)."""
        with self._lock:
            if not self.closed and (max_age_s is None
                                    or time.monotonic() - self._flushed_at >= max_age_s):
                self._write_queued()
                self._flush()

    def _write_queued(self) -> None:
        queued, self._queued = self._queued, []
        for topic, msg, t, raw in queued:
            self.write(topic, msg, t, raw, flush=False)

    def on_drained(self, idle: bool) -> None:
        """The driver's ``on_drained``: flush if the run is ``idle`` (nothing arrived for a
        while), else at most every ``FLUSH_PERIOD_S``."""
        self.flush(None if idle else FLUSH_PERIOD_S)

    def write(self, topic: str, msg: m.Message, log_time_s: float,
              raw: bytes | None = None, flush: bool = True) -> None:
        """Record ``msg`` published on fsactors ``topic`` at run-clock ``log_time_s``; ``raw``:
        its pickle as received (saves pickling it again), else it is pickled here. With
        ``flush=False`` it reaches the OS at the next :meth:`flush` (or write that flushes).

        Raises TypeError for a non-message, ValueError for a bad time or a closed recorder.
        A message whose Foxglove conversion fails is counted in ``errors`` and kept raw.
        """
        log_ns = _checked_ns(topic, msg, log_time_s)
        pub_ns = _pub_ns(msg.stamp, log_ns)
        json_cid, raw_cid = self._plans.get((topic, type(msg))) or self._plan(topic, type(msg))
        with self._lock:
            if self.closed:
                raise ValueError(f"recorder {self.path} is closed")
            try:
                if json_cid is not None:  # one JSON message of the dataclass, channel known
                    records = [(json_cid, fx.fields_json(msg))]
                else:
                    records = [(self._channel(e.topic, e.schema_name, e.schema, "json"),
                                fx.payload_bytes(e)) for e in fx.to_foxglove(topic, msg)]
            except Exception as e:  # noqa: BLE001 - never let a bad message stop the recording
                records = []
                self._conversion_failed(topic, e)
            if raw_cid is not None:
                records.append((raw_cid, raw if raw is not None
                                else pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)))
            self._add(records, log_ns, pub_ns)
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if flush:
                self._flush()

    def _plan(self, topic: str, cls: type) -> tuple[int | None, int | None]:
        """The channels of ``topic``'s messages of class ``cls``: its JSON channel where the
        class has no Foxglove converter (else None: each message says its own), and its raw
        channel (None where those are not recorded)."""
        with self._lock:
            json_cid = None
            if cls not in fx.CONVERTERS:
                schema = fx.dataclass_schema(cls)
                json_cid = self._channel(fx.mcap_topic(topic), schema["title"], schema, "json")
            keep_raw = self.raw and (self.raw_images or cls is not m.StereoFrame)
            raw_cid = self._channel(raw_topic(topic), "", None, RAW_ENCODING) if keep_raw else None
            plan = self._plans[(topic, cls)] = (json_cid, raw_cid)
        return plan

    def _conversion_failed(self, topic: str, e: Exception) -> None:
        self.errors[topic] = self.errors.get(topic, 0) + 1
        self.last_error = f"{topic}: {type(e).__name__}: {e}"
        log.warning("not converted for Foxglove: %s", self.last_error)

    def callback(self, step_s: float | None = None, heartbeat_period_s: float = 0.1,
                 raw: Callable[[], bytes | None] | None = None, flush_each: bool = True
                 ) -> Callable[[str, int, m.Message], None]:
        """A driver ``on_message(topic, step, msg)`` recording at ``step * step_s`` (lockstep)
        or, with ``step_s=None``, at the message's own stamp; heartbeats thinned (module doc).
        ``raw()``: the current message's pickle as received, if known (``Driver.last_raw``).
        ``flush_each=False``: the caller flushes (:meth:`on_drained`, :meth:`flush`), not every
        message (each flush is a system call; a run records ~2 000 messages per simulated
        second), and plain messages (a pickle from ``raw()``, or a heartbeat) are queued and
        converted and written at the flush, together: ~35 % less of the driver's time than one
        by one between its other work (``counts`` follow at the flush). A message without a
        pickle (one viewing shared memory, a camera frame) is written at once, after the
        queue."""
        thinner = HeartbeatThinner(heartbeat_period_s)

        def on_message(topic: str, step: int, msg: m.Message) -> None:
            t = step * step_s if step_s is not None else msg.stamp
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
        """Write what is queued, the summary and the footer, and close the file
        (idempotent)."""
        with self._lock:
            if self.closed:
                return
            try:
                self._write_queued()
            finally:
                self.closed = True
                try:
                    self._count_messages()
                    self._writer.finish()
                    self._flush()
                finally:
                    self._file.close()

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


def iter_records(path: str | Path, stats: ReadStats | None = None
                 ) -> Iterator[tuple[str, str, str, int, bytes]]:
    """Every message in file order as ``(topic, schema_name, message_encoding, log_time_ns,
    data)``, tolerating a missing footer or a truncated last record (``stats.truncated``)."""
    stats = stats if stats is not None else ReadStats()
    with open(path, "rb") as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise ValueError(f"{path} is not an MCAP file (bad magic)")
        f.seek(0)
        reader = NonSeekingReader(f)
        it = reader.iter_messages(log_time_order=False)
        while True:
            try:
                schema, channel, msg = next(it)
            except StopIteration:
                return
            except (McapError, struct.error, EOFError) as e:  # EndOfFile is an McapError
                stats.truncated = True
                log.info("%s ends early (%s): read up to the last whole message", path,
                         type(e).__name__)
                return
            name = schema.name if schema is not None else ""
            stats.counts[channel.topic] = stats.counts.get(channel.topic, 0) + 1
            stats.schema.setdefault(channel.topic, name)
            yield channel.topic, name, channel.message_encoding, msg.log_time, msg.data


def read_messages(path: str | Path, topics: set[str] | None = None,
                  stats: ReadStats | None = None) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """The JSON channels of a recording as ``(mcap_topic, log_time_s, decoded dict)``, in file
    order; a message that does not decode is counted in ``stats.bad`` and skipped."""
    stats = stats if stats is not None else ReadStats()
    for topic, _, enc, t_ns, data in iter_records(path, stats):
        if enc != "json" or (topics is not None and topic not in topics):
            continue
        try:
            yield topic, t_ns / 1e9, json.loads(data)
        except (ValueError, UnicodeDecodeError):
            stats.bad += 1
