"""Robustness benchmark: every mission on every layout and seed it is judged on, each a real
mission through ``run_mission`` (the path of ``fsactors start``: lockstep clock, no recording)
on the campaign runner (``fsactors.campaign``: each run a Ray task, its graph in that task's
process, ``runtime="inprocess"``, the same message trace as the actors'), with penalties and
lap times against the oracle.

    .venv/bin/python bench/robustness.py --json PATH [--tracks DIR] [--only SUBSTRING]
        [--quick] [--limit N] [--jobs N] [--resume] [--list] [--out DIR]

The combinations (``--list`` prints them), each named ``CATEGORY/MISSION/TRACK/PERCEPTION/sSEED``:

- ``rule``: the FS rule skidpad and acceleration × ``RULE_SEEDS`` (sensor noise);
- ``generated``: ``generated:SEED`` for ``GENERATED_LAYOUTS`` as autocross and as trackdrive (the
  generator's kind differs) × ``GENERATED_NOISE_SEEDS``;
- ``layout``: every track file (``.csv``, ``.yaml``, ``.yml``; format auto-detected by
  ``load_track``) in ``../shared/tracks/`` beside the repository and in ``--tracks DIR``, as
  autocross and trackdrive × ``LAYOUT_SEEDS``; a file whose name says skidpad or acceleration
  runs as that mission instead;
- ``vision``: the rule skidpad and ``VISION_AUTOCROSS`` with ``--perception vision`` ×
  ``VISION_SEEDS``.

``--quick``: a subset (``QUICK``): the rule missions × 5 seeds, the development layouts as
autocross × 1 seed, 5 generated autocross layouts × 1 noise seed.

Per run: finished (the report's ``completed``), final AS state, DNF and emergency reasons, laps
(s), cones hit, off course (with the report's positions), cross-track RMSE (m, truth vs. the true
centre line while v > 1 m/s), the oracle times (``bench/missions.oracles``: the planner's
speed-profile solver on the true centre line with the planner's limits) and the ratios:
``lap_ratio_discovery`` = lap 1 / the oracle from a standing start at the car's start pose timed
between the same gate crossings (``discovery_runup``: like for like; ``lap_ratio_discovery_gate``
against a standing start at the line, favourable), ``lap_ratio_later_max`` = the slowest of
trackdrive's laps 2.. / the flying lap (``global``), ``lap_ratio_skidpad`` = mean timed lap /
``timed_lap_runup``, ``lap_ratio_acceleration`` = run / ``run_runup``; ``wall_s``: the run's
wall time in its task (graph, stepping, report and plots; Ray itself is started before the
first run). A run that raises, dies or overruns ``RUN_TIMEOUT_S`` is recorded with its
``error``.

Totals (also per category under ``by_category``): ``runs``, ``all_finished``, ``cones_hit_total``,
``off_course_total``, ``lap_ratio_discovery_max`` and ``lap_ratio_later_max`` (over the circuit
runs that have the lap; None where none has), ``failed_runs``. ``failures``: each run that
errored, did not finish, hit a cone, went off course or missed a target of ``TARGETS`` (timed
laps against the oracle on every circuit; skidpad and acceleration no slower than before), with
what it missed.

The JSON is rewritten after every run, so an interrupted benchmark keeps what it measured;
``--resume`` keeps the runs already in it (retrying those that errored) and runs the rest.
Ray is started once, in its own ``RAY_TMPDIR`` (removed at the end); ``--jobs N``: N runs at
once (default: one per CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from missions import _fmt, oracles  # bench/missions.py: the oracle lap times

ROOT = Path(__file__).resolve().parent.parent
SHARED_TRACKS = ROOT.parent / "shared" / "tracks"
TRACK_SUFFIXES = (".csv", ".yaml", ".yml")
RULE_MISSIONS = ("skidpad", "acceleration")
CIRCUITS = ("autocross", "trackdrive")
RULE_SEEDS = tuple(range(20))
GENERATED_LAYOUTS = tuple(range(100, 120))
GENERATED_NOISE_SEEDS = (0, 1)
LAYOUT_SEEDS = (0, 1, 2)
VISION_SEEDS = (0, 1, 2)
VISION_AUTOCROSS = "generated:100"
CATEGORIES = ("rule", "generated", "layout", "vision")
RUN_TIMEOUT_S = 1800.0  # s of wall time a run may take (a trackdrive under load: ~10 min)
# --quick: (category, mission) -> the seeds run; generated: the layouts' seeds (noise seed 0)
QUICK = {("rule", "skidpad"): range(5), ("rule", "acceleration"): range(5),
         ("layout", "autocross"): (0,), ("generated", "autocross"): range(100, 105)}
# ratios to the oracle (see the module docstring); skidpad mean timed lap and acceleration run (s)
# no slower than the stack's before this benchmark (6.1-6.5 s, 7.44 s)
TARGETS = {"lap_ratio_discovery": 1.15, "lap_ratio_later_max": 1.05,
           "skidpad_timed_lap_s": 6.5, "acceleration_s": 7.445}


class LayoutError(ValueError):
    """A track folder or file the benchmark cannot use (one line for the user)."""


@dataclass(frozen=True)
class Combo:
    """One run: ``track`` is ``run_mission``'s track spec, ``label`` its short name."""

    category: str
    mission: str
    track: str
    label: str
    seed: int
    perception: str = "model"

    @property
    def name(self) -> str:
        return f"{self.category}/{self.mission}/{self.label}/{self.perception}/s{self.seed}"

    def run(self):
        """The campaign's run of this combination (in process: lockstep, its own graph)."""
        from fsactors.campaign.expand import Run

        return Run(self.mission, self.track, self.label, self.seed, self.perception,
                   runtime="inprocess")


