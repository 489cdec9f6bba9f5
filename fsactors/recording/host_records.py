"""A host's part of the recording (``RunInfo.record_mcap``): what its nodes publish and their
heartbeats, encoded as MCAP records on the host (:mod:`fsactors.recording.mcap_records`) and
sent to the driver's :class:`~fsactors.recording.recorder.Recorder` every ``record_period_s`` of
run clock (simulated time in lockstep), and what is left when the host stops or is about to die.

It attaches to the host's hooks (:mod:`fsactors.runtime.hooks`). The encoding's cost per
message falls with the size of the batch (its caches warm once per batch), so batches go once
per period, not every step; a batch holds the host's loop up while it is encoded, and a killed
host loses at most its last period's records (bench/recording.py measures both).
"""

from __future__ import annotations

import pickle
from typing import Any

from fsactors.messages import Heartbeat, Message
from fsactors.recording.mcap_records import RecordEncoder, recorded_by_driver
from fsactors.runtime.heartbeat_thinning import HeartbeatThinner
from fsactors.runtime.hooks import HostHooks
from fsactors.runtime.run_info import DRIVER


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
        if not self._unrecorded or (now is not None and now < self._due - 1e-9):
            return []
        if now is not None:
            self._due = now + self.period_s
        encode = self.encoder.encode
        for topic, msg, raw, t in self._unrecorded:
            encode(topic, msg, round(t * 1e9) if t > 0.0 else 0, raw)
        self._unrecorded = []
        self.batches += 1
        summary, records = self.encoder.take()
        return [pickle.dumps(summary, protocol=5), pickle.dumps(records, protocol=5)]

    def send(self, now: float | None = None) -> None:
        """Send a batch to the driver if one is due (``now=None``: what is left, now)."""
        records = self.batch(now)
        if records:
            self.host.out.send(DRIVER, [b"M", *records])
