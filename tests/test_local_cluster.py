"""fsactors.runtime.local_cluster without Ray: how it finds a node's processes by its temp dir, the
sockets it reports as listening beyond loopback, and that stop() ends them by PID. Stand-in
processes play the nodes (a real two-node cluster: tests/test_dual_computer.py)."""

from __future__ import annotations

import subprocess
import sys

import psutil
import pytest

from fsactors.runtime.local_cluster import LocalCluster, processes_of

# listens on 0.0.0.0 (argv[1] == "wide") or 127.0.0.1, says its port, then waits to be ended
LISTENER = ("import socket, sys, time; s = socket.socket(); "
            "s.bind(('0.0.0.0' if sys.argv[1] == 'wide' else '127.0.0.1', 0)); s.listen(); "
            "print(s.getsockname()[1], flush=True); time.sleep(120)")


@pytest.fixture
def nodes(tmp_path):
    """Two stand-in nodes under tmp_path: n0 listens on every interface, n01 on loopback."""
    procs = {}
    for name, where in (("n0", "wide"), ("n01", "loop")):
        p = subprocess.Popen([sys.executable, "-c", LISTENER, where, f"--temp-dir={tmp_path}/{name}"],
                             stdout=subprocess.PIPE, text=True)
        procs[name] = (p, int(p.stdout.readline()))
    cluster = LocalCluster(tmp_path)
    cluster.node_dirs = [f"{tmp_path}/n0", f"{tmp_path}/n01"]
    yield cluster, procs
    for p, _ in procs.values():
        p.kill()
        p.wait()


def test_finds_a_node_by_its_temp_dir_only(nodes):
    cluster, procs = nodes
    assert [p.pid for p in processes_of(cluster.node_dirs[0])] == [procs["n0"][0].pid]
    assert {p.pid for p in cluster.processes()} == {p.pid for p, _ in procs.values()}


def test_reports_only_the_socket_beyond_loopback(nodes):
    cluster, procs = nodes
    pid, port = procs["n0"][0].pid, procs["n0"][1]
    assert cluster.non_loopback_listeners() == [f"{pid}:{psutil.Process(pid).name()} 0.0.0.0:{port}"]


def test_stop_ends_every_node(nodes):
    cluster, procs = nodes
    ended = cluster.stop()
    assert len(ended) == 2 and cluster.processes() == []
    assert all(p.wait(timeout=5) is not None for p, _ in procs.values())
