"""bench/recording.py's probe inside the Ray host actors: the CPU each host spends on what only
recording makes it do. bench/recording.py puts this folder on the workers' PYTHONPATH and names
``recording_probe:attach`` in ``FSACTORS_HOST_HOOKS``, so every host of its runs calls
:func:`attach` once configured (fsactors.runtime.hooks); ``FSACTORS_RECORDING_PROBE`` names the
folder the reports go to.

In a host that records (``RunInfo.record_mcap``) it brackets the recording's own hooks
(fsactors.recording.host_records.HostRecording) with two of its own, one just before and one just
after, and counts the host loop's thread CPU time between them:

* the heartbeats thinned and queued for the recording;
* each batch of records: conversion, pickling, framing, the summary, and its send to the driver
  (an ``M`` frame), on either transport;
* what is left when the loop ends.

Not counted: queueing each published message for the encoding (a list append), and on the zmq
transport its I/O thread's time for the extra bytes. Also kept: the wall time of each batch
(encoded and sent: how long it holds the host's loop up). When the loop ends each host writes
``<run id>-<group>.json`` (``{"group", "pid", "recording_cpu_s", "batch_ms"}``) into that folder.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any


class _Probe:
    def __init__(self, host: Any, out: Path):
        self.host, self.out = host, out
        self.cpu_s, self.batch_ms = 0.0, []
        self._t = self._w = 0.0
        self._batches = 0

    def start(self, *_: Any) -> None:
        self._t, self._w = time.thread_time(), time.perf_counter()
        self._batches = self.host.recording.batches

    def stop(self, *_: Any) -> None:
        self.cpu_s += time.thread_time() - self._t
        if self.host.recording.batches != self._batches:  # a batch went: the loop held up
            self.batch_ms.append(1e3 * (time.perf_counter() - self._w))

    def report(self) -> None:
        self.stop()
        run, group = self.host.run, self.host.group
        (self.out / f"{run.run_id}-{group}.json").write_text(json.dumps(
            {"group": group, "pid": os.getpid(), "recording_cpu_s": self.cpu_s,
             "batch_ms": self.batch_ms}))


def attach(host: Any) -> None:
    """Bracket ``host``'s recording hooks (nothing where the host does not record)."""
    rec = host.recording
    if rec is None:
        return
    probe = _Probe(host, Path(os.environ["FSACTORS_RECORDING_PROBE"]))
    for hooks, own, stop in ((host.hooks.on_heartbeats, rec.on_heartbeats, probe.stop),
                             (host.hooks.on_step_done, rec.on_step_done, probe.stop),
                             (host.hooks.on_exit, rec.send, probe.report)):
        i = hooks.index(own)
        hooks[i:i + 1] = [probe.start, own, stop]
