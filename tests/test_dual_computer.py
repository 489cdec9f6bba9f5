"""Dual computer (issue 10, item 5): two ``ray start`` nodes on this machine, a head with {onboard}
and a second node with {incar}. The CAN gateway runs on incar and the rest on the head; an
acceleration run completes; losing the incar node while driving ends in the VCU's own comms-loss
emergency (100 ms: nobody is left to put an E-stop request on the bus).

The cluster lives in its own process (tests/helpers/dual_computer.py), which ends every process it
started by PID and removes its temp dir; this test checks that too and, if the script had to be
killed, ends what is left of it by the same temp dir.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import psutil
import pytest

pytestmark = pytest.mark.slow
SCRIPT = Path(__file__).parent / "helpers" / "dual_computer.py"
DEADLINE_S = 420  # the script's own deadline (it then cleans up and reports); the test's is later


def _leftovers(marker: str) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if any(marker in a for a in (p.info["cmdline"] or ())):
                out.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return out


@pytest.fixture(scope="module")
def dual():
    tmp = tempfile.mkdtemp(prefix="fsa-dual-", dir="/tmp")  # short: Ray's socket paths
    env = {**os.environ, "FSA_DUAL_DEADLINE_S": str(DEADLINE_S)}
    proc = subprocess.Popen([sys.executable, str(SCRIPT), tmp], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=SCRIPT.parents[2])
    try:
        out, err = proc.communicate(timeout=DEADLINE_S + 90)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)  # the script cleans up on SIGTERM
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    finally:
        left = _leftovers(tmp)
        for p in left:  # only if the script could not clean up itself
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        psutil.wait_procs(left, timeout=10)
        existed = Path(tmp).exists()
        shutil.rmtree(tmp, ignore_errors=True)
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    assert lines, f"no JSON from {SCRIPT.name} (rc {proc.returncode}):\n{err[-4000:]}"
    res = json.loads(lines[-1])
    res["_rc"], res["_stderr"], res["_left"], res["_tmp_existed"] = proc.returncode, err, left, existed
    return res


def test_dual_computer_cleans_up(dual):
    assert dual["leftover"] == [] and dual["_left"] == [], "processes of the cluster outlived it"
    assert not dual["_tmp_existed"], "the script left its temp dir"


def test_dual_computer_stays_on_loopback(dual):
    listeners = dual.get("run1", {}).get("non_loopback_listeners")
    assert listeners == [], f"the cluster listens beyond 127.0.0.1 (None: not checked): {listeners}"


def test_placement_on_two_node_cluster(dual):
    """A head with {onboard} and a second node with {incar}: the gateway group lands on incar,
    and the messages the relay there sends come back to the head."""
    assert dual["ok"], f"{dual.get('error')}\n{dual.get('traceback')}\n{dual['_stderr'][-3000:]}"
    small = dual["small_graph"]
    assert dual["incar_node"] != dual["head_node"]
    assert small["placement"]["gateway"] == dual["incar_node"]
    assert small["placement"]["core"] == dual["head_node"]
    assert small["count"] > 10


def test_gateway_on_incar_mission_completes(dual):
    assert dual["ok"], f"{dual.get('error')}\n{dual.get('traceback')}\n{dual['_stderr'][-3000:]}"
    assert dual["_rc"] == 0
    head, incar = dual["head_node"], dual["incar_node"]
    assert head and incar and head != incar
    assert dual["driver_node"] == head  # the driver is on the head: losing incar leaves it running
    run = dual["run1"]
    assert run["placement"]["gateway"] == incar
    assert {g: n for g, n in run["placement"].items() if g != "gateway"} == {
        "core": head, "master": head, "sim": head}
    assert run["dataplane"]["tcp"] == "all"  # every link over TCP, as between two computers
    assert all(a and a.startswith("127.0.0.1:") for a in run["dataplane"]["tcp_addresses"].values())
    # every host's inbox counters reach the report: no frame dropped, no connection refused
    assert run["dataplane"]["inbox"] == {g: {"bad_frames": 0, "refused": 0}
                                         for g in ("core", "gateway", "master", "sim")}
    assert run["completed"] and run["final_as_state"] == "finished"
    assert not run["ebs_triggered"] and run["events"] == []
    assert len(run["laps"]) == 1
    # the clock check ran over both nodes: one machine, one clock (lockstep would not refuse)
    clocks = run["clocks"]
    assert set(clocks["nodes"]) == {head, incar} and clocks["bound_ms"] == 5.0
    assert all(abs(c["clock"]["offset_ms"]) <= c["clock"]["rtt_ms"] / 2 + 0.5
               for c in clocks["nodes"].values())


def test_losing_incar_while_driving_is_a_comms_loss_emergency(dual):
    assert dual["ok"], f"{dual.get('error')}\n{dual.get('traceback')}\n{dual['_stderr'][-3000:]}"
    run = dual["run2"]
    assert run["placement"]["gateway"] == dual["incar_node"]
    assert run["kill_as"] == "driving" and run["kill_speed"] > 1.0
    assert any(k.endswith(":raylet") for k in run["killed"])
    assert any("HostActor" in k for k in run["killed"])
    assert not dual["incar_alive_after"]
    assert [(e["group"], e["what"]) for e in run["events"]] in ([("gateway", "died")],
                                                                 [("gateway", "hung")])
    assert run["final_as_state"] == "emergency" and run["ebs_triggered"]
    # the gateway is gone: nobody puts an E-stop request on the bus, the VCU's 100 ms comms
    # timeout brakes (the master saw the missed heartbeat first but has no way to the bus)
    assert run["estop_request_t_s"] is None
    assert 90.0 <= run["ebs_reaction_ms"] <= 200.0
    assert "can_gateway" in run["emergency_reason"]
    assert not run["completed"]
