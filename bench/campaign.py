"""Campaign throughput: simulated seconds per wall second of one run alone and of a campaign of
many runs on this machine, on the actor runtime and in process, and a campaign on a two-node
local Ray cluster (two ``ray start`` nodes on this machine) to show runs placed on both.

    .venv/bin/python bench/campaign.py [--json PATH] [--mission skidpad] [--max-time 10]
        [--runs 8] [--cluster-runs 4] [--no-cluster]

Every figure goes through the campaign runner (``fsactors.campaign.runner``: one Ray task per
run, ``num_cpus=1``, no recording, the report and plots written as in any campaign), with
``--max-time`` seconds of the mission (seeds 0, 1, ...). ``sim/wall``: the runs' simulated
seconds over the wall seconds from the first task's submission to the last row (Ray itself
started before). Keys: ``single_run_sim_per_wall`` (one run, actor runtime),
``inprocess_sim_per_wall`` (one run, in process), ``campaign_sim_per_wall`` and
``campaign_runs`` (``--runs`` runs in process, as many at once as there are CPUs), their
ratios to one run, ``campaign_actors_sim_per_wall`` (with ``--actors-campaign``: the same runs
on the actor runtime),
``two_node_hosts_used`` (the Ray nodes the cluster campaign's runs were placed on, of 2),
``two_node_non_loopback_listeners`` (the sockets of the cluster's processes seen listening beyond
127.0.0.1 while its campaign ran, sampled every 2 s: empty).

Both nodes, and this driver, stay on 127.0.0.1 (``fsactors.runtime.local_cluster``), behind the
run's Ray token; their processes and everything they started are stopped by PID at the end.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

from fsactors.campaign.expand import Run
from fsactors.campaign.runner import Journal, Runner, RunSettings
from fsactors.runtime.local_cluster import LocalCluster
from fsactors.runtime.ray_host import LOCAL_RESOURCES, init_ray, prepare_ray_env


def campaign(runs: list[Run], root: Path, name: str, max_time_s: float) -> dict:
    """Run ``runs`` through the campaign runner; their rows' figures and the wall time."""
    out = root / name
    (out / "runs").mkdir(parents=True)
    runner = Runner(runs, RunSettings(out=str(out / "runs"), record="none", max_time_s=max_time_s),
                    Journal(out / "results.jsonl"), timeout_s=900)
    t0 = time.perf_counter()
    rows = runner.run()
    wall = time.perf_counter() - t0
    sim = sum(r.get("sim_time_s") or 0.0 for r in rows)
    failed = [f"{r['run_id']}: {r['reason']}" for r in rows if r["status"] != "ok"]
    return {"runs": len(rows), "sim_s": round(sim, 2), "wall_s": round(wall, 2),
            "sim_per_wall": round(sim / wall, 3), "nodes": sorted({r["node"] for r in rows}),
            "run_wall_s_mean": round(sum(r["wall_s"] for r in rows) / max(len(rows), 1), 2),
            "failed": failed}


def two_node(root: Path, runs: list[Run], max_time_s: float) -> dict:
    """A campaign on two local ``ray start`` nodes on loopback (head and one more), and the
    sockets of the cluster's processes that listen beyond 127.0.0.1 while it runs."""
    import ray

    cluster = LocalCluster(tempfile.mkdtemp(prefix="fsa-2n-"))
    try:
        cluster.start_node(LOCAL_RESOURCES)
        cluster.start_node(LOCAL_RESOURCES)
        init_ray(address=cluster.address)
        deadline = time.monotonic() + 120
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            if time.monotonic() > deadline:
                raise RuntimeError("the second node did not join")
            time.sleep(0.5)
        seen: set[str] = set()
        stop = threading.Event()  # the sockets are sampled while the runs' workers live
        sampler = threading.Thread(target=_sample_listeners, args=(cluster, seen, stop))
        sampler.start()
        try:
            res = campaign(runs, root, "two_node", max_time_s)
        finally:
            stop.set()
            sampler.join()
        res["cluster_nodes"] = len([n for n in ray.nodes() if n["Alive"]])
        res["non_loopback_listeners"] = sorted(seen)
        return res
    finally:
        ray.shutdown()
        cluster.stop()
        shutil.rmtree(cluster.tmp, ignore_errors=True)


