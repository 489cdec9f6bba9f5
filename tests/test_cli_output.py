"""What the command prints: help readable at 80 columns, shell completion, and the end-of-run
summary (a table, or JSON with --json). In-process: typer's CliRunner, no run started."""

from __future__ import annotations

import json

import pytest
from rich.console import Console
from typer.testing import CliRunner

import fsactors.cli as cli
from fsactors.app.run_summary import file_lines, run_files, summary, summary_json
from fsactors.graph.loader import list_missions
from fsactors.sim.scoring import score_run

COMMANDS = ["", "start", "missions", "validate", "explain", "nodes", "health", "replay",
            "dashboard", "track", "track convert", "track generate", "cluster", "cluster head",
            "cluster join", "cluster status", "cluster stop"]


def invoke(args: list[str], **env: str):
    return CliRunner().invoke(cli.app, args, prog_name="fsactors", env=env)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_fits_80_columns_without_type_labels(command):
    r = invoke([*command.split(), "--help"], COLUMNS="80")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].startswith("Usage: fsactors")
    for line in lines:
        assert len(line) <= 80, line
        assert "…" not in line and "<str>" not in line and "<bool>" not in line, line
    for line in lines[1:]:
        assert not line.rstrip().endswith("..."), line  # a cut command summary


def test_start_help_names_every_mission_and_has_examples():
    text = invoke(["start", "--help"], COLUMNS="80").output
    assert all(m in " ".join(text.split()) for m in list_missions())
    assert "Examples:" in text and "fsactors start --mission" in text
    assert "Examples:" in invoke(["--help"]).output


def test_shell_completion_is_installed_and_completes():
    script = invoke(["--show-completion", "bash"]).output
    assert "_FSACTORS_COMPLETE=complete_bash" in script and "complete " in script

    def complete(words: str) -> list[str]:
        r = invoke([], _FSACTORS_COMPLETE="complete_bash", COMP_WORDS=words,
                   COMP_CWORD=str(len(words.split()) - 1))
        return r.output.split()

    assert complete("fsactors sta") == ["start"]
    assert "--mission" in complete("fsactors start --mis")
    assert complete("fsactors start --mission a") == ["acceleration", "autocross"]


def _report(score: dict | None) -> dict:
    laps = score["laps"] if score else []
    return {"mission": "autocross", "completed": True, "final_as_state": "finished",
            "expected_final_as_state": "finished", "laps": laps, "cones_hit": 1,
            "off_course": 0, "ebs_triggered": False, "ebs_reaction_ms": None,
            "emergency_reason": "", "dnf": False, "dnf_reason": "", "sim_time_s": 40.25,
            "wall_time_s": 61.5, "realtime_factor": 0.65, "interrupted": None, "score": score}


def test_end_of_run_table_shows_laps_penalties_score_and_files(tmp_path):
    score = score_run("autocross", [(31.5, True)], [40.0], [("cone", 20.0, 1.0, 2.0)],
                      laps_required=1, lap_length_m=300.0)
    for name in ("report.json", "score.md", "report.png"):
        (tmp_path / name).write_text("x")
    files = run_files(tmp_path)
    assert list(files) == ["folder", "report.json", "score.md", "report.png"]  # no run.mcap
    console = Console(width=80, record=True, color_system=None)
    for part in summary(_report(score), files):
        console.print(part)
    text = console.export_text()
    assert "autocross: completed (AS finished)" in text and "real-time factor 0.65" in text
    lap_row = next(line for line in text.splitlines() if line.split()[:1] == ["1"])
    assert lap_row.split() == ["1", "31.500", "yes", "1", "0", "2.0"]
    assert "cones hit 1, off course 0, E-stop no" in text
    assert "corrected time 33.500 s" in text and "100.00 of 100 points" in text
    assert max(len(line) for line in text.splitlines()) <= 80
    assert f"report.png   {tmp_path / 'report.png'}" in file_lines(files)
    # --json: the headline keys, the score and the files, as before plus those two
    js = json.loads(json.dumps(summary_json(_report(score), files)))
    assert js["laps"][0]["penalty_s"] == 2.0 and js["score"]["points"] == 100.0
    assert js["files"]["folder"] == str(tmp_path) and set(js) >= {"completed", "interrupted"}


def test_end_of_run_without_a_referee_prints_no_lap_table(tmp_path):
    rep = {**_report(None), "mission": "ebs_test", "final_as_state": "emergency",
           "expected_final_as_state": "emergency", "ebs_triggered": True,
           "ebs_reaction_ms": 118.0, "emergency_reason": "res: E-stop"}
    console = Console(width=80, record=True, color_system=None)
    for part in summary(rep, run_files(tmp_path)):
        console.print(part)
    text = console.export_text()
    assert "time (s)" not in text and "score:" not in text
    assert "E-stop yes, 118 ms after the fault (res: E-stop)" in text


@pytest.mark.parametrize("as_json", [False, True])
def test_start_prints_the_summary_or_json_and_exits_by_the_outcome(tmp_path, monkeypatch,
                                                                   as_json):
    """``fsactors start`` through to its end (the run itself stood in for by a report)."""
    import fsactors.app.mission_run as mission_run

    score = score_run("autocross", [(31.5, True)], [40.0], [("cone", 20.0, 1.0, 2.0)],
                      laps_required=1, lap_length_m=300.0)
    report = _report(score)

    def fake_run(opts, progress):
        (opts.out / "report.json").parent.mkdir(parents=True, exist_ok=True)
        (opts.out / "report.json").write_text(json.dumps(report))
        return report

    monkeypatch.setattr(mission_run, "run_mission", fake_run)
    out = tmp_path / "run"
    args = ["start", "--mission", "autocross", "--out", str(out), "--quiet"]
    r = invoke([*args, "--json"] if as_json else args, COLUMNS="80")
    assert r.exit_code == 0, r.output
    if as_json:
        js = json.loads(r.stdout)
        assert js["score"]["corrected_time_s"] == 33.5 and js["completed"] is True
        assert js["files"] == {"folder": str(out.resolve()),
                               "report.json": str(out.resolve() / "report.json")}
    else:
        assert "corrected time 33.500 s" in r.stdout
        assert f"report.json  {out.resolve() / 'report.json'}" in r.stdout
        report["completed"] = False
        assert invoke(args).exit_code == 1
