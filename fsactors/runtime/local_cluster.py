"""A Ray cluster of several ``ray start`` nodes on this machine, all on loopback: a head and nodes
that join it, each with its own temp dir (how its processes are found), stopped with everything
they started by PID (never ``ray stop``).

Ray's CLI refuses to add a node to a cluster unless RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=1, and with
that set it also replaces ``--node-ip-address=127.0.0.1`` by the machine's routable address
(ray/scripts/scripts.py: the check in ``start()`` and ``services.resolve_ip_for_localhost``), so
plain ``ray start`` cannot put a second node on loopback. Every node is therefore started through
the ray CLI's own ``main()`` with those two patched (:data:`WRAP`), while the processes it starts
keep the variable at 0 and listen on 127.0.0.1 only (:meth:`LocalCluster.non_loopback_listeners`).
The nodes share the caller's environment, the Ray token included (``prepare_ray_env``).
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import psutil

WRAP = ("import sys; from ray._private import ray_constants as c, services as s; "
        "c.ENABLE_RAY_CLUSTER = True; s.resolve_ip_for_localhost = lambda h: h; "
        "from ray.scripts.scripts import main; sys.argv[0] = 'ray'; main()")
START_TIMEOUT_S = 180.0  # a node's start on a loaded 2-core machine


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def kill(procs: list[psutil.Process], term_first: bool = True) -> list[str]:
    """End ``procs`` (SIGTERM, then SIGKILL after 10 s; or SIGKILL at once); ``"pid:name"`` of each."""
    names = []
    for p in procs:
        try:
            names.append(f"{p.pid}:{p.name()}")
            p.terminate() if term_first else p.kill()
        except psutil.NoSuchProcess:
            pass
    if term_first:
        _, procs = psutil.wait_procs(procs, timeout=10)
        for p in procs:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
    psutil.wait_procs(procs, timeout=10)
    return names


def processes_of(marker: str) -> list[psutil.Process]:
    """Processes (other than this one) with an argument that is or lies under the path ``marker``,
    and their descendants."""
    found: dict[int, psutil.Process] = {}
    for p in psutil.process_iter(["cmdline"]):
        if p.pid == os.getpid():
            continue
        try:
            if any(a.endswith(marker) or marker + "/" in a for a in (p.info["cmdline"] or ())):
                found[p.pid] = p
                found.update((c.pid, c) for c in p.children(recursive=True))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return list(found.values())


def ray_start_args(node_ip: str, ray_dir: str | Path, resources: dict[str, float], *,
                   head_port: int | None = None, join: str | None = None,
                   num_cpus: int | None = None, object_store_mb: int | None = None,
                   system_config: dict | None = None) -> list[str]:
    """``ray start`` arguments of a head (``head_port``) or of a node joining ``join``. The
    agents' ports are chosen free so that two nodes can share one machine."""
    args = [f"--node-ip-address={node_ip}", "--disable-usage-stats",
            f"--resources={json.dumps(resources)}", f"--temp-dir={ray_dir}",
            f"--dashboard-agent-listen-port={free_port()}",
            f"--dashboard-agent-grpc-port={free_port()}", f"--metrics-export-port={free_port()}",
            f"--runtime-env-agent-port={free_port()}", f"--node-manager-port={free_port()}"]
    if num_cpus is not None:
        args.append(f"--num-cpus={num_cpus}")
    if object_store_mb is not None:
        args.append(f"--object-store-memory={object_store_mb * 1_000_000}")
    if head_port is not None:
        args += ["--head", f"--port={head_port}", "--include-dashboard=false",
                 f"--dashboard-port={free_port()}", f"--ray-client-server-port={free_port()}"]
        if system_config:
            args.append(f"--system-config={json.dumps(system_config)}")
    else:
        args.append(f"--address={join}")
    return args


class LocalCluster:
    """Ray nodes on 127.0.0.1 under the directory ``tmp`` (short: Ray's socket paths): the first
    node started is the head, with ``system_config``; one CPU and 100 MB of object store each."""

    def __init__(self, tmp: str | Path, system_config: dict | None = None):
        self.tmp = str(tmp)
        self.system_config = system_config or {}
        self.address: str | None = None  # the head's HOST:PORT once started
        self.node_dirs: list[str] = []  # each node's Ray temp dir, head first
        # a loaded 2-core machine can take >15 s to start a node's dashboard agent; the raylet
        # then gives up waiting for its port file and exits: wait longer
        self.env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                    "RAY_USAGE_STATS_ENABLED": "0", "RAY_agent_register_timeout_ms": "120000"}

    def start_node(self, resources: dict[str, float]) -> str:
        """Start a node with the custom ``resources`` (the head if it is the first) and return its
        temp dir once ``ray start`` says it runs (RuntimeError if it fails)."""
        node_dir = f"{self.tmp}/n{len(self.node_dirs)}"
        port = free_port() if self.address is None else None
        args = ray_start_args("127.0.0.1", node_dir, resources, head_port=port, join=self.address,
                              num_cpus=1, object_store_mb=100, system_config=self.system_config)
        self.node_dirs.append(node_dir)  # before it starts: stop() finds what a failed start left
        r = subprocess.run([sys.executable, "-c", WRAP, "start", *args], env=self.env,
                           capture_output=True, text=True, timeout=START_TIMEOUT_S)
        if r.returncode != 0:
            raise RuntimeError(f"ray start failed ({r.returncode}): {r.stderr[-2000:]}")
        if self.address is None:
            self.address = f"127.0.0.1:{port}"
        return node_dir

    def processes(self, node_dir: str | None = None) -> list[psutil.Process]:
        """The processes of one node (by its temp dir), or of every node and anything else that
        names ``tmp``."""
        return processes_of(node_dir or self.tmp)

    def non_loopback_listeners(self) -> list[str]:
        """The cluster's sockets beyond loopback (:func:`non_loopback_listeners`)."""
        return non_loopback_listeners(self.processes())

    def stop(self) -> list[str]:
        """End every node's processes, the last started first, then anything left that names
        ``tmp``; ``"pid:name"`` of each ended."""
        ended = []
        for node_dir in reversed(self.node_dirs):
            ended += kill(processes_of(node_dir))
        return ended + kill(processes_of(self.tmp), term_first=False)


def non_loopback_listeners(procs: list[psutil.Process]) -> list[str]:
    """``"pid:name ip:port"`` of every socket of ``procs`` that listens (TCP) or is bound (UDP)
    on an address other than loopback: empty when they keep to loopback."""
    out = []
    for p in procs:
        try:
            conns = p.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        for c in conns:
            listening = c.status == psutil.CONN_LISTEN or c.type == socket.SOCK_DGRAM
            if listening and c.laddr and not _loopback(c.laddr.ip):
                out.append(f"{p.pid}:{p.name()} {c.laddr.ip}:{c.laddr.port}")
    return sorted(set(out))


def _loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip)
    return addr.is_loopback or bool(getattr(addr, "ipv4_mapped", None) and addr.ipv4_mapped.is_loopback)
