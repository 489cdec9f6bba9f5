"""Dual computer on one machine: two ``ray start`` nodes (a head with {"onboard": 1}, a second node
with {"incar": 1}), then (1) an acceleration run to completion and (2) an acceleration run in which
the incar node is killed while driving. Prints one JSON line with what both runs reported. The
data plane runs as between two machines (TCP between every two hosts, FSACTORS_DATAPLANE_TCP).
Before the runs, a three-node graph with a relay in the gateway group shows where ``run_graph``
places groups by their resources.

Own process (it needs its own Ray); own temp dir (argv[1], or a fresh one under /tmp). Every process
it started is ended by PID and the temp dir removed, whatever happens. Never ``ray stop``.

Both nodes run on 127.0.0.1 (``fsactors.runtime.local_cluster``: how a second ``ray start`` node
stays on loopback).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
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

from fsactors.runtime.local_cluster import LocalCluster, kill  # noqa: E402
from fsactors.runtime.ray_host import FAST_HEALTH, prepare_ray_env  # noqa: E402

prepare_ray_env(tmp)  # writes the token the nodes and the driver share
CLUSTER = LocalCluster(tmp, system_config=FAST_HEALTH)


class Deadline(Exception):
    pass


def _on_signal(signum, frame):  # noqa: ARG001 - SIGTERM/SIGALRM: run the finally blocks
    raise Deadline(f"signal {signum}")


signal.signal(signal.SIGTERM, _on_signal)
signal.signal(signal.SIGALRM, _on_signal)
signal.alarm(int(os.environ.get("FSA_DUAL_DEADLINE_S", "540")))


def log(msg: str) -> None:
    print(f"[dual {time.perf_counter() - T0:6.1f}s] {msg}", file=sys.stderr, flush=True)


def start_cluster() -> str:
    CLUSTER.start_node({"onboard": 1})
    log(f"head up at {CLUSTER.address}")
    CLUSTER.start_node({"incar": 1})
    log("incar node up")
    return CLUSTER.address


SMALL_GRAPH = """
groups:
  gateway: {resources: {incar: 1}}
nodes:
  src: {kind: source, group: core}
  gw: {kind: relay, group: gateway, inputs: {in: src/out}}
  back: {kind: sink, group: core, inputs: {in: gw/out}}
"""


def small_graph(out: Path) -> dict:
    """A source and a sink on the head, a relay in the gateway group between them: where
    ``run_graph`` placed each group, and how many messages came back from incar."""
    from fsactors.graph.validate import validate_graph
    from fsactors.graph.yaml_io import load_merged
    from fsactors.runtime.runs import run_graph

    out.mkdir(parents=True, exist_ok=True)
    path = out / "g.yaml"
    path.write_text(SMALL_GRAPH)
    data, origin = load_merged(path)
    res = run_graph(validate_graph(data, path.resolve(), origin), data, sim_time_s=0.3,
                    record=("back/seen",))
    return {"placement": res.placement, "count": res.counts.get("back/seen", 0)}


def mission(address: str, out: Path, kill_incar: bool, state: dict) -> dict:
    from fsactors.app.mission_run import RunOptions, run_mission

    def progress(p: dict) -> None:
        if "non_loopback_listeners" not in state and p["t"] >= 5.0:  # every node and worker up
            state["non_loopback_listeners"] = CLUSTER.non_loopback_listeners()
        if kill_incar and "killed" not in state and p["t"] + STEP_S >= KILL_AT_S - 1e-9:
            state["kill_as"], state["kill_speed"], state["kill_t"] = p["as"], p["speed"], p["t"]
            state["killed"] = kill(CLUSTER.processes(CLUSTER.node_dirs[1]), term_first=False)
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
            "as_history", "final_master_state", "wall_time_s", "dataplane", "clocks")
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
    res["small_graph"] = small_graph(Path(tmp) / "small")
    log(f"small graph: placed {res['small_graph']['placement']}")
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
        result["cleanup_killed"] = len(CLUSTER.stop())
        result["leftover"] = [p.pid for p in CLUSTER.processes()]
        if os.environ.get("FSA_DUAL_KEEP"):  # debugging: keep the nodes' logs
            shutil.copytree(tmp, os.environ["FSA_DUAL_KEEP"], dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("*.sock", "sockets", "plasma*"))
        shutil.rmtree(tmp, ignore_errors=True)
        result["script_wall_s"] = round(time.perf_counter() - T0, 1)
        print(json.dumps(result, default=str), flush=True)
    sys.exit(0 if result.get("ok") else 1)