def layout_files(dirs: list[Path]) -> list[tuple[Path, str]]:
    """(file, kind of its layout) for every track file in ``dirs``, each loaded once to check it;
    raises :class:`LayoutError` for a missing folder, an unreadable file or two files of one
    name."""
    from fsactors.sim.track_formats import TrackFormatError, load_track

    found: dict[str, Path] = {}
    out = []
    for d in dirs:
        if not d.is_dir():
            raise LayoutError(f"--tracks {d}: not a folder")
        for p in sorted(f for f in d.iterdir() if f.suffix.lower() in TRACK_SUFFIXES):
            if p.name in found:  # the name is the run's name: two would be indistinguishable
                raise LayoutError(f"{p}: a track of this name is also in {found[p.name].parent}")
            try:
                kind = load_track(p).kind
            except TrackFormatError as e:
                raise LayoutError(str(e)) from None
            except ValueError as e:  # geometry the loader cannot build from the file's cones
                raise LayoutError(f"{p}: {e}") from None
            found[p.name] = p
            out.append((p.resolve(), kind))
    return out


def combos(layouts: list[tuple[Path, str]]) -> list[Combo]:
    """Every combination of the benchmark (see the module docstring), in run order."""
    out = [Combo("rule", m, m, m, s) for m in RULE_MISSIONS for s in RULE_SEEDS]
    out += [Combo("generated", m, f"generated:{g}", f"generated:{g}", s)
            for g in GENERATED_LAYOUTS for m in CIRCUITS for s in GENERATED_NOISE_SEEDS]
    for path, kind in layouts:
        missions = (kind,) if kind in RULE_MISSIONS else CIRCUITS
        out += [Combo("layout", m, str(path), path.name, s) for m in missions for s in LAYOUT_SEEDS]
    out += [Combo("vision", m, t, t, s, "vision")
            for m, t in (("skidpad", "skidpad"), ("autocross", VISION_AUTOCROSS))
            for s in VISION_SEEDS]
    return out


def quick(runs: list[Combo]) -> list[Combo]:
    """The ``--quick`` subset of ``runs`` (see ``QUICK``)."""
    def keep(c: Combo) -> bool:
        seeds = QUICK.get((c.category, c.mission))
        if seeds is None or c.perception != "model":
            return False
        if c.category == "generated":
            return c.seed == 0 and int(c.track.partition(":")[2]) in seeds
        return c.seed in seeds

    return [c for c in runs if keep(c)]


def _ratio(t: float | None, oracle: dict[str, float], key: str) -> float | None:
    return round(t / oracle[key], 3) if t is not None and key in oracle else None


