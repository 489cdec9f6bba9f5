"""Simulation speed against a base commit: lockstep missions on Ray and in one process, for this
tree and for ``--base REV`` (a temporary git worktree), interleaved in one run.

Each pair runs every mission of ``--missions`` four ways, one child process each (this script,
``fsactors`` imported from the tree in question): base on Ray, this tree on Ray, base in one
process, this tree in one process. A mission runs until the AS is finished (or in emergency) or
``--sim-seconds`` have passed; on Ray as ``fsactors start`` runs it (``run_mission``, no
recording, a fresh local Ray in its own ``RAY_TMPDIR``), in one process with ``InProcess``.

Per run: the real-time factor (simulated s per wall s of the stepping, Ray's start excluded) and
the CPU per simulated second (core-seconds; on Ray the driver, Ray's daemons and every host,
summed over the process tree between the run's first and last progress report; in one process
the process's own CPU). The headline ``rtf_*`` of a tree and mode is the median over the pairs
of (Σ simulated s / Σ wall s) over the missions. Besides: ``sensors_rtf`` (the vehicle model with
every sensor, ``bench/sim.py``'s ``vehicle_rtf``), ``planner_ms`` (``bench/driving.py``) and
``ordering_200_ms`` (``bench/estimation.py``), this tree only.

    .venv/bin/python bench/simspeed.py [--base REV] [--pairs N] [--missions skidpad,autocross]
                                       [--sim-seconds S] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from abtree import ROOT, SESSION_BASE, BaseTreeError, base_tree, run_in

MODES = ("ray", "inprocess")
MISSIONS = ("skidpad", "autocross", "acceleration", "trackdrive", "ebs_test", "inspection")


# --- one run (child process) ---------------------------------------------------------------------


class TreeCpu:
    """CPU seconds (user + system) of this process and all its descendants, sampled: a process
    that has ended keeps its last sample."""

    def __init__(self):
        import psutil

        self._me = psutil.Process()
        self._seen: dict[int, float] = {}

    def sample(self) -> float:
        import psutil

        procs = [self._me]
        try:
            procs += self._me.children(recursive=True)
        except psutil.Error:
            pass
        for p in procs:
            try:
                c = p.cpu_times()
                self._seen[p.pid] = c.user + c.system
            except psutil.Error:
                continue
        return sum(self._seen.values())


def _mission_api():
    """``RunOptions``, ``run_mission`` and ``build_graph`` of the tree being measured: the base
    commit may predate issue 26's move of the mission app and loader out of ``runtime``."""
    try:
        from fsactors.app.mission_run import RunOptions, run_mission
        from fsactors.graph.loader import build_graph
    except ImportError:
        from fsactors.runtime.mission_run import RunOptions, build_graph, run_mission
    return RunOptions, run_mission, build_graph


def run_ray(mission: str, sim_s: float) -> dict:
    RunOptions, run_mission, _ = _mission_api()

    cpu = TreeCpu()
    marks: list[tuple[float, float]] = []  # (simulated s, tree CPU s) at progress reports
    lock = threading.Lock()
    last = [0.0]

    def progress(info: dict) -> None:
        now = time.monotonic()
        if marks and now - last[0] < 0.5:  # sampling the tree costs ~ms: twice a second
            return
        last[0] = now
        with lock:
            marks.append((float(info["t"]), cpu.sample()))

    with tempfile.TemporaryDirectory(prefix="fsactors-simspeed-") as d:
        rep = run_mission(RunOptions(mission=mission, max_time_s=sim_s, record=False,
                                     out=Path(d) / "run"), progress=progress)
    (t0, c0), (t1, c1) = marks[0], marks[-1]
    return {"sim_s": rep["sim_time_s"], "rtf": rep["realtime_factor"],
            "cpu_per_sim_s": (c1 - c0) / max(t1 - t0, 1e-9), "completed": rep["completed"]}


def run_inprocess(mission: str, sim_s: float) -> dict:
    from fsactors.messages import AsState
    from fsactors.runtime.inprocess import InProcess
    RunOptions, _, build_graph = _mission_api()

    g, data = build_graph(RunOptions(mission=mission))
    latest: dict = {}
    run = InProcess(data, g.path, on_message=lambda topic, msg: latest.__setitem__(topic, msg))
    done = (AsState.FINISHED, AsState.EMERGENCY)
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        run.run_for(sim_s, until=lambda r: getattr(latest.get("master/as_status"), "state",
                                                   None) in done)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        sim = run.step * run.run.step_s
    finally:
        run.close()
    state = getattr(latest.get("master/as_status"), "state", None)
    return {"sim_s": sim, "rtf": sim / max(wall, 1e-9), "cpu_per_sim_s": cpu / max(sim, 1e-9),
            "completed": state is AsState.FINISHED}


# --- the comparison ------------------------------------------------------------------------------


ATTEMPTS = 2  # a child's tries: on a loaded machine a local Ray may time out at its start


def child_run(tree: Path, mode: str, mission: str, sim_s: float) -> dict:
    """One mission in a child process on ``tree``, with its own Ray temp folder; tried again
    if it fails, up to ``ATTEMPTS`` times (the last try's error is raised)."""
    for attempt in range(1, ATTEMPTS + 1):
        ray_tmp = Path(tempfile.mkdtemp(prefix="fsr-", dir="/tmp"))  # short: Ray's socket paths
        try:
            return run_in(tree, Path(__file__), ["--child", mode, mission, "--sim-seconds",
                                                 str(sim_s)], env={"RAY_TMPDIR": str(ray_tmp)})
        except RuntimeError as err:
            if attempt == ATTEMPTS:
                raise
            print(f"{mission} {mode} on {tree.name}: {str(err)[-160:]}; trying again", flush=True)
        finally:
            shutil.rmtree(ray_tmp, ignore_errors=True)
    raise ValueError("ATTEMPTS must be at least 1")


