"""The generic Ray actor that hosts a group of nodes, and the Ray cluster helpers.

This module, :mod:`fsactors.runtime.driver` and :mod:`fsactors.runtime.cluster_probe` are the only
places that import Ray.
"""

from __future__ import annotations

import atexit
import gc
import ipaddress
import os
import secrets
import shutil
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import psutil
import ray
import ray._private.ray_constants as ray_constants

from fsactors.graph.spec import Graph
from fsactors.graph.validate import validate_graph
from fsactors.runtime.host import NodeHost
from fsactors.runtime.run_info import RunInfo

LOCAL_RESOURCES = {"onboard": 1000.0, "incar": 1000.0}
# A lockstep host's interpreter switch interval (s). Ray's main thread takes the GIL every 10 ms
# to check for signals; at Python's default 5 ms it forces the host's loop off the GIL whenever
# the loop has run that long, and on a loaded machine each such handover waits for the kernel
# to run both threads in turn, in the middle of a step. At this interval it takes the GIL while
# the loop waits for its inputs, as the loop does several times a step.
LOCKSTEP_SWITCH_INTERVAL_S = 0.05
RAY_EXIT_WAIT_S = 2.0  # the most a process waits at exit for the Ray processes it started
# Loss of a node (killed or frozen) is noticed within seconds instead of the tens of seconds of
# Ray's default health checks (measured.md).
FAST_HEALTH = {
    "health_check_period_ms": 200,
    "health_check_timeout_ms": 200,
    "health_check_failure_threshold": 5,
    "health_check_initial_delay_ms": 0,
}


def prepare_ray_env(tmpdir: str | None = None) -> str:
    """Environment for Ray: token auth (Ray enables it for a new local cluster; the token lives in
    the run's temp dir), its own temp dir, loopback only. Returns RAY_TMPDIR. A temp dir made
    here is removed when the process exits, after Ray is shut down."""
    tmp = tmpdir or os.environ.get("RAY_TMPDIR")
    if not tmp:
        tmp = tempfile.mkdtemp(prefix="fsa-ray-")
        atexit.register(_remove_ray_tmp, tmp)
    Path(tmp).mkdir(parents=True, exist_ok=True)
    os.environ["RAY_TMPDIR"] = tmp
    token = Path(os.environ.setdefault("RAY_AUTH_TOKEN_PATH", str(Path(tmp) / "auth_token")))
    if not token.is_file() or not token.read_text().strip():
        token.parent.mkdir(parents=True, exist_ok=True)
        token.write_text(secrets.token_hex(32))
        token.chmod(0o600)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # Ray starts its workers at niceness 15: the hosts are the real-time load, not background work
    os.environ.setdefault("RAY_worker_niceness", "0")
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    return tmp


def _remove_ray_tmp(tmp: str) -> None:
    """Shut Ray down and remove its temp dir (the auth token with it) once the processes it
    started, which write their logs there until they exit, are gone."""
    if ray.is_initialized():
        ray.shutdown()
    try:
        psutil.wait_procs(psutil.Process().children(recursive=True), timeout=RAY_EXIT_WAIT_S)
    except psutil.Error:
        pass
    shutil.rmtree(tmp, ignore_errors=True)


def bind_interface(address: str | None = None) -> str | None:
    """Choose where this process's Ray listens, before it starts: loopback on one machine.
    Across computers (``FSACTORS_RAY_CLUSTER=1``, or ``address`` naming another machine) Ray
    announces the interface ``FSACTORS_RAY_NODE_IP`` names (else the one it finds towards the
    cluster), and the data plane's TCP listens there; Ray's own servers then listen on every
    interface (Ray binds loopback or all), guarded by the cluster's token. Returns the node
    address to give ``ray.init`` (None: Ray's choice)."""
    host = (address or "").rpartition(":")[0].strip("[]")
    cluster = os.environ.get("FSACTORS_RAY_CLUSTER") == "1" or bool(host) and not _is_loopback(host)
    # Ray read this when it was imported, which may have been before fsactors.runtime set it
    # (a program that imports Ray first): its servers and agents follow this value, its
    # children the environment.
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "1" if cluster else "0"
    ray_constants.ENABLE_RAY_CLUSTER = cluster
    if not cluster:
        return "127.0.0.1"
    return os.environ.get("FSACTORS_RAY_NODE_IP") or None


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False  # unresolvable: init_ray's reachability check reports it