def result_row(c: Combo, row: dict[str, Any], report: dict[str, Any] | None,
               wall_s: float) -> dict[str, Any]:
    """The benchmark's figures of one run, from ``missions.run_one``'s row and the run's
    report.json (None where it wrote none)."""
    res: dict[str, Any] = {"name": c.name, **asdict(c), "wall_s": round(wall_s, 1)}
    if "error" in row:
        return {**res, "error": row["error"]}
    laps = row["laps_s"]
    orc = row.get("oracle_s", {})
    res.update({
        "finished": bool(row["completed"]), "final_as_state": row["final_as_state"],
        "dnf_reason": row["dnf_reason"], "emergency_reason": row["emergency_reason"],
        "laps_s": laps, "cones_hit": row["cones_hit"], "off_course": row["off_course"],
        "cones_hit_xy": (report or {}).get("cones_hit_xy", []),
        "penalties": (report or {}).get("penalties", []),
        "cross_track_rmse_m": row["cross_track_rmse_m"], "oracle_s": orc,
        "sim_time_s": row["sim_time_s"], "run_wall_s": row["wall_time_s"],
        "realtime_factor": row["realtime_factor"], "peak_rss_mib": row["peak_rss_mib"],
    })
    if c.mission == "skidpad":
        t = row.get("mean_timed_lap_s")
        res["skidpad_timed_lap_s"] = round(t, 3) if t is not None else None
        res["lap_ratio_skidpad"] = _ratio(res["skidpad_timed_lap_s"], orc, "timed_lap_runup")
    elif c.mission == "acceleration":
        res["acceleration_s"] = laps[0] if laps else None
        res["lap_ratio_acceleration"] = _ratio(res["acceleration_s"], orc, "run_runup")
    elif c.mission in CIRCUITS:
        first = laps[0] if laps else None
        res["lap_ratio_discovery"] = _ratio(first, orc, "discovery_runup")
        res["lap_ratio_discovery_gate"] = _ratio(first, orc, "discovery")
        later = laps[1:] if c.mission == "trackdrive" else []
        worst, mean = (max(later), float(np.mean(later))) if later else (None, None)
        res["lap_ratio_later_max"] = _ratio(worst, orc, "global")
        res["lap_ratio_later_mean"] = _ratio(mean, orc, "global")
    return res


def problems(r: dict[str, Any]) -> list[str]:
    """What a run missed (empty: a clean run)."""
    if "error" in r:
        return [f"error: {r['error']}"]
    out = []
    if not r["finished"]:
        why = r["dnf_reason"] or r["emergency_reason"]
        out.append(f"not finished (AS {r['final_as_state']}{': ' + why if why else ''})")
    if r["cones_hit"]:
        out.append(f"{r['cones_hit']} cone(s) hit at {r['cones_hit_xy']}")
    if r["off_course"]:
        where = [(p["x"], p["y"]) for p in r["penalties"] if p.get("kind") == "off_course"]
        out.append(f"off course {r['off_course']}x" + (f" at {where}" if where else ""))
    for key, limit in TARGETS.items():
        if r.get(key) is not None and r[key] > limit:
            out.append(f"{key} {r[key]} > {limit}")
    return out


def _max(rows: list[dict[str, Any]], key: str) -> float | None:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return max(vals) if vals else None


def totals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The headline figures over ``rows`` (a run that errored counts as not finished)."""
    ok = [r for r in rows if "error" not in r]
    return {"runs": len(rows),
            "all_finished": bool(rows) and len(ok) == len(rows) and all(r["finished"] for r in ok),
            "cones_hit_total": sum(r["cones_hit"] for r in ok),
            "off_course_total": sum(r["off_course"] for r in ok),
            "lap_ratio_discovery_max": _max(ok, "lap_ratio_discovery"),
            "lap_ratio_later_max": _max(ok, "lap_ratio_later_max"),
            "failed_runs": sum(1 for r in rows if problems(r))}


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals, per-category totals and the failures list of ``rows``."""
    by_cat = {c: totals([r for r in rows if r["category"] == c]) for c in CATEGORIES}
    return {"totals": totals(rows), "by_category": {c: t for c, t in by_cat.items() if t["runs"]},
            "failures": [{"name": r["name"], "problems": p} for r in rows if (p := problems(r))]}


def bench_row(run, report: dict[str, Any], row: dict[str, Any]) -> dict[str, Any]:
    """The figures :func:`result_row` reads, from a campaign row (``row``: its status and
    reason) and the run's report (empty when it gave none), with the oracle times."""
    if row["status"] != "ok" or not report:
        return {"error": row["reason"] or "no report"}
    laps = [lap["time_s"] for lap in report["laps"]]
    timed = [lap["time_s"] for lap in report["laps"] if lap["timed"]]
    out = {"completed": report["completed"], "final_as_state": report["final_as_state"],
           "dnf_reason": report.get("dnf_reason", ""),
           "emergency_reason": report["emergency_reason"], "laps_s": laps,
           "cones_hit": report["cones_hit"], "off_course": report["off_course"],
           "cross_track_rmse_m": report["cross_track_rmse_m"],
           "sim_time_s": report["sim_time_s"], "wall_time_s": report["wall_time_s"],
           "realtime_factor": report["realtime_factor"], "peak_rss_mib": None}
    if run.mission in ("acceleration", "skidpad", "autocross", "trackdrive"):
        out["oracle_s"] = {k: round(v, 3) for k, v in oracle_times(run).items()}
    if run.mission == "skidpad":
        out["mean_timed_lap_s"] = float(np.mean(timed)) if len(timed) == 2 else None
    return out


