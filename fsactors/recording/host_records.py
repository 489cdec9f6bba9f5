"""A host's part of the recording (``RunInfo.record_mcap``): what its nodes publish and their
heartbeats, encoded as MCAP records on the host (:mod:`fsactors.recording.mcap_records`) and
sent to the driver's :class:`~fsactors.recording.recorder.Recorder` every ``record_period_s`` of
run clock (simulated time in lockstep), and what is left when the host stops or is about to die.

It attaches to the host's hooks (:mod:`fsactors.runtime.hooks`). The encoding's cost per
message falls with the size of the batch (its caches warm once per batch), so batches go once
per period, not every step; a killed host loses at most its last period's records
(bench/recording.py). In lockstep a batch is encoded in the host's loop (the step waits for it
anyway). On the wall clock the loop only hands the period's messages over: a thread of the
recording's own (:class:`EncoderThread`) encodes them and the loop sends what is done at its
next turns, so encoding never holds up a real-time period. That thread takes the GIL like any
other, so in a process with real-time threads it is one of the companions at the lowest
real-time priority (:mod:`fsactors.runtime.realtime`): below every time-critical thread, and
never preempted by normal-priority load while it holds the GIL.
"""

from __future__ import annotations

import collections
import logging
import pickle
import queue
import threading
from concurrent.futures import Future, TimeoutError as FutureTimeout
from typing import Any, Callable

from fsactors.messages import Heartbeat, Message
from fsactors.recording.mcap_records import RecordEncoder, recorded_by_driver
from fsactors.runtime.heartbeat_thinning import HeartbeatThinner
from fsactors.runtime.hooks import HostHooks
from fsactors.runtime.run_info import DRIVER


log = logging.getLogger(__name__)
FINAL_WAIT_S = 10.0  # how long the loop's end waits for the batches still being encoded


class EncoderThread:
    """Runs ``encode`` on batches in a thread of its own, in order; :meth:`submit` returns the
    batch's Future. Started at once, so a real-time host finds it among its threads."""

    def __init__(self, encode: Callable[[list[Any]], list[bytes]]):
        self._encode = encode
        self._todo: queue.SimpleQueue[tuple[Future, list[Any]] | None] = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name="record-encoder", daemon=True)
        self.thread.start()

    def submit(self, items: list[Any]) -> Future:
        fut: Future = Future()
        self._todo.put((fut, items))
        return fut

    def close(self) -> None:
        self._todo.put(None)

    def _run(self) -> None:
        while (job := self._todo.get()) is not None:
            fut, items = job
            try:
                fut.set_result(self._encode(items))
            except BaseException as e:  # noqa: BLE001 - re-raised in the loop by Future.result
                fut.set_exception(e)


class HostRecording:
    """Records what one host publishes. ``host``: the :class:`~fsactors.runtime.host.NodeHost`
    (its run, its clock ``now``, its outlets ``out``)."""

    def __init__(self, host: Any):
        self.host = host
        run = host.run
        self.encoder = RecordEncoder(run.record_first_id)
        self.driver_topics = recorded_by_driver(host.graph)  # it records them, the hosts not
        self.period_s = run.record_period_s
        self.batches = 0  # batches encoded so far
        self._thinner = HeartbeatThinner(run.driver_heartbeat_period_s)
        # published since its last records went out: (topic, message, pickle or None, run clock s)
        self._unrecorded: list[tuple[str, Message, bytes | None, float]] = []
        self._due = 0.0  # run-clock time of the next batch
        # wall clock: batches encoded off the loop, sent in order once done
        self.encoder_thread = EncoderThread(self._encode) if run.clock == "wall" else None
        self._encoding: collections.deque[Future] = collections.deque()

    def attach(self, hooks: HostHooks) -> None:
        hooks.on_publish.append(self.on_publish)
        hooks.on_heartbeats.append(self.on_heartbeats)
        hooks.on_step_done.append(self.on_step_done)
        hooks.on_exit.append(self.send)

    def on_publish(self, topic: str, msg: Message, step: int, payload: bytes | None) -> None:
        if topic not in self.driver_topics:
            self._unrecorded.append((topic, msg, payload, self.host.now))

    def on_heartbeats(self, hbs: tuple[Heartbeat, ...], step: int, t: float) -> None:
        """Each node's heartbeat, thinned (:class:`HeartbeatThinner`)."""
        keep = self._thinner.keep
        self._unrecorded += ((f"{hb.node}/heartbeat", hb, None, t) for hb in hbs if keep(hb, t))

    def on_step_done(self, step: int, t: float, info: dict[str, Any]) -> None:
        self.send(t)

    def batch(self, now: float | None = None) -> list[bytes]:
        """What was published since the last batch as MCAP records for the driver, ``[summary,
        records]`` (pickled), once ``record_period_s`` of run clock has passed since the last
        batch (or at once with ``now=None``); else ``[]``. Each message is logged at the run
        clock of its publishing (simulated time in lockstep)."""
        items = self._take(now)
        return self._encode(items) if items else []

    def _take(self, now: float | None) -> list[tuple[str, Message, bytes | None, float]]:
        """The messages of the batch that is due (see :meth:`batch`), or ``[]``."""
        if not self._unrecorded or (now is not None and now < self._due - 1e-9):
            return []
        if now is not None:
            self._due = now + self.period_s
        items, self._unrecorded = self._unrecorded, []
        return items

    def _encode(self, items: list[tuple[str, Message, bytes | None, float]]) -> list[bytes]:
        encode = self.encoder.encode
        for topic, msg, raw, t in items:
            encode(topic, msg, round(t * 1e9) if t > 0.0 else 0, raw)
        self.batches += 1
        summary, records = self.encoder.take()
        return [pickle.dumps(summary, protocol=5), pickle.dumps(records, protocol=5)]

    def send(self, now: float | None = None) -> None:
        """Send a batch to the driver if one is due (``now=None``: what is left, now; on the
        wall clock: hand it to the encoder thread, and send the batches it has done, in order;
        with ``now=None`` after waiting for them, and the thread ends)."""
        if self.encoder_thread is None:
            records = self.batch(now)
            if records:
                self.host.out.send(DRIVER, [b"M", *records])
            return
        items = self._take(now)
        if items:
            self._encoding.append(self.encoder_thread.submit(items))
        pending = self._encoding
        while pending and (now is None or pending[0].done()):
            fut = pending.popleft()
            try:
                records = fut.result(timeout=FINAL_WAIT_S)
            except FutureTimeout:
                log.warning("recording: %s: a batch was not encoded within %.0f s: the rest of "
                            "this host's records are lost", self.host.group, FINAL_WAIT_S)
                pending.clear()
                break
            self.host.out.send(DRIVER, [b"M", *records])
        if now is None:  # the loop has ended: what comes after (none, normally) in the loop
            self.encoder_thread.close()
            self.encoder_thread = None
