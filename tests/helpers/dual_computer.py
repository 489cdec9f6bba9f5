"""Dual computer on one machine: two ``ray start`` nodes (a head with {"onboard": 1}, a second node
with {"incar": 1}), then (1) an acceleration run to completion and (2) an acceleration run in which
the incar node is killed while driving. Prints one JSON line with what both runs reported. The
data plane runs as between two machines (TCP between every two hosts, FSACTORS_DATAPLANE_TCP).

Own process (it needs its own Ray); own temp dir (argv[1], or a fresh one under /tmp). Every process
it started is ended by PID and the temp dir removed, whatever happens. Never ``ray stop``.

The incar node is started through the ray CLI's own ``main()`` with one patch: Ray's CLI refuses to
add a worker node unless RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=1, and with that set it also replaces
``--node-ip-address=127.0.0.1`` by the machine's routable address (scripts.py: the check in
``start()`` and ``services.resolve_ip_for_localhost``), so plain ``ray start`` cannot put a second
node on loopback. The head is the plain CLI.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

KILL_AT_S = 10.5  # simulated; the car leaves the line at ~9.2 s
STEP_S = 0.01  # progress() reports the last completed step: t = 10.49 means step 10.5 s is next
T0 = time.perf_counter()
tmp = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="fsa-dual-", dir="/tmp")
Path(tmp).mkdir(parents=True, exist_ok=True)
TOKEN = Path(tmp) / "auth_token"
os.environ["RAY_TMPDIR"] = tmp
os.environ["RAY_AUTH_TOKEN_PATH"] = str(TOKEN)
os.environ["RAY_AUTH_MODE"] = "token"
os.environ.pop("RAY_ADDRESS", None)
os.environ.pop("FSACTORS_RAY_CLUSTER", None)  # loopback (ray_host sets RAY_ENABLE_..._CLUSTER=0)
os.environ["FSACTORS_IPC_DIR"] = f"{tmp}/ipc"  # the runs' data-plane sockets, removed with tmp
# the data plane as between two machines: TCP (with the run's token) between every two hosts
os.environ["FSACTORS_DATAPLANE_TCP"] = "all"

import psutil  # noqa: E402

from fsactors.runtime.ray_host import FAST_HEALTH, prepare_ray_env  # noqa: E402

prepare_ray_env(tmp)  # writes the token the nodes and the driver share
BIN = Path(sys.executable).parent
HEAD_DIR, INCAR_DIR = f"{tmp}/h", f"{tmp}/w"  # each node's own Ray temp dir: how its processes are found
# A loaded 2-core machine can take >15 s to start a node's dashboard agent; the raylet then gives
# up waiting for its port file and exits: wait longer.
NODE_ENV = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0",
            "RAY_agent_register_timeout_ms": "120000"}
WRAP = ("import sys; from ray._private import ray_constants as c, services as s; "
        "c.ENABLE_RAY_CLUSTER = True; s.resolve_ip_for_localhost = lambda h: h; "
        "from ray.scripts.scripts import main; sys.argv[0] = 'ray'; main()")


class Deadline(Exception):
    pass


def _on_signal(signum, frame):  # noqa: ARG001 - SIGTERM/SIGALRM: run the finally blocks
    raise Deadline(f"signal {signum}")


signal.signal(signal.SIGTERM, _on_signal)
signal.signal(signal.SIGALRM, _on_signal)
signal.alarm(int(os.environ.get("FSA_DUAL_DEADLINE_S", "540")))


def log(msg: str) -> None:
    print(f"[dual {time.perf_counter() - T0:6.1f}s] {msg}", file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def procs_of(marker: str) -> list[psutil.Process]:
    """Processes whose command line names ``marker`` (a node's temp dir), and their descendants."""
    found: dict[int, psutil.Process] = {}
    for p in psutil.process_iter(["cmdline"]):
        if p.pid == os.getpid():
            continue
        try:
            if any(marker in a for a in (p.info["cmdline"] or ())):
                found[p.pid] = p
                for c in p.children(recursive=True):
                    found[c.pid] = c
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return list(found.values())


def kill(procs: list[psutil.Process], term_first: bool) -> list[str]:
    names = []
    for p in procs:
        try:
            names.append(f"{p.pid}:{p.name()}")
            p.terminate() if term_first else p.kill()
        except psutil.NoSuchProcess:
            pass
    if term_first:
        _, alive = psutil.wait_procs(procs, timeout=10)
        for p in alive:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        procs = alive
    psutil.wait_procs(procs, timeout=10)
    return names


def ray_start(args: list[str], wrapped: bool) -> None:
    cmd = ([sys.executable, "-c", WRAP] if wrapped else [str(BIN / "ray")]) + ["start", *args]
    r = subprocess.run(cmd, env=NODE_ENV, capture_output=True, text=True, timeout=180)
    if r.returncode != 0:
        raise RuntimeError(f"ray start failed ({r.returncode}): {r.stderr[-2000:]}")


def start_cluster() -> str:
    port = free_port()

    def common() -> list[str]:  # each node its own ports
        return ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--object-store-memory=100000000",
                "--disable-usage-stats", f"--dashboard-agent-listen-port={free_port()}",
                f"--metrics-export-port={free_port()}", f"--runtime-env-agent-port={free_port()}"]

    ray_start(["--head", f"--port={port}", '--resources={"onboard": 1}', f"--temp-dir={HEAD_DIR}",
               "--include-dashboard=false", f"--dashboard-port={free_port()}",
               f"--ray-client-server-port={free_port()}", f"--system-config={json.dumps(FAST_HEALTH)}",
               *common()], wrapped=False)
    log(f"head up at 127.0.0.1:{port}")
    ray_start([f"--address=127.0.0.1:{port}", '--resources={"incar": 1}', f"--temp-dir={INCAR_DIR}",
               f"--node-manager-port={free_port()}", *common()], wrapped=True)
    log("incar node up")
    return f"127.0.0.1:{port}"


