"""Ray stays on loopback in a real ``fsactors start``: every socket any process of the run
listens on is bound to 127.0.0.1 (or ::1), whatever imported Ray first.

The run is a subprocess with a clean environment (none of this suite's RAY_* settings, which
tests/conftest.py makes before anything imports Ray), so only fsactors itself keeps Ray local.
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
# Ray imported before fsactors: the order that let Ray bind every interface (driver.py imported
# it before ray_host.py could set the environment it reads at import)
RAY_FIRST = "import ray, sys; from fsactors.cli import main; main()"


def clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "FSACTORS_"))}


def is_loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%")[0])
    mapped = getattr(addr, "ipv4_mapped", None)
    return addr.is_loopback or (mapped is not None and mapped.is_loopback)


def listening(root: psutil.Process) -> set[tuple[str, str, int]]:
    """(process name, address, port) of every TCP listener and bound UDP socket of ``root``
    and its descendants now."""
    found = set()
    try:
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return found
    for p in procs:
        try:
            name = p.name()
            for c in p.net_connections(kind="inet"):
                udp = c.type == socket.SOCK_DGRAM and c.laddr and not c.raddr
                if c.status == psutil.CONN_LISTEN or udp:
                    found.add((name, c.laddr.ip, c.laddr.port))
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
    return found


def test_every_socket_of_a_run_listens_on_loopback(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", RAY_FIRST, "start", "--mission", "skidpad", "--max-time", "4",
         "--quiet", "--no-record", "--out", str(out)],
        cwd=tmp_path, env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: set[tuple[str, str, int]] = set()
    root = psutil.Process(proc.pid)
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        seen |= listening(root)
        time.sleep(0.2)
    if proc.poll() is None:
        proc.kill()
    stdout, stderr = proc.communicate(timeout=30)
    assert (out / "report.json").is_file(), stderr[-3000:]
    assert json.loads((out / "report.json").read_text())["sim_time_s"] > 3.9
    names = {name for name, _, _ in seen}
    assert {"gcs_server", "raylet"} <= names, seen  # the sockets were read while Ray ran
    assert any("HostActor" in n for n in names), seen
    exposed = sorted(s for s in seen if not is_loopback(s[1]))
    assert not exposed, f"listening beyond loopback: {exposed}"
