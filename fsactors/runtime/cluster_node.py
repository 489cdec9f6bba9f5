"""This computer's node of the car's Ray cluster (``fsactors cluster head|join|status|stop``).

A node is one ``ray start`` with this computer's custom resources (the graph's placement names:
``onboard`` for every group by default, ``incar`` for the CAN gateway's) on one interface,
loopback unless another address of this machine is named. Its state lives in a folder
(``node.json``: role, addresses, resources, the PIDs it started; ``ray/``: Ray's temp dir, how
its processes are found again; ``auth_token``): ``stop`` ends those processes by PID, never
``ray stop``.

The cluster token is Ray's own token authentication (Ray >= 2.52; on by default for every cluster
since 2.61): the head generates it (or takes ``--token-file``), the other computer and every
driver read the same file (``RAY_AUTH_TOKEN_PATH``). On loopback Ray's servers listen on
127.0.0.1 only; on another address they listen on every interface (Ray binds loopback or all),
so the token is what keeps other machines out.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import psutil

from fsactors.runtime.local_cluster import (START_TIMEOUT_S, WRAP, kill, processes_of,
                                            ray_start_args)

WORKER_PORTS = (10002, 19999)  # Ray's default range for its worker processes
STATE_FILE = "node.json"
TOKEN_FILE = "auth_token"
BUILTIN_RESOURCES = frozenset({"CPU", "GPU", "memory", "object_store_memory"})
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ClusterError(Exception):
    """A node cannot be started, found or stopped: one line naming the option or file."""


def default_dir() -> Path:
    """The node's state folder: short (Ray's socket paths) and per user."""
    return Path(f"/tmp/fsa-cluster-{os.getuid()}")


def parse_resources(text: str) -> dict[str, float]:
    """``onboard,incar`` (one of each) or ``onboard=2,incar`` or a JSON object."""
    text = text.strip()
    if text.startswith("{"):
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as e:
            raise ClusterError(f"--resources: not a JSON object ({e.msg})") from None
        items = list(raw.items()) if isinstance(raw, dict) else []
    else:
        items = [(k.strip(), v.strip() or "1") for k, _, v in
                 (part.partition("=") for part in text.split(",") if part.strip())]
    out: dict[str, float] = {}
    for name, value in items:
        if not isinstance(name, str) or not _NAME.match(name) or name in BUILTIN_RESOURCES:
            raise ClusterError(f"--resources: {name!r} is not a custom resource name "
                               "(letters, digits, _; not CPU, GPU, memory)")
        try:
            count = float(value)
        except (TypeError, ValueError):
            count = float("nan")
        if not count > 0 or count == float("inf"):
            raise ClusterError(f"--resources: {name}={value!r} must be a number > 0")
        out[name] = count
    if not out:
        raise ClusterError("--resources: names no resource (e.g. onboard or incar)")
    return out


def check_node_ip(ip: str) -> str:
    """``ip`` if it is an address of one of this machine's interfaces (Ray announces it to the
    other computer); 0.0.0.0 and :: are refused (no announceable address)."""
    try:
        addr = ipaddress.ip_address(ip)
    except ValueError:
        raise ClusterError(f"--address: {ip!r} is not an IP address") from None
    if addr.is_unspecified:
        raise ClusterError(f"--address: {ip} is every interface; name the one the other "
                           "computer reaches (Ray announces it)")
    if addr.is_loopback:
        return str(addr)
    mine = {a.address.split("%")[0] for addrs in psutil.net_if_addrs().values() for a in addrs
            if a.family in (socket.AF_INET, socket.AF_INET6)}
    if str(addr) not in mine:
        raise ClusterError(f"--address: {ip} is not an address of this machine "
                           f"(it has: {', '.join(sorted(mine))})")
    return str(addr)


def check_head_port(port: int) -> int:
    """``port`` unless it lies in the range Ray gives its workers."""
    if WORKER_PORTS[0] <= port <= WORKER_PORTS[1]:
        raise ClusterError(f"--port: {port} lies in the range Ray gives its workers "
                           f"({WORKER_PORTS[0]}-{WORKER_PORTS[1]})")
    return port


def host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` of the head."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ClusterError(f"HEAD: expected IP:PORT, got {text!r}")
    return host.strip("[]"), int(port)


@dataclass
class NodeState:
    """What ``node.json`` records of a started node."""

    role: str  # "head" | "worker"
    node_ip: str
    address: str  # the head's IP:PORT (what the other computer and drivers join)
    resources: dict[str, float]
    token_file: str
    ray_dir: str
    pids: list[list[float]] = field(default_factory=list)  # [pid, create_time]

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.node_ip).is_loopback


def ensure_token(path: Path) -> Path:
    """``path``, holding a new random token (owner-only) if it had none."""
    if not path.is_file() or not path.read_text().strip():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(secrets.token_hex(32))
        path.chmod(0o600)
    return path


def node_env(node_ip: str, token_file: Path) -> dict[str, str]:
    """The environment of ``ray start`` and of a driver joining the cluster: token auth with the
    shared file; clusters on only beyond loopback (local_cluster: how a node stays on it)."""
    loop = ipaddress.ip_address(node_ip).is_loopback
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token_file),
           "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0" if loop else "1",
           "RAY_USAGE_STATS_ENABLED": "0", "RAY_agent_register_timeout_ms": "120000"}
    env.pop("RAY_AUTH_TOKEN", None)  # it would win over the file
    env.pop("RAY_ADDRESS", None)
    if loop:
        env.pop("FSACTORS_RAY_CLUSTER", None)
    else:
        env.update(FSACTORS_RAY_CLUSTER="1", FSACTORS_RAY_NODE_IP=node_ip)
    return env


def state_path(state_dir: Path) -> Path:
    return Path(state_dir) / STATE_FILE


def read_state(state_dir: Path) -> NodeState | None:
    """The node recorded in ``state_dir``, or None."""
    p = state_path(state_dir)
    if not p.is_file():
        return None
    try:
        return NodeState(**json.loads(p.read_text()))
    except (json.JSONDecodeError, TypeError) as e:
        raise ClusterError(f"{p}: not a node record ({e})") from None


def start_node(state_dir: Path, node_ip: str, resources: dict[str, float], token_file: Path, *,
               head_port: int | None = None, join: str | None = None,
               num_cpus: int | None = None, object_store_mb: int | None = None,
               system_config: dict | None = None) -> NodeState:
    """Start the node (a head with ``head_port``, else joining ``join``), record it in
    ``state_dir`` and return the record; ClusterError (one line) if it does not start."""
    state_dir = Path(state_dir)
    if head_port is not None:
        check_head_port(head_port)
    old = read_state(state_dir)
    if old is not None and _alive(old):
        raise ClusterError(f"--dir {state_dir}: a {old.role} node already runs there "
                           f"({old.address}); 'fsactors cluster stop' first")
    ray_dir = state_dir / "ray"
    shutil.rmtree(ray_dir, ignore_errors=True)
    ray_dir.mkdir(parents=True)
    args = ray_start_args(node_ip, ray_dir, resources, head_port=head_port, join=join,
                          num_cpus=num_cpus, object_store_mb=object_store_mb,
                          system_config=system_config)
    address = f"{node_ip}:{head_port}" if head_port is not None else str(join)
    state = NodeState("head" if head_port is not None else "worker", node_ip, address,
                      resources, str(token_file), str(ray_dir))
    try:
        r = subprocess.run([sys.executable, "-c", WRAP, "start", *args],
                           env=node_env(node_ip, token_file), capture_output=True, text=True,
                           timeout=START_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        kill(processes_of(str(ray_dir)))
        raise ClusterError(f"ray start did not finish within {START_TIMEOUT_S:.0f} s") from None
    if r.returncode != 0:
        kill(processes_of(str(ray_dir)))
        raise ClusterError(f"ray start failed ({r.returncode}): {_reason(r.stderr or r.stdout)}")
    state.pids = [[p.pid, p.create_time()] for p in processes_of(str(ray_dir))]
    state_path(state_dir).write_text(json.dumps(asdict(state), indent=1))
    return state


def _reason(text: str) -> str:
    """The line of Ray's output that says what went wrong (its last error, else its last)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "Error" in ln or "error" in ln]
    return (errors or lines or [""])[-1]


