"""fsactors campaign without running a mission: the spec and its errors, the expansion into runs
and their ids, the results files, the baseline comparison, the recording policy, and the runner's
failures (a timeout, a raising task, a dead worker) with stand-in tasks on the session's Ray."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fsactors.campaign.baseline import compare, compare_run, load_baseline
from fsactors.campaign.expand import Run, check_runs, expand, expand_tracks
from fsactors.campaign.results import lap_mean_s, read_csv, write_results
from fsactors.campaign.runner import Journal, Runner, RunSettings, keep_recording, verdict
from fsactors.campaign.spec import load_spec
from fsactors.cli import app
from fsactors.graph.spec import ConfigError

DATA = Path(__file__).parent / "data" / "tracks"


def _spec(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "spec.yaml"
    p.write_text(text)
    return p


def test_a_spec_expands_into_every_combination_with_stable_ids(tmp_path):
    folder = tmp_path / "club"
    folder.mkdir()
    for name in ("oval_eufs.csv", "oval_fssim.yaml"):
        (folder / name).write_text((DATA / name).read_text())
    (folder / "notes.txt").write_text("not a track")
    spec = load_spec(_spec(tmp_path, """
name: t1
missions: [autocross, {name: skidpad, tracks: [default]}]
tracks: ["generated:3-4", club, default]
seeds: [0, "5-6"]
params: {planner.v_max: [8.0, 9.5]}
faults: [[], "sim:gnss_dropout@10+1"]
sets: [controller.t_lookahead=0.5]
include: [{mission: skidpad, seed: 2, faults: ["ekf:crash@10.5"]}]
"""))
    runs = expand(spec, tmp_path)
    grid = 5 * 3 * 2 * 2  # autocross: 5 tracks x 3 seeds x 2 v_max x 2 fault sets
    assert len(runs) == grid + 1 * 3 * 2 * 2 + 1 and len({r.id for r in runs}) == len(runs)
    ids = {r.id: r for r in runs}
    r = ids["autocross/oval_fssim.yaml/model/s5/planner.v_max=9.5/sim:gnss_dropout@10+1"]
    assert Path(r.track) == folder / "oval_fssim.yaml" and r.runtime == "inprocess"
    assert r.sets == ("controller.t_lookahead=0.5", "planner.v_max=9.5")
    assert "autocross/generated:4/model/s6/planner.v_max=8.0" in ids
    assert {r.label for r in runs if r.mission == "skidpad"} == {"default"}
    crash = ids["skidpad/default/model/s2/ekf:crash@10.5"]
    assert crash.runtime == "actors"  # a crash takes its process down: not in process
    assert len({r.folder for r in runs}) == len(runs)
    # the setup is not part of a run's name: the same runs under another setup compare
    other = expand(spec.model_copy(update={"sets": []}), tmp_path, sets=("planner.v_max=7",))
    assert [r.id for r in other] == [r.id for r in runs]
    assert expand(spec, tmp_path, "actors")[0].runtime == "actors"


@pytest.mark.parametrize("text,where", [
    ("missions: [skidpad]\nseeds: ['3-1']\n", "field 'seeds': seeds: range '3-1' runs backwards"),
    ("missions: [skidpad]\nseed: [1]\n", "field 'seed': Extra inputs are not permitted"),
    ("missions: [skidpad]\nparams: {v_max: [1]}\n", "field 'params': 'v_max': expected NODE.PARAM"),
    ("missions: [skidpad]\ntimeout_s: 0\n", "field 'timeout_s'"),
    ("missions: []\n", "field 'missions'"),
    ("- skidpad\n", "expected a mapping"),
    ("missions: [skidpad\n", "not YAML"),
])
def test_a_bad_spec_is_one_line_naming_the_file_and_field(tmp_path, text, where):
    p = _spec(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_spec(p)
    assert any(line.startswith(f"{p}: ") and where in line for line in e.value.problems), e.value.problems


def test_bad_tracks_and_runs_are_named(tmp_path):
    twin = tmp_path / "a"
    twin.mkdir()
    (twin / "oval_eufs.csv").write_text((DATA / "oval_eufs.csv").read_text())
    with pytest.raises(ConfigError, match="also in"):
        expand_tracks([str(DATA), str(twin)], tmp_path)
    with pytest.raises(ConfigError, match="no such file or folder"):
        expand_tracks(["missing.csv"], tmp_path)
    with pytest.raises(ConfigError, match="generated:x"):
        expand_tracks(["generated:x"], tmp_path)
    spec = load_spec(_spec(tmp_path, "missions: [skidpad]\nfaults: [[nobody:crash@1]]\n"
                                     "params: {planner.v_max: [9.0, -1.0]}\n"))
    problems = check_runs(expand(spec, tmp_path))
    assert any(p.startswith("skidpad/default/model/s0/planner.v_max=-1.0/nobody:crash@1: ")
               and "v_max" in p for p in problems), problems
    assert any("names no node of this graph: 'nobody'" in p for p in problems), problems
    bad_fault = load_spec(_spec(tmp_path, "missions: [skidpad]\nfaults: [ekf:explode@1]\n"))
    with pytest.raises(ConfigError, match="explode"):
        expand(bad_fault, tmp_path)


def _row(run_id="skidpad/default/model/s0", status="ok", laps=(6.2, 6.3), cones=0,
         completed=True, ebs_ms=None, **kw):
    return {"run_id": run_id, "mission": run_id.split("/")[0], "track": "default", "seed": 0,
            "perception": "model", "params": {"planner.v_max": 9.0}, "faults": [], "sets": [],
            "status": status, "reason": "" if status == "ok" else "lost worker: the run's process died",
            "passed": completed, "verdict": "", "completed": completed,
            "laps": [{"index": i + 1, "time_s": t, "timed": True} for i, t in enumerate(laps)],
            "cones_hit": cones, "ebs_triggered": ebs_ms is not None, "ebs_reaction_ms": ebs_ms,
            "latency": {"imu->command": {"p50_ms": 2.5}}, "wall_s": 3.0, "sim_time_s": 40.0,
            "disk_bytes": 100, "folder": "f", **kw}


def test_the_baseline_flags_each_kind_of_regression_and_passes_an_identical_run():
    old = _row(ebs_ms=20.0)
    assert compare_run(old, dict(old)) == []
    assert compare_run(old, _row(completed=False, ebs_ms=20.0)) == [
        "finished before, not now (None)"]
    assert compare_run(old, _row(cones=2, ebs_ms=20.0)) == ["new cone hit: 0 -> 2 cones"]
    assert compare_run(old, _row(laps=(6.2, 6.5), ebs_ms=20.0)) == [
        "lap 2 slower: 6.300 -> 6.500 s (tolerance 2.0%)"]
    assert compare_run(old, _row(laps=(6.2, 6.5), ebs_ms=20.0), lap_tolerance=0.05) == []
    assert compare_run(old, _row(ebs_ms=60.0)) == [
        "E-stop later than 50 ms: 60 ms (before: 20.0)"]
    assert compare_run(old, _row()) == ["no E-stop now (before: after 20 ms)"]
    lost = compare_run(_row(completed=False), _row(status="failed", completed=False, laps=()))
    assert lost == ["failed now: lost worker: the run's process died"]
    assert compare_run(_row(laps=(6.2, 6.3)), _row(laps=(6.2,))) == ["laps: 2 before, 1 now"]
    regs = compare([old, _row("other")], [_row(cones=1, ebs_ms=20.0), _row("new")])
    assert [str(r) for r in regs] == ["skidpad/default/model/s0: new cone hit: 0 -> 1 cones"]


def test_results_round_trip_through_csv_and_the_summary_marks_failures(tmp_path):
    rows = [_row(), _row("skidpad/default/model/s1", status="failed", completed=False, laps=())]
    (tmp_path / "runs" / "f").mkdir(parents=True)
    (tmp_path / "runs" / "f" / "report.png").write_bytes(b"png")
    write_results(tmp_path, rows, {"name": "t"})
    header = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["run_id", "mission", "track"] and "latency.imu->command.p50_ms" in header
    back = read_csv(tmp_path / "results.csv")
    assert back[0]["laps"] == rows[0]["laps"] and back[0]["completed"] is True
    assert back[0]["params"] == {"planner.v_max": 9.0} and back[0]["lap_mean_s"] == 6.25
    assert back[1]["ebs_reaction_ms"] is None and back[1]["status"] == "failed"
    assert compare(back, rows) == []  # what the CSV says is what the rows say
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["totals"]["runs"] == 2 and doc["totals"]["failed"] == 1
    page = (tmp_path / "summary.html").read_text()
    assert "<td class=fail>" in page and 'href="runs/f/report.png"' in page
    assert "lost worker: the run&#x27;s process died" in page and "s0: 6.25" in page
    assert lap_mean_s({"laps": [{"time_s": 9.0, "timed": False}]}) is None
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="no run_id column"):
        load_baseline(tmp_path / "other.csv")
    with pytest.raises(ValueError, match="cannot read"):
        load_baseline(tmp_path / "missing.csv")


def test_the_recording_policy_and_the_verdict():
    assert keep_recording("failed", ok=True, passed=True) is False
    assert keep_recording("failed", ok=False, passed=False) is True
    assert keep_recording("failed", ok=True, passed=False) is True
    assert keep_recording("none", ok=False, passed=False) is False
    assert keep_recording("all", ok=True, passed=True) is True
    plain = Run("skidpad", "default", "default", 0)
    faulted = Run("skidpad", "default", "default", 0, faults=("ekf:crash@10.5",))
    assert verdict(plain, {"completed": True}) == ""
    stop = {"completed": False, "ebs_triggered": True, "final_as_state": "emergency",
            "emergency_reason": "ekf: missed heartbeat"}
    assert verdict(faulted, stop) == ""
    assert verdict(plain, stop) == "not completed (AS emergency: ekf: missed heartbeat)"


def test_the_journal_skips_a_half_written_line(tmp_path):
    j = Journal(tmp_path / "results.jsonl")
    j.append(_row("a"))
    j.append(_row("b"))
    with j.path.open("a") as f:
        f.write('{"run_id": "c", "sta')  # killed while writing
    assert list(j.load()) == ["a", "b"]


@pytest.mark.ray
def test_the_runner_records_a_hang_a_crash_and_a_dead_worker_and_goes_on(ray_cluster, tmp_path):
    def task(run: Run, settings: RunSettings) -> dict:
        if run.seed == 1:
            time.sleep(60)
        if run.seed == 2:
            raise RuntimeError("boom")
        if run.seed == 3:
            os._exit(17)
        return {"run_id": run.id, "status": "ok", "reason": ""}

    runs = [Run("skidpad", "default", "default", s) for s in range(5)]
    journal = Journal(tmp_path / "results.jsonl")
    seen = []
    runner = Runner(runs, RunSettings(out=str(tmp_path)), journal, timeout_s=8.0, jobs=2,
                    task=task, on_progress=lambda p: seen.append((p.done, p.failed)))
    rows = {r["run_id"]: r for r in runner.run()}
    reasons = {r.seed: rows[r.id]["reason"] for r in runs}
    assert reasons[0] == reasons[4] == ""
    assert reasons[1] == "timeout: still running after 8 s"
    assert reasons[2].startswith("crash: RuntimeError: boom")
    assert reasons[3] == "lost worker: the run's process died"
    assert all(rows[r.id]["status"] == ("ok" if r.seed in (0, 4) else "failed") for r in runs)
    assert set(journal.load()) == set(rows) and seen[-1] == (5, 3)


def test_cli_input_errors_are_one_line_and_exit_2(tmp_path):
    cli = CliRunner()
    good = _spec(tmp_path, "missions: [skidpad]\n")
    for args, msg in [
        ([str(tmp_path / "missing.yaml")], "cannot read"),
        ([str(good), "--runtime", "fast"], "--runtime: must be one of auto, inprocess, actors"),
        ([str(good), "--baseline", str(tmp_path / "old.csv")], "--baseline: cannot read"),
        ([str(good), "--set", "planner.v_max"], "expected NODE.PARAM=VALUE"),
        ([str(good), "--set", "planner.v_max=-3"], "v_max"),
        ([str(good), "--address", "nohost"], "expected HOST:PORT"),
    ]:
        res = cli.invoke(app, ["campaign", *args])
        assert res.exit_code == 2, (args, res.output)
        lines = [x for x in res.output.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and msg in lines[0], res.output


def test_a_mission_run_refuses_what_the_in_process_runtime_cannot_host(tmp_path):
    from fsactors.app.mission_run import RunError, RunOptions, run_mission

    with pytest.raises(RunError, match="--runtime: must be one of actors, inprocess, not 'ray'"):
        run_mission(RunOptions(runtime="ray", out=tmp_path))
    for kw in ({"clock": "wall"}, {"dashboard": True}, {"address": "127.0.0.1:6379"}):
        with pytest.raises(RunError, match="--runtime inprocess: runs the lockstep clock"):
            run_mission(RunOptions(runtime="inprocess", out=tmp_path, **kw))



def test_an_in_process_mission_run_writes_the_report_of_an_actor_run(tmp_path):
    """The parts of a report that come from the driver: the trace, the recording and what the
    hosts got for real time (lockstep: nothing asked), under the in-process runtime's group."""
    from fsactors.app.mission_run import RunOptions, run_mission
    from fsactors.runtime.inprocess import GROUP

    r = run_mission(RunOptions(mission="acceleration", out=tmp_path, runtime="inprocess",
                               max_time_s=2.0, trace=True))
    assert r["final_as_state"] in ("ready", "driving") and r["sim_time_s"] >= 2.0
    assert set(r["realtime"]) == {GROUP} and r["realtime"][GROUP]["realtime"] is None
    assert json.loads((tmp_path / "trace.json").read_text())
    assert (tmp_path / "run.mcap").stat().st_size > 0