def oracle_times(run) -> dict[str, float]:
    """The oracle times of ``run`` (``bench/missions.oracles``) with the planner's limits of
    its graph on the car's drive envelope, on the true track of its mission and seed."""
    from fsactors.actors.planner import speed_limits
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.sim.scenario import resolve_track

    graph, _ = build_graph(RunOptions(mission=run.mission, track=run.track, seed=run.seed,
                                      perception=run.perception))
    sim = graph.params["sim"]
    lim = speed_limits(graph.params["planner"], graph.vehicle, envelope=True)
    return oracles(resolve_track(sim.track, sim.mission, run.seed), run.mission, lim)


def robust_task(run, settings) -> dict[str, Any]:
    """A campaign task: the run (``fsactors.campaign.runner.execute``), then its bench figures
    under ``bench`` (a crash computing them is the run's error, not the benchmark's end)."""
    from fsactors.campaign.runner import execute

    row = execute(run, settings)
    folder = Path(settings.out) / run.folder
    report_file = folder / "report.json"
    report = json.loads(report_file.read_text()) if report_file.is_file() else {}
    try:
        row["bench"] = bench_row(run, report, row)
    except Exception as e:  # noqa: BLE001 - reported per run
        row["bench"] = {"error": f"{type(e).__name__}: {e}"}
    row["bench_report"] = {k: report.get(k, []) for k in ("cones_hit_xy", "penalties")}
    return row


def start_ray(root: str) -> None:
    """Start the benchmark's one local Ray (on loopback), in its own temp dir (and token) under
    ``root``; its workers import bench/ (this script's modules) like this process."""
    from fsactors.runtime.ray_host import init_ray, prepare_ray_env

    tmp = tempfile.mkdtemp(prefix="ray-", dir=root)
    os.environ["RAY_TMPDIR"] = tmp
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(Path(tmp) / "auth_token")
    here = str(Path(__file__).resolve().parent)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    prepare_ray_env(tmp)
    init_ray()


def _shutdown_ray() -> None:
    if "ray" in sys.modules:
        sys.modules["ray"].shutdown()


class Results:
    """The benchmark's JSON, rewritten (atomically) after every run."""

    def __init__(self, path: Path | None, resume: bool):
        self.path = path
        old = json.loads(path.read_text()) if resume and path and path.is_file() else {}
        # a run that errored is retried: its error is the harness's, not a result
        self.rows = {r["name"]: r for r in old.get("runs", []) if "error" not in r}

    def add(self, row: dict[str, Any]) -> None:
        self.rows[row["name"]] = row
        self.write()

    def write(self) -> None:
        if self.path is None:
            return
        rows = list(self.rows.values())
        doc = {"host": platform.node(), "cpus": os.cpu_count(), "record": False,
               "clock": "lockstep", "targets": TARGETS, **summary(rows), "runs": rows}
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2, default=str))
        os.replace(tmp, self.path)


HEAD = ["run", "done", "AS", "laps s", "cones", "off", "ratio disc (gate) / later", "xte m",
        "wall s"]


def table_row(r: dict[str, Any]) -> list[str]:
    if "error" in r:
        return [r["name"], "error", r["error"][:60]] + [""] * (len(HEAD) - 3)
    laps = r["laps_s"]
    lap_s = (" ".join(f"{t:.2f}" for t in laps) if len(laps) <= 4 else
             f"{laps[0]:.2f} | {np.mean(laps[1:]):.2f}x{len(laps) - 1}")
    if r["mission"] in CIRCUITS:
        ratio = (f"{_fmt(r['lap_ratio_discovery'], 3)} ({_fmt(r['lap_ratio_discovery_gate'], 3)})"
                 f" / {_fmt(r['lap_ratio_later_max'], 3)}")
    else:
        ratio = _fmt(r.get(f"lap_ratio_{r['mission']}"), 3)
    return [r["name"], "yes" if r["finished"] else "NO", r["final_as_state"], lap_s or "-",
            str(r["cones_hit"]), str(r["off_course"]), ratio, _fmt(r["cross_track_rmse_m"], 3),
            _fmt(r["wall_s"], 1)]


