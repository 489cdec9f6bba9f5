"""bench/recording.py's probe inside the Ray host actors: the CPU each host spends on what only
recording makes it do. Python imports this module at start-up when its folder is on
PYTHONPATH; it does nothing unless ``FSACTORS_RECORDING_PROBE`` names a folder.

In a run whose hosts record (``RunInfo.record_mcap``) it counts the host loop's thread CPU time
for

* encoding what the host published as MCAP records (``NodeHost._records``: conversion,
  pickling, framing, the summary);
* sending them: each send of a batch of records (an ``M`` frame to the driver), on either
  transport's outlets;
* thinning the heartbeats for the recording.

Not counted: queueing each published message for the encoding (a list append), and on the zmq
transport its I/O thread's time for the extra bytes. Also kept: the wall time of each batch's
encoding (how long it holds the host's loop up). At shutdown each host writes ``<run id>-<group>.json``
(``{"group", "pid", "recording_cpu_s", "batch_ms"}``) into that folder.
"""

import os

if os.environ.get("FSACTORS_RECORDING_PROBE"):
    import json
    import time
    from pathlib import Path

    from fsactors.runtime import host as _host
    from fsactors.dataplane import sockets as _sk
    from fsactors.dataplane import transport as _tp
    from fsactors.runtime.heartbeat_thinning import HeartbeatThinner

    _OUT = Path(os.environ["FSACTORS_RECORDING_PROBE"])
    _state = {"on": False, "cpu_s": 0.0, "batch_ms": []}
    _init, _records = _host.NodeHost.__init__, _host.NodeHost._records
    _shutdown, _keep = _host.NodeHost.shutdown, HeartbeatThinner.keep
    OUTLETS = (_tp.ZmqOutlets, _sk.SockOutlets)  # whichever the run's transport is

    def _probe_init(self, graph, group, run):
        _init(self, graph, group, run)
        _state["on"] = run.record_mcap

    def _probe_records(self, *a):
        t, w = time.thread_time(), time.perf_counter()
        try:
            out = _records(self, *a)
        finally:
            _state["cpu_s"] += time.thread_time() - t
        if out:  # a batch was encoded: how long the host's loop was held up (wall ms)
            _state["batch_ms"].append(1e3 * (time.perf_counter() - w))
        return out

    def _probe_send(send):
        def probe(self, host, parts):
            if not (_state["on"] and host == _host.DRIVER and parts[:1] == [b"M"]):
                return send(self, host, parts)
            t = time.thread_time()
            send(self, host, parts)
            _state["cpu_s"] += time.thread_time() - t
        return probe

    def _probe_keep(self, hb, t_s):
        if not _state["on"]:
            return _keep(self, hb, t_s)
        t = time.thread_time()
        kept = _keep(self, hb, t_s)
        _state["cpu_s"] += time.thread_time() - t
        return kept

    def _probe_shutdown(self):
        _shutdown(self)
        if _state["on"]:
            (_OUT / f"{self.run.run_id}-{self.group}.json").write_text(json.dumps(
                {"group": self.group, "pid": os.getpid(), "recording_cpu_s": _state["cpu_s"],
                 "batch_ms": _state["batch_ms"]}))

    _host.NodeHost.__init__, _host.NodeHost._records = _probe_init, _probe_records
    _host.NodeHost.shutdown, HeartbeatThinner.keep = _probe_shutdown, _probe_keep
    for _cls in OUTLETS:
        _cls.send = _probe_send(_cls.send)