def init_ray(address: str | None = None, num_cpus: int | None = None,
             resources: dict[str, float] | None = None, namespace: str = "fsactors",
             include_dashboard: bool = False) -> None:
    """Start a local single-node Ray (with both ``onboard`` and ``incar`` resources, so one machine
    plays both computers) or join a cluster at ``address`` (HOST:PORT)."""
    if ray.is_initialized():
        return
    prepare_ray_env()
    node_ip = bind_interface(address)
    if address:
        host, _, port = address.rpartition(":")
        try:  # ray.init retries an unreachable address for a long time: fail fast instead
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=3).close()
        except (OSError, ValueError) as e:
            raise ConnectionError(f"no Ray cluster at {address}: {e}") from None
        ray.init(address=address, namespace=namespace, log_to_driver=False,
                 _node_ip_address=node_ip)
        return
    ray.init(
        address="local",
        num_cpus=num_cpus or os.cpu_count() or 2,
        resources=resources or LOCAL_RESOURCES,
        include_dashboard=include_dashboard,
        dashboard_host=node_ip or "127.0.0.1",
        namespace=namespace,
        _node_ip_address=node_ip or "127.0.0.1",
        _system_config=FAST_HEALTH,
        log_to_driver=bool(os.environ.get("FSACTORS_DEBUG")),
    )


@ray.remote(num_cpus=0, max_concurrency=4, max_restarts=0)
class HostActor:
    """A Ray actor running one :class:`NodeHost` on a background thread."""

    def __init__(self, graph_data: dict[str, Any], graph_path: str, group: str, run: RunInfo):
        graph: Graph = validate_graph(graph_data, Path(graph_path))
        self.host = NodeHost(graph, group, run)
        self.run = run
        self._thread: threading.Thread | None = None
        self._done = threading.Event()
        self._error: str | None = None

    def configure(self, first_step: int = 0) -> dict[str, Any]:
        info = self.host.configure(ray.util.get_node_ip_address())
        if first_step:
            self.host.rejoin(first_step)
        info["node_id"] = ray.get_runtime_context().get_node_id()
        gc.collect()
        gc.freeze()  # what configure built is never collected: full collections stay short
        return info

    def start(self, wall_t0: float | None = None, where: dict[str, Any] | None = None) -> bool:
        """Start the host's loop; ``wall_t0``: the run clock's zero (time.time()), wall mode;
        ``where``: where every host and the driver listen (host.NodeHost.set_peers)."""
        if where:
            self.host.set_peers(where)
        if wall_t0 is not None:
            self.run.wall_t0 = wall_t0  # the NodeHost holds this same RunInfo
        def loop() -> None:
            prof_dir = os.environ.get("FSACTORS_PROFILE_DIR")  # profile each host's loop
            prof = None
            if prof_dir:
                import cProfile

                prof = cProfile.Profile()
                prof.enable()
            try:
                if self.run.clock == "wall":
                    self.host.run_wall()
                else:
                    sys.setswitchinterval(LOCKSTEP_SWITCH_INTERVAL_S)
                    self.host.run_lockstep()
            except Exception as e:  # noqa: BLE001 - reported through serve()
                self._error = f"{type(e).__name__}: {e}"
                try:  # the recording keeps what led up to it
                    self.host.hooks.exit()
                except Exception:  # noqa: BLE001 - the data plane itself failed
                    pass
            finally:
                if prof is not None:
                    prof.disable()
                    prof.dump_stats(str(Path(prof_dir) / f"{self.host.group}.prof"))
                self._done.set()

        self._thread = threading.Thread(target=loop, name=f"host-{self.host.group}", daemon=True)
        self._thread.start()
        return True

    def _companion(self) -> None:
        """A call runs Python on one of Ray's threads beside the host's real-time loop: that
        thread gets the lowest real-time priority (runtime.realtime: the GIL)."""
        guard = self.host.loop_guard
        if guard is not None and guard.realtime:
            self.host.rt.companion("ray-call")

    def serve(self) -> str | None:
        """Returns when the loop ends (None, or its error); raises ActorDiedError if the process
        dies, which is how the driver notices a crash."""
        self._done.wait()
        return self._error

    def busy_s(self) -> tuple[str, float] | None:
        """(node, seconds) if the host is inside a node callback, else None (waiting or idle)."""
        self._companion()
        cb = self.host.in_callback
        return (cb[0], time.monotonic() - cb[1]) if cb else None

    def stats(self) -> tuple[dict[str, Any], dict[str, int]]:
        """(per-node counters, the host's inbox counters)."""
        self._companion()
        return self.host.stats(), self.host.inbox_stats()

    def realtime(self, wait_s: float = 0.0) -> dict[str, Any]:
        """What the host's time-critical threads got (host.NodeHost.realtime_report); waits up
        to ``wait_s`` for the wall loop to have applied its settings."""
        end = time.monotonic() + wait_s
        while (self.host.rt is not None and self.host.loop_guard is None
               and not self._done.is_set() and time.monotonic() < end):
            time.sleep(0.01)
        return self.host.realtime_report()

    def take_records(self) -> list[bytes]:
        """The MCAP records not yet sent (``[summary, records]`` or ``[]``), for the driver
        before it kills this host as hung: its loop is stuck in a node callback then."""
        return self.host.recording.batch() if self.host.recording is not None else []

    def lifecycle(self, node: str, action: str) -> None:
        """Queue activate/deactivate for ``node``; applied at the next step boundary."""
        self._companion()
        self.host.request_lifecycle(node, action)

    def stop(self) -> None:
        self.host.stopped = True
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.host.shutdown()