def _sample_listeners(cluster: LocalCluster, seen: set[str], stop: threading.Event) -> None:
    """Add the cluster's non-loopback listeners to ``seen`` every 2 s until ``stop``."""
    while True:
        seen.update(cluster.non_loopback_listeners())
        if stop.wait(2.0):
            return


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--mission", default="skidpad")
    ap.add_argument("--max-time", type=float, default=10.0, help="run seconds per run")
    ap.add_argument("--runs", type=int, default=8, help="runs of the campaign (>= 8)")
    ap.add_argument("--cluster-runs", type=int, default=4, help="runs on the two-node cluster")
    ap.add_argument("--no-cluster", action="store_true", help="skip the two-node cluster")
    ap.add_argument("--actors-campaign", action="store_true",
                    help="also the campaign's runs on the actor runtime")
    args = ap.parse_args()
    if args.runs < 1 or args.cluster_runs < 1 or not args.max_time > 0:
        ap.error("--runs and --cluster-runs must be >= 1, --max-time > 0")
    import ray

    root = Path(tempfile.mkdtemp(prefix="fsa-bench-campaign-"))

    def runs(n: int, runtime: str) -> list[Run]:
        return [Run(args.mission, "default", "default", s, runtime=runtime) for s in range(n)]

    try:
        prepare_ray_env()
        init_ray()
        cpus = int(ray.cluster_resources()["CPU"])
        res = {"single": campaign(runs(1, "actors"), root, "single", args.max_time),
               "single_inprocess": campaign(runs(1, "inprocess"), root, "single_ip", args.max_time),
               "campaign": campaign(runs(args.runs, "inprocess"), root, "campaign", args.max_time)}
        if args.actors_campaign:
            res["campaign_actors"] = campaign(runs(args.runs, "actors"), root, "campaign_actors",
                                              args.max_time)
        ray.shutdown()
        if not args.no_cluster:
            try:
                res["two_node"] = two_node(root, runs(args.cluster_runs, "inprocess"), args.max_time)
            except RuntimeError as e:  # the figures above stand; say why this one is missing
                print(f"two-node cluster: {e}", file=sys.stderr)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        shutil.rmtree(root, ignore_errors=True)
    single, single_ip = res["single"]["sim_per_wall"], res["single_inprocess"]["sim_per_wall"]
    doc = {"host": platform.node(), "cpus": cpus, "mission": args.mission,
           "max_time_s": args.max_time,
           "single_run_sim_per_wall": single, "inprocess_sim_per_wall": single_ip,
           "campaign_sim_per_wall": res["campaign"]["sim_per_wall"],
           "campaign_runs": res["campaign"]["runs"],
           "campaign_vs_single_inprocess": round(res["campaign"]["sim_per_wall"] / single_ip, 2),
           "campaign_vs_single_run": round(res["campaign"]["sim_per_wall"] / single, 2),
           "campaign_actors_sim_per_wall": res.get("campaign_actors", {}).get("sim_per_wall"),
           "two_node_hosts_used": len(res["two_node"]["nodes"]) if "two_node" in res else None,
           "two_node_non_loopback_listeners": res.get("two_node", {}).get("non_loopback_listeners"),
           "details": res}
    print(f"{'what':34s} {'runs':>4s} {'sim s':>7s} {'wall s':>7s} {'sim/wall':>8s}  nodes")
    for key, r in res.items():
        print(f"{key:34s} {r['runs']:4d} {r['sim_s']:7.1f} {r['wall_s']:7.1f} {r['sim_per_wall']:8.3f}"
              f"  {len(r['nodes'])}" + (f"  FAILED {r['failed']}" if r["failed"] else ""))
    for k, v in doc.items():
        if k != "details":
            print(f"{k:34s} {v}")
    if args.json:
        args.json.write_text(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
