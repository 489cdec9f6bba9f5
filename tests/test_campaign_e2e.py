"""fsactors campaign end to end, short missions: the in-process runtime gives the actor
runtime's message trace (skidpad, autocross, a fault run), a campaign of 2 missions x 2 tracks
x 2 seeds with an injected failing run, killed and resumed, and the baseline comparison."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fsactors.cli import app

pytestmark = [pytest.mark.usefixtures("ray_cluster"), pytest.mark.slow]
ROOT = Path(__file__).resolve().parent.parent


def _campaign(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(app, ["campaign", *map(str, args), "--quiet"])
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    return res.exit_code, res.output


def _rows(out: Path) -> dict[str, dict]:
    return {r["run_id"]: r for r in json.loads((out / "results.json").read_text())["runs"]}


def test_in_process_runs_give_the_actor_runtimes_trace(tmp_path):
    """The same runs on both runtimes: every message of every step (topic, stamp, digest, the
    group that published it) is the same, and the second campaign, with the first as its
    baseline, finds no regression. Ten seconds reach AS Driving and the start; the fault run's
    NaN command at 9.5 s ends in the EBS."""
    spec = tmp_path / "spec.yaml"
    spec.write_text("""
name: digests
missions: [skidpad]
seeds: [1]
include:
  - {mission: autocross, track: "generated:7", seed: 2}
  - {mission: skidpad, seed: 1, faults: ["controller:nan@9.5"]}
max_time_s: 10.0
record: none
""")
    code, text = _campaign(spec, "--out", tmp_path / "actors", "--runtime", "actors", "--trace")
    assert code == 0, text
    code, text = _campaign(spec, "--out", tmp_path / "inproc", "--runtime", "inprocess", "--trace",
                           "--baseline", tmp_path / "actors" / "results.csv")
    assert code == 0 and "0 regressions" in text, text
    actors, inproc = _rows(tmp_path / "actors"), _rows(tmp_path / "inproc")
    assert set(actors) == set(inproc) and len(actors) == 3
    for run_id, a in actors.items():
        b = inproc[run_id]
        assert (a["runtime"], b["runtime"]) == ("actors", "inprocess")
        ta = json.loads((tmp_path / "actors" / "runs" / a["folder"] / "trace.json").read_text())
        tb = json.loads((tmp_path / "inproc" / "runs" / b["folder"] / "trace.json").read_text())
        assert len(ta) > 10_000 and ta == tb, run_id
        topics = {e[2] for e in ta}
        assert {"controller/command", "planner/path", "can_gateway/can_tx", "sim/truth"} <= topics
        for key in ("final_as_state", "ebs_triggered", "ebs_reaction_ms", "sim_time_s"):
            assert a[key] == b[key], (run_id, key)
    fault = actors["skidpad/default/model/s1/controller:nan@9.5"]
    assert fault["ebs_triggered"] and fault["passed"] and fault["ebs_reaction_ms"] <= 50


SPEC = """
name: test
missions: [autocross, trackdrive]
tracks: ["generated:1-2"]
seeds: [0, 1]
max_time_s: 2.0
timeout_s: 300
include:  # an injected failure: a crash in process takes the run's worker with it
  - {mission: acceleration, seed: 0, faults: ["ekf:crash@0.5"], runtime: inprocess}
"""


def test_a_campaign_with_a_failing_run_killed_and_resumed_runs_only_what_was_left(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    journal = out / "results.jsonl"
    ray_tmp = tempfile.mkdtemp(prefix="fsa-ck-")  # short: Ray's socket paths must fit
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_TMPDIR": ray_tmp}
    env.pop("RAY_AUTH_TOKEN_PATH", None)  # the campaign's own Ray, its own token
    proc = subprocess.Popen([sys.executable, "-m", "fsactors.cli", "campaign", str(spec), "--out",
                             str(out), "--quiet"], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=(tmp_path / "stderr").open("w"))
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.is_file() and len(journal.read_text().splitlines()) >= 2:
                break
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)  # no chance to tidy up: what the journal holds counts
        proc.wait(30)
        time.sleep(1.0)  # its Ray's processes, which die with it, close their logs
        shutil.rmtree(ray_tmp, ignore_errors=True)
    before = journal.read_text().splitlines() if journal.is_file() else []
    kept = [json.loads(line)["run_id"] for line in before]
    assert 2 <= len(kept) < 9, (tmp_path / "stderr").read_text()

    code, text = _campaign(spec, "--out", out, "--resume")
    assert f"9 runs, {9 - len(kept)} to run ({len(kept)} kept" in text, text
    after = journal.read_text().splitlines()
    assert after[:len(before)] == before and len(after) == 9  # nothing kept ran again
    rows = _rows(out)
    assert len(rows) == 9 and set(kept) <= set(rows)
    assert {(r["mission"], r["track"], r["seed"]) for r in rows.values() if r["mission"] != "acceleration"} \
        == {(m, f"generated:{t}", s) for m in ("autocross", "trackdrive") for t in (1, 2) for s in (0, 1)}
    failed = rows["acceleration/default/model/s0/ekf:crash@0.5"]
    assert failed["status"] == "failed" and failed["reason"] == "lost worker: the run's process died"
    assert code == 1 and f"FAILED {failed['run_id']}: lost worker" in text
    for r in rows.values():
        if r is not failed:
            assert r["status"] == "ok" and r["sim_time_s"] == pytest.approx(2.0, abs=0.02)
            assert r["wall_s"] > 0 and r["disk_bytes"] > 0 and r["node"]
            assert (out / "runs" / r["folder"] / "report.json").is_file()
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 10 and csv_lines[0].startswith("run_id,mission,track,seed")
    page = (out / "summary.html").read_text()
    assert "lost worker" in page and page.count("<h2>") == 4  # three missions, the failures


def test_the_baseline_flags_a_slower_setup_and_exits_1(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text("name: acc\nmissions: [acceleration]\nmax_time_s: 18.5\nrecord: none\n")
    code, text = _campaign(spec, "--out", tmp_path / "before")
    assert code == 0, text
    old = _rows(tmp_path / "before")["acceleration/default/model/s0"]
    assert len(old["laps"]) == 1
    code, text = _campaign(spec, "--out", tmp_path / "after", "--set", "planner.v_max=13",
                           "--baseline", tmp_path / "before" / "results.csv")
    new = _rows(tmp_path / "after")["acceleration/default/model/s0"]
    assert new["sets"] == ["planner.v_max=13"] and new["laps"][0]["time_s"] > old["laps"][0]["time_s"]
    assert code == 1 and "1 regressions" in text, text
    assert "REGRESSION acceleration/default/model/s0: lap 1 slower: " in text