def _recorded(state: NodeState) -> list[psutil.Process]:
    """The recorded processes that still run (the same process: PID and start time)."""
    out = []
    for pid, created in state.pids:
        try:
            p = psutil.Process(int(pid))
            if abs(p.create_time() - created) < 0.01:
                out.append(p)
        except psutil.NoSuchProcess:
            continue
    return out


def _alive(state: NodeState) -> bool:
    return bool(_recorded(state))


def node_processes(state: NodeState) -> list[psutil.Process]:
    """The node's processes: those it recorded at start, their children (Ray's workers) and any
    other that names its temp dir."""
    found = {p.pid: p for p in _recorded(state)}
    for p in list(found.values()):
        try:
            found.update((c.pid, c) for c in p.children(recursive=True))
        except psutil.NoSuchProcess:
            continue
    found.update((p.pid, p) for p in processes_of(state.ray_dir))
    return list(found.values())


def stop_node(state_dir: Path) -> list[str]:
    """End the node's processes by PID, remove its record and Ray temp dir (the token stays);
    ``"pid:name"`` of each ended."""
    state = read_state(state_dir)
    if state is None:
        raise ClusterError(f"--dir {state_dir}: no node was started there")
    ended = kill(node_processes(state))
    shutil.rmtree(state.ray_dir, ignore_errors=True)
    state_path(state_dir).unlink(missing_ok=True)
    return ended


def driver_command(state: NodeState) -> str:
    """The shell line that runs a mission on this cluster from this computer."""
    env = f"RAY_AUTH_MODE=token RAY_AUTH_TOKEN_PATH={state.token_file}"
    if not state.loopback:
        env += f" FSACTORS_RAY_CLUSTER=1 FSACTORS_RAY_NODE_IP={state.node_ip}"
    return f"{env} fsactors start --address {state.address} ..."


def cluster_report(state: NodeState, timeout_s: float = 60.0) -> dict[str, Any]:
    """Join the cluster as a driver (in a child process, with the node's token) and report its
    nodes, where a task asking for each custom resource lands, and each node's clock against
    this computer's (runtime.clock_check)."""
    try:
        r = subprocess.run([sys.executable, "-m", "fsactors.runtime.cluster_probe",
                            state.address], env=node_env(state.node_ip, Path(state.token_file)),
                           capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise ClusterError(f"the cluster at {state.address} did not answer within "
                           f"{timeout_s:.0f} s") from None
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        tail = [ln.strip() for ln in r.stderr.splitlines() if ln.strip()]
        raise ClusterError(f"cannot query the cluster at {state.address}: "
                           f"{tail[-1] if tail else f'exit {r.returncode}'}")
    return json.loads(lines[-1])