def print_table(rows: list[dict[str, Any]]) -> None:
    body = [table_row(r) for r in rows]
    w = [max(len(x) for x in col) for col in zip(HEAD, *body)]
    for line in [HEAD] + body:
        print("  ".join(x.ljust(n) for x, n in zip(line, w)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures as JSON here (after every run)")
    ap.add_argument("--tracks", type=Path, help="another folder of track files (any format)")
    ap.add_argument("--only", help="run only the combinations whose name contains this")
    ap.add_argument("--limit", type=int, help="run at most this many combinations")
    ap.add_argument("--jobs", type=int, help="runs at once (default: one per CPU)")
    ap.add_argument("--quick", action="store_true", help="only the QUICK subset")
    ap.add_argument("--resume", action="store_true", help="skip the runs already in --json")
    ap.add_argument("--list", action="store_true", help="print the combinations, run nothing")
    ap.add_argument("--out", help="keep the runs' report.json here (default: a temp folder)")
    args = ap.parse_args()
    if (args.jobs is not None and args.jobs < 1) or (args.limit is not None and args.limit < 0):
        ap.error("--jobs must be >= 1 and --limit >= 0")
    if args.resume and not args.json:
        ap.error("--resume needs --json")
    dirs = [SHARED_TRACKS] if SHARED_TRACKS.is_dir() else []
    if not dirs:
        print(f"note: no development layouts ({SHARED_TRACKS} missing)", file=sys.stderr)
    try:
        chosen = combos(layout_files(dirs + ([args.tracks] if args.tracks else [])))
    except LayoutError as e:
        ap.exit(2, f"robustness: {e}\n")
    if args.quick:
        chosen = quick(chosen)
    if args.only:
        chosen = [c for c in chosen if args.only in c.name]
    try:
        results = Results(args.json, args.resume)
    except (OSError, ValueError) as e:
        ap.exit(2, f"robustness: --resume: cannot read {args.json}: {e}\n")
    fresh = [c for c in chosen if c.name not in results.rows]
    todo = fresh[:args.limit]
    if args.list:
        for c in todo:
            print(c.name)
        counts = Counter(c.category for c in todo)
        print(f"{len(todo)} runs: " + ", ".join(f"{k} {counts[k]}" for k in CATEGORIES))
        return
    try:  # a path that cannot be written fails now, not after the first run
        results.write()
    except OSError as e:
        ap.exit(2, f"robustness: --json {args.json}: {e.strerror or e}\n")
    print(f"{len(todo)} runs ({len(chosen) - len(fresh)} already in {args.json})", flush=True)
    tmp_root = tempfile.mkdtemp(prefix="fsa-robust-")
    out_root = args.out or str(Path(tmp_root) / "runs")
    done: list[dict[str, Any]] = []

    def record(row: dict[str, Any]) -> None:
        done.append(row)
        results.add(row)
        print("  ".join(table_row(row)), flush=True)

    from fsactors.campaign.runner import Journal, Runner, RunSettings

    by_id = {c.run().id: c for c in todo}

    def progress(prog) -> None:
        row = prog.last
        if row is None or row["run_id"] not in by_id or row["run_id"] in seen:
            return
        seen.add(row["run_id"])
        c = by_id[row["run_id"]]
        bench = row.get("bench") or {"error": row["reason"] or "no row"}
        record(result_row(c, bench, row.get("bench_report"), row["wall_s"]))

    seen: set[str] = set()
    try:
        start_ray(tmp_root)
        Path(out_root).mkdir(parents=True, exist_ok=True)
        runner = Runner([c.run() for c in todo], RunSettings(out_root, record="none"),
                        Journal(Path(out_root) / "results.jsonl"), timeout_s=RUN_TIMEOUT_S,
                        jobs=args.jobs, task=robust_task, on_progress=progress)
        runner.run()
    finally:
        _shutdown_ray()
        shutil.rmtree(tmp_root, ignore_errors=True)
    print()
    print_table(done)
    res = summary(list(results.rows.values()))
    print(f"\n{'total':26s} value")
    for k, v in res["totals"].items():
        print(f"{k:26s} {v}")
    for f in res["failures"]:
        print(f"FAIL {f['name']}: " + "; ".join(f["problems"]))


if __name__ == "__main__":
    main()
