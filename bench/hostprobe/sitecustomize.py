"""bench/recording.py's probe inside the Ray host actors: the CPU each host spends on what only
recording makes it do. Python imports this module at start-up when its folder is on
PYTHONPATH; it does nothing unless ``FSACTORS_RECORDING_PROBE`` names a folder.

In a run that records every topic (``RunInfo.record == "all"``) it counts the host loop's thread
CPU time for

* publishing a topic that only the driver takes and that the driver would not take without
  recording (not in ``FSACTORS_RECORDING_PROBE_WATCHED``): the whole publish (pickling it
  included; its delivery to local subscribers, also timed, makes this an upper bound);
* sending the driver a batch: the send's time times the share of the batch's messages that
  only recording sends (heartbeats, unwatched topics);
* thinning the heartbeats for the driver.

Not counted: pickling the kept heartbeats (one pickle per host per 0.1 s) and the zmq I/O
thread's time for the extra bytes. At shutdown each host writes ``<run id>-<group>.json``
(``{"group", "pid", "recording_cpu_s"}``) into that folder.
"""

import os

if os.environ.get("FSACTORS_RECORDING_PROBE"):
    import json
    import time
    from pathlib import Path

    from fsactors.runtime import host as _host
    from fsactors.runtime import transport as _tp
    from fsactors.runtime.heartbeat_thinning import HeartbeatThinner

    _OUT = Path(os.environ["FSACTORS_RECORDING_PROBE"])
    _WATCHED = frozenset(t.encode() for t in
                         os.environ.get("FSACTORS_RECORDING_PROBE_WATCHED", "").split(",") if t)
    _state = {"on": False, "cpu_s": 0.0}
    _init, _publish = _host.NodeHost.__init__, _host.NodeHost._publish
    _shutdown, _send, _keep = _host.NodeHost.shutdown, _tp.Outlets.send, HeartbeatThinner.keep

    def _probe_init(self, graph, group, run):
        _init(self, graph, group, run)
        _state["on"] = run.record == "all"

    def _probe_publish(self, topic, msg, step):
        hosts = self.remote_hosts.get(topic)
        if not (_state["on"] and hosts == {_host.DRIVER} and topic.encode() not in _WATCHED):
            return _publish(self, topic, msg, step)
        t = time.thread_time()
        _publish(self, topic, msg, step)
        _state["cpu_s"] += time.thread_time() - t

    def _probe_send(self, host, parts):
        if not (_state["on"] and host == _host.DRIVER and parts[:1] == [b"B"]):
            return _send(self, host, parts)
        t = time.thread_time()
        _send(self, host, parts)
        dt = time.thread_time() - t
        topics = parts[1::3]
        only = sum(1 for tb in topics if tb.startswith(_host.HB_PREFIX.encode())
                   or tb not in _WATCHED)
        _state["cpu_s"] += dt * only / len(topics)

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
                {"group": self.group, "pid": os.getpid(), "recording_cpu_s": _state["cpu_s"]}))

    _host.NodeHost.__init__, _host.NodeHost._publish = _probe_init, _probe_publish
    _host.NodeHost.shutdown, _tp.Outlets.send, HeartbeatThinner.keep = \
        _probe_shutdown, _probe_send, _probe_keep