def mission(address: str, out: Path, kill_incar: bool, state: dict) -> dict:
    from fsactors.app.mission_run import RunOptions, run_mission

    def progress(p: dict) -> None:
        if kill_incar and "killed" not in state and p["t"] + STEP_S >= KILL_AT_S - 1e-9:
            state["kill_as"], state["kill_speed"], state["kill_t"] = p["as"], p["speed"], p["t"]
            state["killed"] = kill(procs_of(INCAR_DIR), term_first=False)
            state["kill_wall"] = time.perf_counter()
            log(f"killed the incar node after step t={p['t']:.2f} s ({p['as']}, {p['speed']:.1f} m/s): "
                f"{len(state['killed'])} processes")

    # run_mission joins the cluster only through init_ray(address) beforehand (as the CLI does)
    opts = RunOptions(mission="acceleration", out=out, record=False, max_time_s=40.0,
                      address=address)
    w0 = time.perf_counter()
    report = run_mission(opts, progress)
    state["wall_s"] = round(time.perf_counter() - w0, 1)
    if "kill_wall" in state:
        state["after_kill_wall_s"] = round(time.perf_counter() - state.pop("kill_wall"), 1)
    keep = ("completed", "final_as_state", "ebs_triggered", "estop_request_t_s", "ebs_reaction_ms",
            "emergency_reason", "events", "placement", "sim_time_s", "laps", "stop_distance_m",
            "as_history", "final_master_state", "wall_time_s", "dataplane")
    return {**{k: report.get(k) for k in keep}, **state}


def main() -> dict:
    import ray

    from fsactors.runtime.ray_host import init_ray

    address = start_cluster()
    init_ray(address=address, namespace="fsa-dual")
    nodes = ray.nodes()
    head = [n["NodeID"] for n in nodes if n["Alive"] and n["Resources"].get("onboard")]
    incar = [n["NodeID"] for n in nodes if n["Alive"] and n["Resources"].get("incar")]
    res: dict = {"address": address, "head_node": head[0] if head else None,
                 "incar_node": incar[0] if incar else None,
                 "driver_node": ray.get_runtime_context().get_node_id()}
    if len(head) != 1 or len(incar) != 1:
        raise RuntimeError(f"expected one onboard and one incar node: {nodes}")
    log("run 1: acceleration to completion")
    res["run1"] = mission(address, Path(tmp) / "run1", kill_incar=False, state={})
    log(f"run 1: {res['run1']['final_as_state']} in {res['run1']['wall_s']} s")
    log("run 2: acceleration, incar node killed at 10.5 s")
    res["run2"] = mission(address, Path(tmp) / "run2", kill_incar=True, state={})
    log(f"run 2: {res['run2']['final_as_state']} in {res['run2']['wall_s']} s")
    res["incar_alive_after"] = any(n["Alive"] for n in ray.nodes() if n["NodeID"] == res["incar_node"])
    return res


if __name__ == "__main__":
    result: dict = {"ok": False}
    try:
        result = {**main(), "ok": True}
    except BaseException as e:  # noqa: BLE001 - reported in the JSON line; cleanup below
        result["error"] = f"{type(e).__name__}: {e}"
        result["traceback"] = traceback.format_exc()[-3000:]
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # finish cleaning up
        try:
            import ray

            ray.shutdown()
        except Exception:  # noqa: BLE001
            pass
        left = kill(procs_of(INCAR_DIR), term_first=True) + kill(procs_of(HEAD_DIR), term_first=True)
        kill(procs_of(tmp), term_first=False)  # anything else that names the temp dir
        result["cleanup_killed"] = len(left)
        result["leftover"] = [p.pid for p in procs_of(tmp)]
        if os.environ.get("FSA_DUAL_KEEP"):  # debugging: keep the nodes' logs
            shutil.copytree(tmp, os.environ["FSA_DUAL_KEEP"], dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("*.sock", "sockets", "plasma*"))
        shutil.rmtree(tmp, ignore_errors=True)
        result["script_wall_s"] = round(time.perf_counter() - T0, 1)
        print(json.dumps(result, default=str), flush=True)
    sys.exit(0 if result.get("ok") else 1)
