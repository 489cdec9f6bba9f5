"""``fsactors cluster head|join|status|stop``: bad input is one line and exit 2 before anything
starts; on loopback a head and a node that joins it (two state folders on this machine) hold
their resources, a task asking for each lands on its node, nothing listens beyond 127.0.0.1,
and ``stop`` ends every process they started (by PID)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import psutil
import pytest
from typer.testing import CliRunner

from fsactors.cli import app
from fsactors.runtime.cluster_node import (ClusterError, check_node_ip, host_port,
                                           node_processes, parse_resources, read_state)
from fsactors.runtime.local_cluster import free_port, non_loopback_listeners

ROOT = Path(__file__).resolve().parent.parent


def test_resources_by_name_count_or_json():
    assert parse_resources("onboard") == {"onboard": 1.0}
    assert parse_resources("onboard, incar=2") == {"onboard": 1.0, "incar": 2.0}
    assert parse_resources('{"incar": 0.5}') == {"incar": 0.5}
    for bad, why in (("CPU", "not a custom resource"), ("on board", "not a custom resource"),
                     ("incar=0", "> 0"), ("incar=x", "> 0"), ("", "names no resource"),
                     ("{oops", "not a JSON object"), ("incar=inf", "> 0")):
        with pytest.raises(ClusterError, match=why):
            parse_resources(bad)


def test_interface_must_be_one_of_this_machine():
    assert check_node_ip("127.0.0.1") == "127.0.0.1"
    for bad, why in (("0.0.0.0", "every interface"), ("::", "every interface"),
                     ("192.0.2.254", "not an address of this machine"),
                     ("car.local", "not an IP address")):
        with pytest.raises(ClusterError, match=why):
            check_node_ip(bad)
    assert host_port("10.0.0.1:6379") == ("10.0.0.1", 6379)
    with pytest.raises(ClusterError, match="IP:PORT"):
        host_port("10.0.0.1")


@pytest.mark.parametrize("args, where", [
    (["head", "--address", "0.0.0.0"], "--address: 0.0.0.0 is every interface"),
    (["head", "--resources", "GPU"], "--resources: 'GPU'"),
    (["head", "--port", "15000"], "--port: 15000 lies in the range Ray gives its workers"),
    (["head", "--port", "0"], "--port"),
    (["join", "10.0.0.1"], "--token-file"),
    (["join", "nohost", "--token-file", "TOKEN"], "HEAD: expected IP:PORT"),
    (["join", "127.0.0.1:6379", "--token-file", "EMPTY"], "is empty"),
    (["status"], "no node was started there"),
    (["stop"], "no node was started there"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, args, where):
    (tmp_path / "TOKEN").write_text("x" * 64)
    (tmp_path / "EMPTY").write_text("")
    args = [str(tmp_path / a) if a in ("TOKEN", "EMPTY") else a for a in args]
    r = CliRunner().invoke(app, ["cluster", *args, "--dir", str(tmp_path / "state")])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and where in lines[0], r.output
    assert not (tmp_path / "state").exists()  # nothing written, nothing started


def test_a_stale_record_ends_nothing_and_status_says_why(tmp_path):
    """A record whose PIDs now belong to other processes (PID reuse): stop ends none of them;
    status of a cluster that is gone is one line."""
    state = tmp_path / "state"
    state.mkdir()
    (state / "auth_token").write_text("t" * 64)
    me = psutil.Process()
    (state / "node.json").write_text(json.dumps({
        "role": "head", "node_ip": "127.0.0.1", "address": f"127.0.0.1:{free_port()}",
        "resources": {"onboard": 1}, "token_file": str(state / "auth_token"),
        "ray_dir": str(state / "ray"), "pids": [[me.pid, me.create_time() - 100.0]]}))
    r = CliRunner().invoke(app, ["cluster", "status", "--dir", str(state)])
    assert r.exit_code == 2 and r.output.count("\n") == 1
    assert "cannot query the cluster" in r.output and "Connection refused" in r.output
    r = CliRunner().invoke(app, ["cluster", "stop", "--dir", str(state)])
    assert r.exit_code == 0 and "stopped: 0 process(es)" in r.output and me.is_running()
    assert read_state(state) is None


def _cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("RAY_TMPDIR", "RAY_AUTH_TOKEN_PATH", "RAY_ADDRESS")}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-m", "fsactors.cli", "cluster", *args], env=env,
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.slow
def test_head_and_join_on_loopback():
    tmp = Path(tempfile.mkdtemp(prefix="fsa-cl-", dir="/tmp"))  # short: Ray's socket paths
    head_dir, pc_dir = tmp / "obc", tmp / "pc"
    port = free_port()
    small = ("--num-cpus", "1", "--object-store-mb", "100")
    try:
        r = _cli("head", "--port", str(port), "--dir", str(head_dir), *small)
        assert r.returncode == 0, r.stderr
        assert f"cluster 127.0.0.1:{port}" in r.stdout
        token = head_dir / "auth_token"
        assert token.stat().st_mode & 0o077 == 0 and len(token.read_text()) == 64
        assert (f"RAY_AUTH_MODE=token RAY_AUTH_TOKEN_PATH={token} fsactors start --address "
                f"127.0.0.1:{port}") in r.stdout
        again = _cli("head", "--port", str(free_port()), "--dir", str(head_dir))
        assert again.returncode == 2 and "already runs there" in again.stderr
        r = _cli("join", f"127.0.0.1:{port}", "--token-file", str(token), "--dir", str(pc_dir),
                 *small)
        assert r.returncode == 0, r.stderr
        head, pc = read_state(head_dir), read_state(pc_dir)
        assert (head.role, head.resources, pc.role, pc.resources) == (
            "head", {"onboard": 1.0}, "worker", {"incar": 1.0})

        r = _cli("status", "--dir", str(pc_dir), "--json")
        assert r.returncode == 0, r.stderr
        st = json.loads(r.stdout)
        assert len(st["nodes"]) == 2
        by_res = {k: nid for nid, n in st["nodes"].items() for k in ("onboard", "incar")
                  if k in n["resources"]}
        assert set(by_res) == {"onboard", "incar"} and by_res["onboard"] != by_res["incar"]
        assert st["placement"] == by_res  # each resource's task ran on the node that has it
        for n in st["nodes"].values():  # one machine: one clock, off by the trip's asymmetry
            assert n["ip"] == "127.0.0.1"
            assert abs(n["clock"]["offset_ms"]) <= n["clock"]["rtt_ms"] / 2 + 0.5

        procs = node_processes(head) + node_processes(pc)
        assert any("gcs_server" in p.name() for p in node_processes(head))
        assert any("raylet" in p.name() for p in node_processes(pc))
        assert non_loopback_listeners(procs) == []

        r = _cli("stop", "--dir", str(pc_dir))
        assert r.returncode == 0 and "stopped:" in r.stdout, r.stderr
        r = _cli("stop", "--dir", str(head_dir))
        assert r.returncode == 0, r.stderr
        gone, alive = psutil.wait_procs(procs, timeout=10)
        assert alive == []
        assert read_state(head_dir) is None and not (head_dir / "ray").exists()
        assert token.is_file()  # kept: the other computer's copy stays valid
    finally:
        for d in (tmp / "pc", tmp / "obc"):
            if read_state(d) is not None:
                _cli("stop", "--dir", str(d))
        shutil.rmtree(tmp, ignore_errors=True)
