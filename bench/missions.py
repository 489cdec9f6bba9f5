"""Mission benchmark: every FS mission end to end through ``run_mission`` (the path of
``fsactors start``), lockstep on a local Ray, with lap times against an oracle.

    .venv/bin/python bench/missions.py [--json PATH] [--seed 0] [--missions a,b] [--short]
        [--vision] [--vision-lockstep] [--no-wall] [--out DIR] [--clock lockstep|wall|both]
        [--load N]

Per mission (acceleration, skidpad, autocross, trackdrive, ebs_test, inspection; default tracks;
``--short``: trackdrive on a 140-160 m generated circuit, ``generate(4, "trackdrive")``, saved as
EUFS CSV, instead of the default 321 m one: ~314 s simulated, ~5 min wall here):

- completed, the VCU's final AS state, laps (s), cones hit, off-course excursions;
- lap times against the *oracle*: the planner's own speed-profile solver
  (``oracle_lap_time``) on the true centre line with the planner's limits
  (``fsactors.actors.planner.speed_limits``: ``v_max`` of the mission, ``a_lat_max``,
  ``a_accel``, ``a_brake``, wheelbase, steering angle and rate, the curvature bound and window,
  and the car's drive envelope: what its axles' torque gives at each speed).
  ``lap_time_ratio_discovery``: lap 1 of autocross/trackdrive against a standing start
  (``v_start=0``) at the timing line; ``lap_time_ratio_global``: mean of trackdrive laps 2..10
  against the flying lap (closed, periodic). Skidpad: mean timed lap (laps 2 and 4) against
  ``2πR / v``, R = 9.125 m, v = min(v_max, sqrt(a_lat_max R)). Acceleration: against 75 m from a
  standing start under the drive envelope capped at ``v_max``. Targets: discovery ≤ 1.30,
  global ≤ 1.10.
  Bias: the referee times the *body centre* (wheelbase midpoint) across the gate, and every
  run starts behind it (generated circuits: rear axle 6 m before the line, so the centre has a
  5.2 m run-up and ~6.5 m/s at the line; acceleration: 1.6 m run-up; skidpad: 14.2 m of entry
  lane), so the standing-start oracles are slower than what the car can do and those ratios
  err low (favourable); the skidpad circle oracle leaves out the slowing where the circles
  change, so that ratio errs high. ``*_ratio_runup`` removes both: the same solver from a
  standing start at the car's start position, timed between the same gate crossings (skidpad:
  over the whole figure-of-eight centre line). The planner
  drives a smoothed midline of the cones, within 0.1 % of the centre-line oracle's time on the
  generated circuits. ``--short``: the oracle uses the generator's centre line, not the one
  rebuilt from the saved file's cones (kinked between cones: +7 % on its oracle).
- cross-track RMSE (m, truth vs. true centre line while v > 1 m/s), localisation error p50/p99
  (m, EKF vs. truth), EBS test: RES E-stop time (s, the master's switch to emergency in
  ``as_history``; ``ebs_reaction_ms`` is only set for an injected fault) and stop distance (m);
  real-time factor (simulated s per wall s of the stepping), wall time (s, Ray start included
  for the first run), peak memory: the largest sum of RSS (MiB) of this process and all its
  descendants (raylet, GCS, Ray workers; not the load), sampled every 0.2 s (shared pages count
  once per process, so it overstates); ``cpu_cores``: the CPU time of the same processes during
  the run over its wall time (what share of the cores the run took).
- latency: the report's sensor → command percentiles are on the run clock, which in lockstep
  is simulated time quantised by the 10 ms step: labelled "simulated". Wall latency: skidpad
  with ``clock="wall"`` (model perception), imu → command p50/p99 (ms, targets: p50 ≤ 2 ms, p99
  ≤ the bare 100 Hz ``time.sleep`` loop's wake-up lateness p99 + 5 ms, that loop measured in
  its own process during the same run); with ``--vision`` also wall skidpad with the vision
  perception, camera → command p50 (target ≤ 60 ms).
- ``--vision-lockstep``: every mission again in lockstep with ``perception="vision"`` (the
  rendered stereo camera, detector, tracker with per-box stereo, positioning).
- ``--clock wall``: every mission on the wall clock instead (the car's watchdogs unchanged);
  ``both``: lockstep, then wall, with each wall lap against the same lap in lockstep
  (``laps_vs_lockstep_pct``, the largest relative difference). ``--load N``: N CPU-bound
  processes (normal priority, one session of their own, as another program's would be) beside
  every wall-clock run; the bench itself runs in a session of its own as ``fsactors start``
  does (``fsactors.runtime.session``; ``--shared-session``: the caller's), and a wall row says
  the run's and the hosts' autogroups and the load's (``session``, ``host_autogroups``,
  ``load_autogroup``). A wall row says what the hosts' time-critical threads got
  (``realtime``: group -> thread -> policy and priority; ``rt_demoted``: threads dropped to
  normal priority for spinning). ``--repeat N``: every wall-clock run N times (lockstep runs
  once: the same seed gives the same run); a summary per mission then says in how many runs
  the car finished clean (completed, AS finished or the mission's expected end, no cone, no
  off-course excursion, no emergency but the mission's own) and the laps' largest relative
  difference to lockstep over the runs (the JSON: ``repeat_summary``).

Every run has ``record=False`` (recording every topic to MCAP costs CPU). The machine may be
shared: the JSON has the load average (1/5/15 min) before and after each run.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import multiprocessing as mp
import os
import platform
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil

MISSIONS = ("acceleration", "skidpad", "autocross", "trackdrive", "ebs_test", "inspection")
SKIDPAD_R = 9.125  # m, centre-line radius of the skidpad circles
ACCEL_M = 75.0  # m, acceleration start line to finish line
TARGETS = {"discovery": 1.30, "global": 1.10, "wall_imu_p50_ms": 2.0,
           "wall_p99_over_wakeup_ms": 5.0, "camera_p50_ms": 60.0}


class PeakRss:
    """Largest sum of RSS (MiB) over this process and its descendants in its session (not the
    load's), sampled every ``period`` s on a background thread while the ``with`` block runs;
    also the CPU time (s) those processes used meanwhile (``cpu_s``: each one's last reading
    less its first; a process that ends between samples loses its last ``period``)."""

    def __init__(self, period: float = 0.2, exclude: set[int] | None = None):
        self.period, self.exclude, self.peak_mib = period, exclude or set(), 0.0
        self._stop = threading.Event()
        self._cpu: dict[int, tuple[float, float]] = {}  # pid -> (first, last) CPU s
        self._sampled = False
        self._names: dict[int, str] = {}

    @property
    def cpu_s(self) -> float:
        return sum(last - first for first, last in self._cpu.values())

    def cpu_by_process(self) -> dict[str, float]:
        """CPU s per kind of process (this one "driver", Ray's daemons and workers by their
        process title), largest first."""
        out: dict[str, float] = collections.Counter()
        for pid, (first, last) in self._cpu.items():
            out[self._names.get(pid, "?")] += last - first
        return {k: round(v, 2) for k, v in sorted(out.items(), key=lambda kv: -kv[1])}

    def sample(self) -> float:
        me = psutil.Process()
        sid = os.getsid(0)
        total = 0
        for p in [me] + me.children(recursive=True):
            if p.pid in self.exclude:
                continue
            try:
                if os.getsid(p.pid) != sid:
                    continue
                total += p.memory_info().rss
                t = p.cpu_times()
            except (psutil.Error, OSError):  # gone between listing and reading
                continue
            cpu = t.user + t.system
            if p.pid not in self._names:
                try:
                    title = " ".join(p.cmdline()) or p.name()
                except psutil.Error:
                    title = "?"
                self._names[p.pid] = ("driver" if p.pid == me.pid
                                      else os.path.basename(title.split()[0])[:40])
            # a process there at the first sample counts from it; one started since, from 0
            first = self._cpu.get(p.pid, (0.0 if self._sampled else cpu, 0.0))[0]
            self._cpu[p.pid] = (first, cpu)
        self._sampled = True
        return total / 2**20

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self.peak_mib = max(self.peak_mib, self.sample())

    def __enter__(self) -> PeakRss:
        self.peak_mib = self.sample()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.sample()


def wakeup_loop(stop: Any, out: Any, period: float = 0.01) -> None:
    """A bare 100 Hz ``time.sleep`` loop (own process): lateness (s) of each wake-up."""
    late: list[float] = []
    nxt = time.monotonic() + period
    while not stop.is_set():
        time.sleep(max(0.0, nxt - time.monotonic()))
        late.append(time.monotonic() - nxt)
        nxt += period
    out.put(late)


def _times_along(xy: np.ndarray, lim: Any, marks: list[float]) -> list[float]:
    """Standing start at ``xy[0]``: the solver's speed profile on the open line, time (s) at
    each arc position in ``marks`` (m)."""
    from fsactors.planning.speed_profile import speed_profile

    prof = speed_profile(xy, lim, closed=False, v_start=0.0)
    ds, vs = np.diff(prof.s), prof.speed[:-1] + prof.speed[1:]
    t = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(vs, 1e-9))])
    return [float(np.interp(m, prof.s, t)) for m in marks]


def oracles(track: Any, mission: str, lim: Any) -> dict[str, float]:
    """Oracle times (s) for ``mission`` on ``track`` (see the module docstring)."""
    from fsactors.planning.speed_profile import oracle_lap_time
    from fsactors.sim.tracks import arc_length

    x, y, yaw = track.start_pose
    start = np.array([x, y]) + 0.5 * lim.wheelbase * np.array([math.cos(yaw), math.sin(yaw)])
    line = np.asarray(track.centerline, float)  # as is: a linear resample would put kinks in it
    gate = 0.5 * (np.asarray(track.gates[0][0]) + np.asarray(track.gates[0][1]))
    near = lambda p: int(np.argmin(np.hypot(*(line - p).T)))  # noqa: E731
    if mission == "skidpad":
        v = min(lim.v_max, math.sqrt(lim.a_lat_max * SKIDPAD_R))
        path = line[near(start):]  # has points on the timing line itself
        s, d = arc_length(path), np.hypot(*(path - gate).T)
        on = np.flatnonzero(d < 0.5)
        passes = np.split(on, np.flatnonzero(np.diff(s[on]) > 5.0) + 1)  # 5 passes of the line
        t = _times_along(path, lim, [float(s[g[np.argmin(d[g])]]) for g in passes])
        return {"timed_lap": 2 * math.pi * SKIDPAD_R / v,
                "timed_lap_runup": 0.5 * ((t[2] - t[1]) + (t[4] - t[3]))}
    if mission == "acceleration":
        straight = np.c_[np.linspace(0.0, ACCEL_M, 301), np.zeros(301)]
        run_up = float(np.hypot(*(gate - start)))
        axis = np.c_[np.linspace(0.0, run_up + ACCEL_M, 401), np.zeros(401)]
        t = _times_along(axis, lim, [run_up, run_up + ACCEL_M])
        return {"run": oracle_lap_time(straight, lim, closed=False, v_start=0.0),
                "run_runup": t[1] - t[0]}
    # circuits: roll the closed line to start at the gate; the run-up is its tail from the start
    line = np.roll(line, -near(gate), axis=0)
    k = near(start)
    path = np.vstack([line[k:], line, line[:1]])
    run_up = float(arc_length(line[k:])[-1] + np.hypot(*(line[0] - line[-1])))
    lap = float(arc_length(line, closed=True)[-1])
    t = _times_along(path, lim, [run_up, run_up + lap])
    return {"discovery": oracle_lap_time(line, lim, closed=True, v_start=0.0),
            "discovery_runup": t[1] - t[0],
            "global": oracle_lap_time(line, lim, closed=True)}


# the load: N spinning processes of one session of their own, as another program started beside
# the run would be (one autogroup: runtime/session.py)
SPIN = "import os, sys\nfor _ in range(int(sys.argv[1]) - 1):\n    if not os.fork():\n        break\nwhile True:\n    pass\n"


def start_load(n: int) -> Any:
    """``n`` CPU-bound processes (normal priority) in one new session; None for 0."""
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-c", SPIN, str(n)],
                            start_new_session=True) if n else None


def stop_load(load: Any) -> None:
    """End the load's processes: its session's process group, which only they are in."""
    import signal

    if load is not None:
        os.killpg(load.pid, signal.SIGKILL)
        load.wait(5)


def _autogroup(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/autogroup").read_text().strip()
    except OSError:
        return None


def run_one(mission: str, seed: int, out: Path, track: str | None = None, clock: str = "lockstep",
            perception: str = "model", true_track: Any = None, load: int = 0) -> dict[str, Any]:
    """One mission run; returns its row of figures. ``true_track``: the generator's Track behind a
    track file, for the oracle (a file's centre line is rebuilt from the cones, with kinks).
    ``load``: CPU-bound processes beside a wall-clock run."""
    from fsactors.app.mission_run import RunError, RunOptions, run_mission
    from fsactors.graph.loader import build_graph
    from fsactors.actors.planner import speed_limits
    from fsactors.sim.scenario import resolve_track

    opts = RunOptions(mission=mission, track=track, seed=seed, clock=clock, perception=perception,
                      record=False, out=out / f"{mission}_{clock}_{perception}")
    row: dict[str, Any] = {"mission": mission, "clock": clock, "perception": perception,
                           "track": track or "default", "load_before": os.getloadavg()}
    wake = spinners = None
    if clock == "wall":  # the bare timer's wake-up lateness during the same run
        ctx = mp.get_context("spawn")
        stop, q = ctx.Event(), ctx.Queue()
        wake = ctx.Process(target=wakeup_loop, args=(stop, q), daemon=True)
        wake.start()
        spinners = start_load(load)
        row["load_processes"] = load
        row["load_autogroup"] = _autogroup(spinners.pid) if spinners is not None else None
    try:
        with PeakRss(exclude={wake.pid} if wake else None) as mem:
            rep = run_mission(opts)
    except RunError as e:
        row["error"] = str(e)
        return row
    finally:
        stop_load(spinners)
        if wake is not None:
            stop.set()
            late = np.asarray(q.get(timeout=60)) * 1e3
            wake.join(10)
            row["wakeup_p50_ms"] = round(float(np.percentile(late, 50)), 3)
            row["wakeup_p99_ms"] = round(float(np.percentile(late, 99)), 3)
    row["load_after"] = os.getloadavg()
    laps = [lap["time_s"] for lap in rep["laps"]]
    timed = [lap["time_s"] for lap in rep["laps"] if lap["timed"]]
    loc = rep.get("localisation") or {}
    row.update({
        "completed": rep["completed"], "final_as_state": rep["final_as_state"],
        "emergency_reason": rep["emergency_reason"], "dnf_reason": rep.get("dnf_reason", ""),
        "laps_s": laps, "cones_hit": rep["cones_hit"], "off_course": rep["off_course"],
        "cross_track_rmse_m": rep["cross_track_rmse_m"],
        "loc_p50_m": loc.get("p50_m"), "loc_p99_m": loc.get("p99_m"), "loc_max_m": loc.get("max_m"),
        "sim_time_s": rep["sim_time_s"], "wall_time_s": rep["wall_time_s"],
        "realtime_factor": rep["realtime_factor"], "peak_rss_mib": round(mem.peak_mib, 1),
        "cpu_s": round(mem.cpu_s, 1), "cpu_s_by_process": mem.cpu_by_process(),
        "cpu_cores": round(mem.cpu_s / max(rep["wall_time_s"], 1e-9), 2),
        "latency_" + ("simulated" if clock == "lockstep" else "wall"): rep["latency"],
    })
    if clock == "wall":
        got = {g: (h.get("realtime") or {}).get("threads", {}) for g, h in rep["realtime"].items()}
        row["realtime"] = {g: {n: f"{t['policy']} {t['priority']}" for n, t in th.items()}
                           for g, th in got.items()}
        row["rt_demoted"] = [f"{g}/{n}: {t['demoted']}" for g, th in got.items()
                             for n, t in th.items() if t["demoted"]]
        row["session"] = rep["session"]
        row["host_autogroups"] = sorted({(h.get("session") or {}).get("autogroup") or "-"
                                         for h in rep["realtime"].values()})
        row["rt_refused"] = sorted({t["refused"] for th in got.values() for t in th.values()
                                    if t["refused"]})
    if mission == "ebs_test":
        row["estop_t_s"] = next((t for t, s in rep["as_history"] if s == "emergency"), None)
        row["estop_request_t_s"] = rep["estop_request_t_s"]
        row["ebs_reaction_ms"] = rep["ebs_reaction_ms"]
        row["stop_distance_m"] = rep["stop_distance_m"]
    graph, _ = build_graph(opts)
    if mission in ("acceleration", "skidpad", "autocross", "trackdrive"):
        lim = speed_limits(graph.params["planner"], graph.vehicle, envelope=True)
        sim = graph.params["sim"]
        orc = oracles(true_track or resolve_track(sim.track, sim.mission, seed), mission, lim)
        row["oracle_s"] = {k: round(v, 3) for k, v in orc.items()}
        ratio = lambda t, o: round(t / orc[o], 3) if t is not None else None  # noqa: E731
        if mission == "skidpad":
            t = float(np.mean(timed)) if len(timed) == 2 else None
            row["mean_timed_lap_s"] = t
            row["lap_time_ratio_skidpad"] = ratio(t, "timed_lap")
            row["lap_time_ratio_skidpad_runup"] = ratio(t, "timed_lap_runup")
        elif mission == "acceleration":
            t = laps[0] if laps else None
            row["lap_time_ratio_acceleration"] = ratio(t, "run")
            row["lap_time_ratio_acceleration_runup"] = ratio(t, "run_runup")
        else:
            t = laps[0] if laps else None
            row["lap_time_ratio_discovery"] = ratio(t, "discovery")
            row["lap_time_ratio_discovery_runup"] = ratio(t, "discovery_runup")
            if mission == "trackdrive" and len(laps) > 1:
                row["lap_time_ratio_global"] = ratio(float(np.mean(laps[1:])), "global")
                row["lap_time_ratio_global_max"] = ratio(max(laps[1:]), "global")
    return row


def _laps_vs_lockstep(rows: list[dict[str, Any]]) -> None:
    """Each wall row's laps against the lockstep row of the same mission and perception: the
    largest relative difference of one lap (%), in ``laps_vs_lockstep_pct``."""
    lock = {(r["mission"], r["perception"]): r for r in rows if r["clock"] == "lockstep"}
    for r in rows:
        ref = lock.get((r["mission"], r["perception"]))
        if r["clock"] != "wall" or ref is None or "laps_s" not in r or "laps_s" not in ref:
            continue
        w, k = r["laps_s"], ref["laps_s"]
        r["laps_vs_lockstep_pct"] = (round(max(abs(a / b - 1) * 100 for a, b in zip(w, k)), 2)
                                     if w and len(w) == len(k) else None)


def clean(r: dict[str, Any]) -> bool:
    """A run that finished as the mission should: completed, its expected final AS state, no
    cone, no off-course excursion (None: a mission without a referee, inspection), no
    emergency but the EBS test's own."""
    if "error" in r or not r["completed"]:
        return False
    end = "emergency" if r["mission"] == "ebs_test" else "finished"
    return (r["final_as_state"] == end and not r["cones_hit"] and not r["off_course"]
            and (r["mission"] == "ebs_test" or not r["emergency_reason"]))


def repeat_summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per mission and perception, the wall-clock runs: how many, how many clean
    (:func:`clean`), cones and off-course per run, the laps' largest difference to lockstep
    (%) and the imu -> command p50 / p99 (ms) per run."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for r in rows:
        if r["clock"] != "wall":
            continue
        s = out.setdefault((r["mission"], r["perception"]), {
            "mission": r["mission"], "perception": r["perception"], "runs": 0, "clean": 0,
            "cones": [], "off_course": [], "laps_vs_lockstep_pct": [], "imu_p50_ms": [],
            "imu_p99_ms": [], "cpu_cores": [], "ends": []})
        s["runs"] += 1
        s["clean"] += clean(r)
        s["cones"].append(r.get("cones_hit"))
        s["off_course"].append(r.get("off_course"))
        s["laps_vs_lockstep_pct"].append(r.get("laps_vs_lockstep_pct"))
        imu = (r.get("latency_wall") or {}).get("imu->command") or {}
        s["imu_p50_ms"].append(imu.get("p50_ms"))
        s["imu_p99_ms"].append(imu.get("p99_ms"))
        s["cpu_cores"].append(r.get("cpu_cores"))
        s["ends"].append(r.get("error") or r["final_as_state"] + (
            f" ({r['emergency_reason']})" if r["emergency_reason"] else ""))
    return list(out.values())


def print_repeat_summary(summary: list[dict[str, Any]]) -> None:
    for s in summary:
        laps = [v for v in s["laps_vs_lockstep_pct"] if v is not None]
        print(f"{s['mission']} ({s['perception']}, wall): clean {s['clean']} of {s['runs']}; "
              f"cones {s['cones']}, off course {s['off_course']}; laps vs lockstep at most "
              f"{_fmt(max(laps)) if laps else '-'} % (per run {s['laps_vs_lockstep_pct']}); "
              f"imu->command p50 {s['imu_p50_ms']} p99 {s['imu_p99_ms']} ms; CPU cores "
              f"{s['cpu_cores']}; ends {s['ends']}")


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _ratio(r: dict[str, Any]) -> str:
    keys = [k for k in r if k.startswith("lap_time_ratio_") and not k.endswith(("_runup", "_max"))]
    return " ".join(f"{k[15:]} {_fmt(r[k])} ({_fmt(r.get(k + '_runup'))})" for k in keys) or "-"


def table(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    head = ["mission", "clock", "done", "AS", "laps s", "cones", "ratio (run-up)", "xte m",
            "loc p50/p99 m", "RTF", "wall s", "peak MiB"]
    body = []
    for r in rows:
        name = r["mission"] + ("/vision" if r["perception"] == "vision" else "")
        if "error" in r:
            body.append([name, r["clock"], "error", r["error"]] + [""] * (len(head) - 4))
            continue
        laps = r["laps_s"]
        lap_s = (" ".join(f"{t:.2f}" for t in laps) if len(laps) <= 4 else
                 f"{laps[0]:.2f} | {np.mean(laps[1:]):.2f}x{len(laps) - 1}")
        body.append([name, r["clock"], "yes" if r["completed"] else "NO", r["final_as_state"],
                     lap_s or "-", str(r["cones_hit"]), _ratio(r), _fmt(r["cross_track_rmse_m"], 3),
                     f"{_fmt(r['loc_p50_m'], 3)}/{_fmt(r['loc_p99_m'], 3)}",
                     _fmt(r["realtime_factor"]), _fmt(r["wall_time_s"], 1),
                     _fmt(r["peak_rss_mib"], 0)])
    return head, body


def print_table(rows: list[dict[str, Any]]) -> None:
    head, body = table(rows)
    try:
        from rich.console import Console
        from rich.table import Table

        t = Table(title="missions (ratio = lap / oracle, run-up oracle in ())")
        for h in head:
            t.add_column(h)
        for b in body:
            t.add_row(*b)
        Console(width=200).print(t)
    except ImportError:
        w = [max(len(x) for x in col) for col in zip(head, *body)]
        for line in [head] + body:
            print("  ".join(x.ljust(n) for x, n in zip(line, w)))


def notes(rows: list[dict[str, Any]]) -> list[str]:
    """One line per figure the table does not show (latency, EBS, emergencies)."""
    out = []
    for r in rows:
        name = f"{r['mission']} ({r['clock']}, {r['perception']})"
        if r.get("emergency_reason") and r["mission"] != "ebs_test":
            out.append(f"{name}: emergency: {r['emergency_reason']} {r.get('dnf_reason', '')}")
        if r["mission"] == "ebs_test" and "error" not in r:
            out.append(f"{name}: RES E-stop -> AS emergency at {_fmt(r['estop_t_s'])} s, stop "
                       f"distance {_fmt(r['stop_distance_m'])} m (ebs_reaction_ms "
                       f"{_fmt(r['ebs_reaction_ms'])}: set only for an injected fault)")
        for kind in ("simulated", "wall"):
            lat = r.get("latency_" + kind) or {}
            parts = [f"{k} {v['p50_ms']:.1f}/{v['p99_ms']:.1f} ms (n {v['n']})"
                     for k, v in lat.items()]
            if parts:
                out.append(f"{name}: latency p50/p99 [{kind}]: " + ", ".join(parts))
        if "wakeup_p99_ms" in r:
            imu = (r.get("latency_wall") or {}).get("imu->command")
            cam = (r.get("latency_wall") or {}).get("camera->command")
            bound = r["wakeup_p99_ms"] + TARGETS["wall_p99_over_wakeup_ms"]
            line = (f"{name}: bare 100 Hz timer wake-up lateness p50/p99 {r['wakeup_p50_ms']:.2f}/"
                    f"{r['wakeup_p99_ms']:.2f} ms")
            if imu:
                line += (f"; imu->command p50 {imu['p50_ms']:.2f} ms (target <= 2), p99 "
                         f"{imu['p99_ms']:.2f} ms (target <= {bound:.2f})")
            if cam and r["perception"] == "vision":
                line += f"; camera->command p50 {cam['p50_ms']:.1f} ms (target <= 60)"
            out.append(line)
        if "realtime" in r:
            got = ", ".join(f"{g} {'/'.join(sorted(set(th.values())))}"
                            for g, th in r["realtime"].items() if th)
            line = (f"{name}: load {r.get('load_processes', 0)} processes "
                    f"({r.get('load_autogroup') or 'no autogroup'}); run "
                    f"{(r.get('session') or {}).get('autogroup') or 'no autogroup'}, hosts "
                    f"{', '.join(r.get('host_autogroups') or []) or '-'}; "
                    f"real time: {got or 'none'}; the run's processes used "
                    f"{_fmt(r.get('cpu_cores'))} cores")
            if r.get("rt_refused"):
                line += f" (refused: {'; '.join(r['rt_refused'])})"
            if r.get("rt_demoted"):
                line += f"; DEMOTED: {'; '.join(r['rt_demoted'])}"
            if "laps_vs_lockstep_pct" in r:
                line += f"; laps vs lockstep: {_fmt(r['laps_vs_lockstep_pct'])} % at most"
            out.append(line)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures as JSON to this path")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--missions", default=",".join(MISSIONS), help="comma-separated subset")
    ap.add_argument("--short", action="store_true", help="trackdrive on a 140-160 m circuit")
    ap.add_argument("--vision", action="store_true", help="also wall skidpad with vision")
    ap.add_argument("--vision-lockstep", action="store_true",
                    help="also every mission in lockstep with the vision perception")
    ap.add_argument("--no-wall", action="store_true", help="skip the wall-clock skidpad runs")
    ap.add_argument("--out", help="folder for the runs' report.json (default: a temp folder)")
    ap.add_argument("--clock", choices=("lockstep", "wall", "both"), default="lockstep",
                    help="the clock of the mission runs (both: lockstep, then wall)")
    ap.add_argument("--load", type=int, default=0,
                    help="CPU-bound processes beside every wall-clock run")
    ap.add_argument("--repeat", type=int, default=1, help="every wall-clock run this many times")
    ap.add_argument("--shared-session", action="store_true",
                    help="run in the caller's session, not one of its own as fsactors start does")
    args = ap.parse_args()
    if args.load < 0:
        ap.error("--load must be >= 0")
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    missions = [m for m in args.missions.split(",") if m]
    bad = [m for m in missions if m not in MISSIONS]
    if bad:
        ap.error(f"unknown mission(s) {bad}; choose from {','.join(MISSIONS)}")
    if not args.shared_session:  # as the command does, before Ray starts
        from fsactors.runtime.session import own_session

        own_session(program=True)
    out = Path(args.out or tempfile.mkdtemp(prefix="fsa-bench-missions-"))
    track = short = None
    if args.short and "trackdrive" in missions:
        from fsactors.sim import track_formats, tracks

        short = tracks.generate(4, "trackdrive", length_m=(140.0, 160.0))
        track = str(track_formats.save_track(short, out / "short_trackdrive.csv", "eufs"))
    rows = []
    clocks = {"lockstep": ("lockstep",), "wall": ("wall",), "both": ("lockstep", "wall")}
    for clock in clocks[args.clock]:
        for perception in ("model", "vision") if args.vision_lockstep else ("model",):
            for m in missions:
                td = m == "trackdrive"
                for k in range(args.repeat if clock == "wall" else 1):
                    print(f"--- {m} ({clock}, {perception}) {k + 1}", flush=True)
                    where = out if args.repeat == 1 else out / f"run{k + 1}"
                    rows.append(run_one(m, args.seed, where, track=track if td else None,
                                        true_track=short if td else None, perception=perception,
                                        clock=clock, load=args.load))
    if args.clock == "both":
        _laps_vs_lockstep(rows)
    if not args.no_wall and args.clock == "lockstep":
        for perception in ("model", "vision") if args.vision else ("model",):
            for k in range(args.repeat):
                print(f"--- skidpad wall {perception} {k + 1}", flush=True)
                where = out if args.repeat == 1 else out / f"run{k + 1}"
                rows.append(run_one("skidpad", args.seed, where, clock="wall",
                                    perception=perception, load=args.load))
    print_table(rows)
    for line in notes(rows):
        print(line)
    summary = repeat_summary(rows)
    print_repeat_summary(summary)
    import ray

    ray.shutdown()
    if args.json:
        res = {"host": platform.node(), "cpus": os.cpu_count(), "seed": args.seed,
               "short": args.short, "record": False, "targets": TARGETS,
               "repeat": args.repeat, "loadavg_end": os.getloadavg(), "runs": rows,
               "repeat_summary": summary}
        Path(args.json).write_text(json.dumps(res, indent=2, default=str))
    if not args.out:  # the runs' reports went to a folder of our own
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
