"""bench/robustness.py without running a mission: its combinations (categories, names, a
--tracks folder in two formats) and its totals and failures on made-up run results."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import robustness as rb  # noqa: E402

from fsactors.sim import tracks  # noqa: E402
from fsactors.sim.track_formats import save_track  # noqa: E402


@pytest.fixture(scope="module")
def extra(tmp_path_factory) -> Path:
    """A --tracks folder: a circuit as EUFS CSV, another as FSSIM YAML, the rule skidpad as
    FSSIM, and a file that is no track format (ignored: not .csv/.yaml)."""
    d = tmp_path_factory.mktemp("tracks")
    save_track(tracks.generate(5, "autocross"), d / "club_a.csv")
    save_track(tracks.generate(6, "trackdrive"), d / "club_b.yaml", "fssim")
    save_track(tracks.skidpad(), d / "club_skidpad.yaml", "fssim")
    (d / "README.md").write_text("not a track")
    return d


def test_combinations_per_category_and_names(extra):
    runs = rb.combos(rb.layout_files([extra]))
    names = [c.name for c in runs]
    assert len(set(names)) == len(names)
    by = {cat: [c for c in runs if c.category == cat] for cat in rb.CATEGORIES}
    assert len(by["rule"]) == 2 * 20 and len(by["generated"]) == 20 * 2 * 2
    # two circuits as autocross and trackdrive, the skidpad file as skidpad; 3 seeds each
    assert len(by["layout"]) == (2 * 2 + 1) * 3
    assert len(by["vision"]) == 2 * 3 and {c.perception for c in by["vision"]} == {"vision"}
    assert {c.perception for c in runs if c.category != "vision"} == {"model"}
    for name in ("rule/skidpad/skidpad/model/s0", "rule/acceleration/acceleration/model/s19",
                 "generated/autocross/generated:100/model/s0",
                 "generated/trackdrive/generated:119/model/s1",
                 "layout/autocross/club_a.csv/model/s2", "layout/trackdrive/club_b.yaml/model/s0",
                 "layout/skidpad/club_skidpad.yaml/model/s1",
                 "vision/skidpad/skidpad/vision/s2", "vision/autocross/generated:100/vision/s0"):
        assert name in names, name
    assert "layout/autocross/club_skidpad.yaml/model/s0" not in names
    csv_run = next(c for c in runs if c.label == "club_a.csv")
    assert Path(csv_run.track).is_file()  # run_mission gets the file's path


@pytest.mark.skipif(not rb.SHARED_TRACKS.is_dir(), reason="no ../shared/tracks beside the repo")
def test_development_layouts_run_as_both_circuits():
    files = sorted(p.name for p in rb.SHARED_TRACKS.iterdir() if p.suffix in rb.TRACK_SUFFIXES)
    runs = [c for c in rb.combos(rb.layout_files([rb.SHARED_TRACKS])) if c.category == "layout"]
    assert len(runs) == len(files) * 2 * 3 and {c.label for c in runs} == set(files)


def test_bad_track_folders_are_one_line(extra, tmp_path):
    (tmp_path / "club_a.csv").write_text((extra / "club_a.csv").read_text())
    with pytest.raises(rb.LayoutError, match="also in"):
        rb.layout_files([extra, tmp_path])
    bad = tmp_path / "broken"
    bad.mkdir()
    (bad / "x.yaml").write_text("something: else\n")
    with pytest.raises(rb.LayoutError, match="x.yaml"):
        rb.layout_files([bad])
    with pytest.raises(rb.LayoutError, match="not a folder"):
        rb.layout_files([tmp_path / "missing"])


def _run_one_row(laps, completed=True, cones=0, off=0, **extra):
    """What missions.run_one returns, the figures result_row reads."""
    return {"completed": completed, "final_as_state": "finished" if completed else "driving",
            "dnf_reason": "", "emergency_reason": "", "laps_s": laps, "cones_hit": cones,
            "off_course": off, "cross_track_rmse_m": 0.2, "sim_time_s": 60.0,
            "wall_time_s": 20.0, "realtime_factor": 3.0, "peak_rss_mib": 900.0, **extra}


CIRCUIT_ORACLE = {"discovery": 22.0, "discovery_runup": 20.0, "global": 19.0}


def test_totals_and_failures_on_fake_runs():
    C = rb.Combo
    rows = [
        rb.result_row(C("rule", "skidpad", "skidpad", "skidpad", 0),
                      _run_one_row([8.0, 6.2, 6.3, 6.2, 6.3, 5.0], mean_timed_lap_s=6.25,
                                   oracle_s={"timed_lap": 5.9, "timed_lap_runup": 6.0}),
                      None, 31.0),
        rb.result_row(C("rule", "acceleration", "acceleration", "acceleration", 1),
                      _run_one_row([7.5], oracle_s={"run": 6.0, "run_runup": 6.5}), None, 25.0),
        rb.result_row(C("layout", "trackdrive", "/x/f.yaml", "f.yaml", 0),
                      _run_one_row([22.0] + [19.5] * 8 + [20.9], cones=2, oracle_s=CIRCUIT_ORACLE),
                      {"cones_hit_xy": [[1.0, 2.0], [3.0, 4.0]], "penalties": []}, 70.0),
        rb.result_row(C("generated", "autocross", "generated:100", "generated:100", 1),
                      _run_one_row([], completed=False, off=1, oracle_s=CIRCUIT_ORACLE),
                      {"penalties": [{"kind": "off_course", "t": 9.0, "x": 5.0, "y": 6.0}]}, 80.0),
        rb.result_row(C("vision", "autocross", "generated:100", "generated:100", 2, "vision"),
                      {"error": "RayActorError: died"}, None, 3.0),
    ]
    td = rows[2]
    assert td["lap_ratio_discovery"] == 1.1 and td["lap_ratio_discovery_gate"] == 1.0
    assert td["lap_ratio_later_max"] == 1.1 and td["lap_ratio_later_mean"] == round(
        (19.5 * 8 + 20.9) / 9 / 19.0, 3)
    assert rows[0]["skidpad_timed_lap_s"] == 6.25 and rows[0]["lap_ratio_skidpad"] == 1.042
    assert rows[1]["lap_ratio_acceleration"] == round(7.5 / 6.5, 3)
    res = rb.summary(rows)
    t = res["totals"]
    assert t == {"runs": 5, "all_finished": False, "cones_hit_total": 2, "off_course_total": 1,
                 "lap_ratio_discovery_max": 1.1, "lap_ratio_later_max": 1.1, "failed_runs": 4}
    assert res["by_category"]["rule"]["all_finished"] is True
    assert res["by_category"]["generated"]["lap_ratio_discovery_max"] is None
    fails = {f["name"]: f["problems"] for f in res["failures"]}
    assert "rule/skidpad/skidpad/model/s0" not in fails
    assert fails["rule/acceleration/acceleration/model/s1"] == ["acceleration_s 7.5 > 7.445"]
    assert fails["layout/trackdrive/f.yaml/model/s0"] == [
        "2 cone(s) hit at [[1.0, 2.0], [3.0, 4.0]]", "lap_ratio_later_max 1.1 > 1.05"]
    assert fails["generated/autocross/generated:100/model/s1"] == [
        "not finished (AS driving)", "off course 1x at [(5.0, 6.0)]"]
    assert fails["vision/autocross/generated:100/vision/s2"] == ["error: RayActorError: died"]
    clean = rb.summary(rows[:1])["totals"]
    assert clean["all_finished"] is True and clean["failed_runs"] == 0


def test_results_are_written_each_run_and_resumed(tmp_path):
    path = tmp_path / "r.json"
    res = rb.Results(path, resume=False)
    c = rb.Combo("rule", "acceleration", "acceleration", "acceleration", 0)
    res.add(rb.result_row(c, _run_one_row([7.4], oracle_s={"run": 6.0, "run_runup": 7.0}), None, 1))
    res.add(rb.result_row(rb.Combo("rule", "skidpad", "skidpad", "skidpad", 0),
                          {"error": "boom"}, None, 1))
    doc = json.loads(path.read_text())
    assert doc["totals"]["runs"] == 2 and len(doc["runs"]) == 2
    again = rb.Results(path, resume=True)
    assert set(again.rows) == {c.name}  # the errored run is run again
    assert rb.Results(path, resume=False).rows == {}


def test_cli_lists_and_rejects_bad_folder(extra, tmp_path):
    cmd = [sys.executable, str(ROOT / "bench" / "robustness.py"), "--list"]
    out = subprocess.run(cmd + ["--tracks", str(extra), "--only", "club_"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[-1] == "15 runs: rule 0, generated 0, layout 15, vision 0"
    out = subprocess.run(cmd + ["--only", "rule/", "--limit", "3"], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.splitlines()[-1] == "3 runs: rule 3, generated 0, layout 0, vision 0"
    out = subprocess.run(cmd + ["--tracks", str(tmp_path / "nope")], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.strip().count("\n") == 0
    assert "not a folder" in out.stderr
    out = subprocess.run(cmd[:2] + ["--json", str(tmp_path / "no" / "r.json"), "--limit", "1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "r.json" in out.stderr and not out.stdout
    (tmp_path / "cut.json").write_text('{"runs": [{"name"')  # not JSON
    out = subprocess.run(cmd[:2] + ["--json", str(tmp_path / "cut.json"), "--resume"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "cannot read" in out.stderr and not out.stdout


def test_quick_subset(extra):
    runs = rb.quick(rb.combos(rb.layout_files([extra])))
    by = {cat: [c.name for c in runs if c.category == cat] for cat in rb.CATEGORIES}
    assert len(by["rule"]) == 2 * 5 and "rule/acceleration/acceleration/model/s4" in by["rule"]
    assert by["generated"] == [f"generated/autocross/generated:{g}/model/s0"
                               for g in range(100, 105)]
    # circuits as autocross, seed 0 (the skidpad file: a layout of another mission)
    assert by["layout"] == ["layout/autocross/club_a.csv/model/s0",
                            "layout/autocross/club_b.yaml/model/s0"]
    assert by["vision"] == []


def _report(laps, completed=True, **extra):
    """The report.json keys bench_row reads."""
    return {"completed": completed, "final_as_state": "finished", "dnf_reason": "",
            "emergency_reason": "", "laps": [{"time_s": t, "timed": k} for t, k in laps],
            "cones_hit": 1, "off_course": 0, "cross_track_rmse_m": 0.3, "sim_time_s": 40.0,
            "wall_time_s": 12.0, "realtime_factor": 3.3, **extra}


def test_campaign_rows_become_bench_rows(monkeypatch):
    """A run on the campaign runner: its report and the oracle give result_row's figures; a
    run that failed (crash, timeout, lost worker) is the benchmark's error row."""
    monkeypatch.setattr(rb, "oracle_times", lambda run: {"timed_lap": 6.0, "timed_lap_runup": 6.1})
    c = rb.Combo("rule", "skidpad", "skidpad", "skidpad", 3)
    run = c.run()
    assert run.runtime == "inprocess" and run.id == "skidpad/skidpad/model/s3"
    ok = {"status": "ok", "reason": ""}
    bench = rb.bench_row(run, _report([(8.0, False), (6.2, True), (6.4, True), (5.0, False)]), ok)
    assert bench["laps_s"] == [8.0, 6.2, 6.4, 5.0]
    assert bench["mean_timed_lap_s"] == pytest.approx(6.3)
    row = rb.result_row(c, bench, {"cones_hit_xy": [[1.0, 2.0]], "penalties": []}, 30.0)
    assert row["skidpad_timed_lap_s"] == 6.3 and row["lap_ratio_skidpad"] == round(6.3 / 6.1, 3)
    assert rb.problems(row) == ["1 cone(s) hit at [[1.0, 2.0]]"]
    failed = rb.bench_row(run, {}, {"status": "failed", "reason": "timeout: still running"})
    assert rb.result_row(c, failed, None, 1800.0)["error"] == "timeout: still running"