def headline(runs: list[dict]) -> float:
    """Median over the pairs of Σ simulated s / Σ wall s over the pair's missions."""
    by_pair: dict[int, list[dict]] = {}
    for r in runs:
        by_pair.setdefault(r["pair"], []).append(r)
    return statistics.median(sum(r["sim_s"] for r in rs) / sum(r["sim_s"] / r["rtf"] for r in rs)
                             for rs in by_pair.values())


def this_tree_figures() -> dict:
    """sensors_rtf, planner_ms, ordering_200_ms of this tree (the other benchmarks' code)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import driving
    import estimation
    import sim

    sensors = max(sim.bench_vehicle(10.0, 100.0, with_sensors=True)["rtf"] for _ in range(3))
    planner_ms, _, _ = driving.time_planner()
    return {"sensors_rtf": round(sensors, 1), "planner_ms": round(planner_ms, 2),
            "ordering_200_ms": round(estimation.ordering_time_ms(200)[0], 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=SESSION_BASE, metavar="REV",
                    help=f"the commit to compare with (default {SESSION_BASE})")
    ap.add_argument("--pairs", type=int, default=3, help="interleaved pairs (default 3)")
    ap.add_argument("--missions", default="skidpad,autocross",
                    help="comma-separated missions (default skidpad,autocross)")
    ap.add_argument("--sim-seconds", type=float, default=90.0,
                    help="longest simulated time of a run (s); a mission ends earlier when done")
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--child", nargs=2, metavar=("MODE", "MISSION"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    missions = [m.strip() for m in args.missions.split(",") if m.strip()]
    bad = [m for m in missions if m not in MISSIONS]
    if bad or not missions or args.pairs < 1 or not args.sim_seconds > 0:
        print(f"--missions takes some of {', '.join(MISSIONS)} (got {args.missions!r}); "
              "--pairs >= 1; --sim-seconds > 0", file=sys.stderr)
        return 2
    if args.child:
        mode, mission = args.child
        if mode not in MODES:
            print(f"--child: mode {mode!r} is not one of {', '.join(MODES)}", file=sys.stderr)
            return 2
        res = (run_ray if mode == "ray" else run_inprocess)(mission, args.sim_seconds)
        Path(args.json).write_text(json.dumps(res))
        return 0

    runs: dict[tuple[str, str], list[dict]] = {(t, m): [] for t in ("base", "this") for m in MODES}
    try:
        with base_tree(args.base) as (tree, commit):
            trees = {"base": tree, "this": ROOT}
            for pair in range(args.pairs):
                for mission in missions:
                    for mode in MODES:
                        for side in ("base", "this"):
                            r = child_run(trees[side], mode, mission, args.sim_seconds)
                            r.update(pair=pair, mission=mission)
                            runs[side, mode].append(r)
                            print(f"pair {pair + 1}/{args.pairs} {mission:<12} {mode:<9} "
                                  f"{side:<4}  sim {r['sim_s']:6.1f} s  RTF {r['rtf']:5.2f}  "
                                  f"CPU {r['cpu_per_sim_s']:5.3f} s/sim s", flush=True)
    except BaseTreeError as err:
        print(f"--base {args.base}: {err}", file=sys.stderr)
        return 2
    res: dict = {"base": commit, "pairs": args.pairs, "missions": missions}
    for side, suffix in (("this", ""), ("base", "_base")):
        for mode in MODES:
            rs = runs[side, mode]
            res[f"rtf_{mode}{suffix}"] = round(headline(rs), 3)
            res[f"cpu_per_sim_s_{mode}{suffix}"] = round(statistics.median(
                r["cpu_per_sim_s"] for r in rs), 3)
            res[f"completed_{mode}{suffix}"] = all(r["completed"] for r in rs)
    res.update(this_tree_figures())
    res["runs"] = {f"{side}/{mode}": rs for (side, mode), rs in runs.items()}

    print(f"\n{'figure':<22} {'base ' + commit[:8]:>14} {'this tree':>10} {'ratio':>6}")
    for mode in MODES:
        for key in (f"rtf_{mode}", f"cpu_per_sim_s_{mode}"):
            a, b = res[f"{key}_base"], res[key]
            print(f"{key:<22} {a:>14.3f} {b:>10.3f} {b / a:>6.2f}")
    for key in ("sensors_rtf", "planner_ms", "ordering_200_ms"):
        print(f"{key:<22} {'':>14} {res[key]:>10}")
    checks = [("rtf_ray >= 2.5 x rtf_ray_base", res["rtf_ray"] >= 2.5 * res["rtf_ray_base"]),
              ("rtf_ray >= 0.8 x rtf_inprocess", res["rtf_ray"] >= 0.8 * res["rtf_inprocess"]),
              ("sensors_rtf >= 100", res["sensors_rtf"] >= 100),
              ("planner_ms <= 5", res["planner_ms"] <= 5),
              ("ordering_200_ms <= 10", res["ordering_200_ms"] <= 10)]
    for name, ok in checks:
        print(f"target {name:<32} {'met' if ok else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
