"""Bad input stops before anything starts: every option of ``fsactors start`` (and ``validate``,
``health``, ``dashboard``) checked in the CLI's process, one line ``error: <option or file and
field>: <what is wrong>``, exit 2, within seconds, Ray never imported.

Most cases run through the CLI in ONE fresh interpreter (this file run as a script: typer's
CliRunner over the real app, the step that would start the run replaced by an exit 99, and a
final look at whether anything imported Ray); a few run the real entry points in their own
process."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "fsactors" / "configs" / "missions"
OVAL = ROOT / "tests" / "data" / "tracks" / "oval_pacsim.yaml"
PASSED = 99  # exit status of a run that got past the pre-flight (the runner stops it there)
HEADER = "tag,x,y,direction,x_variance,y_variance,xy_covariance\n"
CASE_S = 10.0  # the most one case may take in-process (a loaded 2-core VM; typical < 1 s)
PROCESS_S = 15.0  # the most one CLI process may take, interpreter start included


def _lane_csv(rows: list[tuple[str, float, float]]) -> str:
    return HEADER + "car_start,0,0,0,0,0,0\n" + "".join(f"{t},{x},{y},0,0,0,0\n" for t, x, y in rows)


def _figure8_pacsim() -> str:
    """A figure-8 (lemniscate, 60 m by 30 m) declared a closed circuit: it crosses itself."""
    n = 60
    left, right = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        x, y = 30 * math.sin(a), 15 * math.sin(2 * a)
        dx, dy = 30 * math.cos(a), 30 * math.cos(2 * a)
        nx, ny = -dy / math.hypot(dx, dy), dx / math.hypot(dx, dy)
        left.append(f"  - {{position: [{x + 1.5 * nx:.3f}, {y + 1.5 * ny:.3f}, 0], class: blue}}")
        right.append(f"  - {{position: [{x - 1.5 * nx:.3f}, {y - 1.5 * ny:.3f}, 0], class: yellow}}")
    return ("track:\n  lanesFirstWithLastConnected: true\n"
            "  start: {position: [0, 0, 0], orientation: [0, 0, 0.7854]}\n"
            "  left:\n" + "\n".join(left) + "\n  right:\n" + "\n".join(right) + "\n")


def make_inputs(d: Path) -> dict[str, str]:
    """The bad (and a few good) input files of the cases, written to ``d``."""
    lane = [(c, x, y) for x in range(0, 80, 5) for c, y in (("blue", 1.5), ("yellow", -1.5))]
    files = {
        "nonnum.csv": HEADER + "blue,abc,1,0,0,0,0\n",
        "empty.csv": "",
        "header.csv": "a,b,c\n1,2,3\n",
        "pacsim_no_left.yaml": "track:\n  right:\n  - {position: [0, -1.5, 0], class: yellow}\n"
                               "  - {position: [5, -1.5, 0], class: yellow}\n",
        "fssim_empty_left.yaml": "cones_left: []\ncones_right: [[0, -1.5], [5, -1.5]]\n",
        "one_point.csv": _lane_csv([(c, 1.0, 1.0) for c in ("blue", "yellow") for _ in range(10)]),
        "tiny.csv": _lane_csv([(c, 0.1 * i, 0.2 * s) for i in range(10)
                               for c, s in (("blue", 1), ("yellow", -1))]),
        "duplicated.csv": _lane_csv(lane + lane),
        "figure8.yaml": _figure8_pacsim(),
        "out_file": "",
        "extends42.yaml": "extends: 42\nnodes: {}\n",
        "unknown_mission.yaml": f"extends: {MISSIONS / 'acceleration.yaml'}\nmission: nosuch\n",
        "missing_sim_track.yaml": f"extends: {MISSIONS / 'acceleration.yaml'}\n"
                                  f"nodes: {{sim: {{params: {{track: {d / 'gone.csv'}}}}}}}\n",
        "missing_layout.yaml": f"extends: {MISSIONS / 'skidpad.yaml'}\n"
                               f"nodes: {{mapper: {{params: {{layout_path: {d / 'gone.csv'}}}}}}}\n",
    }
    paths = {}
    for name, text in files.items():
        (d / name).write_text(text)
        paths[name] = str(d / name)
    for name in ("binary.csv", "binary.yaml"):
        (d / name).write_bytes(bytes(range(256)) * 4)
        paths[name] = str(d / name)
    paths["dir"] = str(d)
    return paths


def cases(f: dict[str, str]) -> list[tuple[str, list[str], int, list[str]]]:
    """(id, CLI arguments, expected exit status, fragments the one stderr line must hold)."""
    out = ["--out", f["dir"] + "/run"]
    acc = ["start", "--mission", "acceleration", *out]
    td = ["start", "--mission", "trackdrive", *out]
    bad = [
        ("mission_as_path", ["start", "--mission", "../../fsactors/configs/missions/skidpad"], ["--mission"]),
        ("mission_unknown", ["start", "--mission", "nosuch"], ["--mission", "nosuch"]),
        ("track_missing", [*acc, "--track", f["dir"] + "/none.csv"], ["--track", "track file not found"]),
        ("track_not_a_file", [*acc, "--track", f["dir"]], ["--track", "not a file"]),
        ("track_non_numeric", [*acc, "--track", f["nonnum.csv"]], ["--track", "nonnum.csv", "line 2", "x"]),
        ("track_empty", [*acc, "--track", f["empty.csv"]], ["--track", "empty.csv", "header"]),
        ("track_binary", [*acc, "--track", f["binary.csv"]], ["--track", "binary.csv"]),
        ("track_wrong_header", [*acc, "--track", f["header.csv"]], ["--track", "header.csv", "header"]),
        ("track_pacsim_no_left", [*td, "--track", f["pacsim_no_left.yaml"]],
         ["--track", "pacsim_no_left.yaml", "left"]),
        ("track_fssim_empty_left", [*td, "--track", f["fssim_empty_left.yaml"]],
         ["--track", "fssim_empty_left.yaml", "left"]),
        ("track_generated_abc", [*td, "--track", "generated:abc"], ["--track", "generated:SEED", "abc"]),
        ("track_generated_negative", [*td, "--track", "generated:-3"], ["--track", "-3"]),
        ("track_one_point", [*acc, "--track", f["one_point.csv"]], ["--track", "one_point.csv"]),
        ("track_degenerate", [*acc, "--track", f["tiny.csv"]], ["--track", "tiny.csv", "degenerate"]),
        ("track_all_duplicated", [*acc, "--track", f["duplicated.csv"]],
         ["--track", "duplicated.csv", "twice"]),
        ("track_figure8_closed", [*td, "--track", f["figure8.yaml"]],
         ["--track", "figure8.yaml", "crosses itself"]),
        ("track_open_for_trackdrive", [*td, "--track", "skidpad"], ["--track", "needs a closed circuit"]),
        ("track_closed_for_acceleration", [*acc, "--track", str(OVAL)],
         ["--track", "oval_pacsim.yaml", "needs an open layout"]),
        ("seed_negative", ["start", "--seed", "-1"], ["--seed"]),
        ("seed_not_a_number", ["start", "--seed", "x"], ["--seed"]),
        ("out_is_a_file", ["start", "--out", f["out_file"]], ["--out", "is a file"]),
        ("out_under_a_file", ["start", "--out", f["out_file"] + "/run"], ["--out", "under"]),
        ("out_in_sys", ["start", "--out", "/sys/fsactors-run"], ["--out", "cannot write"]),
        ("port_too_high", ["start", "--dashboard-port", "70000"], ["--dashboard-port", "65535"]),
        ("port_negative", ["start", "--dashboard-port", "-1"], ["--dashboard-port"]),
        ("port_zero", ["start", "--dashboard-port", "0"], ["--dashboard-port"]),
        ("max_time_nan", ["start", "--max-time", "nan"], ["--max-time", "finite"]),
        ("max_time_negative", ["start", "--max-time", "-5"], ["--max-time", "> 0"]),
        ("max_time_zero", ["start", "--max-time", "0"], ["--max-time", "> 0"]),
        ("max_time_inf", ["start", "--max-time", "inf"], ["--max-time", "finite"]),
        ("linger_negative", ["start", "--linger", "-1"], ["--linger", ">= 0"]),
        ("linger_nan", ["start", "--linger", "nan"], ["--linger", "finite"]),
        ("best_time_zero", ["start", "--best-time", "0"], ["--best-time", "> 0"]),
        ("best_time_inf", ["start", "--best-time", "inf"], ["--best-time", "finite"]),
        ("hardware_choice", ["start", "--hardware", "kart"], ["--hardware", "kart"]),
        ("perception_choice", ["start", "--perception", "lidar"], ["--perception", "lidar"]),
        ("clock_choice", ["start", "--clock", "sundial"], ["--clock", "sundial"]),
        ("fault_syntax", ["start", "--fault", "ekf"], ["--fault", "NODE:KIND@SECONDS"]),
        ("fault_time", ["start", "--fault", "ekf:crash@nan"], ["--fault", ">= 0"]),
        ("fault_no_such_node", ["start", "--fault", "nosuch:crash@1"], ["--fault", "nosuch"]),
        ("fault_unsupported", ["start", "--fault", "ekf:gnss_dropout@1+2"], ["--fault", "does not support"]),
        ("graph_missing", ["start", "--graph", f["dir"] + "/none.yaml"], ["--graph", "none.yaml"]),
        ("graph_extends_42", ["start", "--graph", f["extends42.yaml"]], ["extends42.yaml", "'extends'"]),
        ("graph_binary", ["start", "--graph", f["binary.yaml"]], ["binary.yaml"]),
        ("start_address", ["start", "--address", "not a host"], ["--address", "HOST:PORT"]),
        ("unknown_option", ["start", "--nosuch"], ["--nosuch"]),
        ("health_address", ["health", "--address", "not a host"], ["--address", "HOST:PORT"]),
        ("health_port", ["health", "--address", "127.0.0.1:99999"], ["--address", "65535"]),
        ("dashboard_address", ["dashboard", "--address", "not a host"], ["--address", "HOST:PORT"]),
        ("dashboard_port", ["dashboard", "--address", "127.0.0.1:1", "--port", "0"], ["--port"]),
        ("validate_extends_42", ["validate", f["extends42.yaml"]], ["extends42.yaml", "'extends'"]),
        ("validate_binary", ["validate", f["binary.yaml"]], ["binary.yaml", "unreadable"]),
        ("validate_unknown_mission", ["validate", f["unknown_mission.yaml"]],
         ["unknown_mission.yaml", "'mission'", "nosuch"]),
        ("validate_missing_sim_track", ["validate", f["missing_sim_track.yaml"]],
         ["missing_sim_track.yaml", "node 'sim'", "'params.track'", "gone.csv"]),
        ("validate_missing_layout", ["validate", f["missing_layout.yaml"]],
         ["missing_layout.yaml", "node 'mapper'", "'params.layout_path'", "gone.csv"]),
        ("validate_missing_file", ["validate", f["dir"] + "/none.yaml"], ["none.yaml"]),
    ]
    good = [(f"good_{m}", ["start", "--mission", m, "--out", f"{f['dir']}/good_{m}"], [])
            for m in ("acceleration", "skidpad", "autocross", "trackdrive", "ebs_test", "inspection")]
    good += [
        ("good_vision", ["start", "--perception", "vision", "--out", f["dir"] + "/g1"], []),
        ("good_wall", ["start", "--clock", "wall", "--out", f["dir"] + "/g2"], []),
        ("good_generated", ["start", "--mission", "autocross", "--track", "generated:7",
                            "--seed", "3", "--out", f["dir"] + "/g3"], []),
        ("good_file", ["start", "--mission", "trackdrive", "--track", str(OVAL), "--out", f["dir"] + "/g4"], []),
        ("good_options", ["start", "--fault", "ekf:crash@5", "--fault", "sim:gnss_dropout@3+2",
                          "--dashboard", "--dashboard-port", "8601", "--linger", "0.5",
                          "--max-time", "10", "--best-time", "5.2", "--out", f["dir"] + "/g5"], []),
    ]
    validate_ok = [(f"validate_{p.stem}", ["validate", str(p)], [])
                   for p in sorted(MISSIONS.glob("*.yaml")) if not p.stem.startswith("_")]
    return ([(i, a, 2, frag) for i, a, frag in bad] + [(i, a, PASSED, frag) for i, a, frag in good]
            + [(i, a, 0, frag) for i, a, frag in validate_ok])


def _run_cases(d: Path) -> dict:
    """In this (fresh) interpreter: every case through the CLI, the run itself replaced."""
    from typer.testing import CliRunner

    import fsactors.cli as cli

    def passed(opts, quiet, as_json):  # what would start Ray: not reached by a bad input
        raise SystemExit(PASSED)

    cli._run = passed
    runner = CliRunner()
    results = {}
    for cid, args, _, _ in cases(make_inputs(d)):
        t0 = time.perf_counter()
        r = runner.invoke(cli.app, args)
        exc = None if r.exception is None or isinstance(r.exception, SystemExit) else repr(r.exception)
        results[cid] = {"code": r.exit_code, "stderr": r.stderr, "exception": exc,
                        "s": time.perf_counter() - t0}
    return {"cases": results, "ray_imported": "ray" in sys.modules}


def _clean_env(tmp: Path) -> dict[str, str]:
    """No Ray temp folder from the test session: a run that started Ray would make its own
    under ``tmp`` (TMPDIR)."""
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_TMPDIR", "RAY_AUTH_TOKEN_PATH")}
    env["TMPDIR"] = str(tmp)
    return env


@pytest.fixture(scope="module")
def outcome(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("preflight")
    r = subprocess.run([sys.executable, __file__, str(d)], capture_output=True, text=True,
                       timeout=600, cwd=ROOT, env=_clean_env(tmp_path_factory.mktemp("tmp")))
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.splitlines()[-1])


CASES = cases(defaultdict(str))  # ids, statuses and fragments; the paths come in the runner


def test_no_case_imported_ray(outcome):
    assert outcome["ray_imported"] is False
    assert set(outcome["cases"]) == {c[0] for c in CASES}


@pytest.mark.parametrize("cid,code,fragments", [(c[0], c[2], c[3]) for c in CASES if c[2] == 2],
                         ids=[c[0] for c in CASES if c[2] == 2])
def test_bad_input_is_one_line_and_exit_2(outcome, cid, code, fragments):
    r = outcome["cases"][cid]
    lines = [ln for ln in r["stderr"].splitlines() if ln.strip()]
    assert r["exception"] is None, r
    assert r["code"] == 2, r
    assert len(lines) == 1 and lines[0].startswith("error: "), r["stderr"]
    assert "Traceback" not in r["stderr"]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert r["s"] < CASE_S, r


@pytest.mark.parametrize("cid,code", [(c[0], c[2]) for c in CASES if c[2] != 2],
                         ids=[c[0] for c in CASES if c[2] != 2])
def test_good_input_passes_the_preflight(outcome, cid, code):
    r = outcome["cases"][cid]
    assert (r["code"], r["exception"]) == (code, None), r
    assert not r["stderr"].strip(), r["stderr"]


@pytest.mark.parametrize("entry,args,fragment", [
    ("script", ["start", "--dashboard-port", "70000"], "--dashboard-port"),
    ("module", ["start", "--seed", "-1"], "--seed"),
    ("module", ["start", "--mission", "acceleration", "--track", "{d}/nonnum.csv"], "nonnum.csv: line 2"),
    ("module", ["health", "--address", "not a host"], "--address"),
    ("script", ["validate", "{d}/binary.yaml"], "binary.yaml"),
], ids=["port", "seed", "track_file", "health", "validate"])
def test_the_entry_points_in_their_own_process(tmp_path, entry, args, fragment):
    """The installed ``fsactors`` script or ``python -m fsactors.cli``: one line, exit 2, no
    traceback, fast, and no Ray started (no temp folder of its own under TMPDIR)."""
    make_inputs(tmp_path)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    cmd = ([str(Path(sys.executable).parent / "fsactors")] if entry == "script"
           else [sys.executable, "-m", "fsactors.cli"])
    t0 = time.perf_counter()
    r = subprocess.run([*cmd, *(a.format(d=tmp_path) for a in args)], capture_output=True,
                       text=True, timeout=120, cwd=tmp_path, env=_clean_env(tmp))
    took = time.perf_counter() - t0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], r.stderr
    assert "Traceback" not in r.stderr and took < PROCESS_S, (took, r.stderr)
    assert not list(tmp.iterdir()), list(tmp.iterdir())


def test_the_project_layouts_pass_the_track_checks():
    """No false alarm on the layouts the project runs: the rule layouts, generated circuits and
    the track files of the test data, each for the missions it serves."""
    from fsactors.sim import tracks
    from fsactors.sim.track_checks import track_problems
    from fsactors.sim.track_formats import load_track

    runs = [(tracks.acceleration(), m) for m in ("acceleration", "ebs_test", "inspection")]
    runs += [(tracks.skidpad(), "skidpad")]
    runs += [(tracks.generate(seed, m), m) for seed in range(2) for m in ("autocross", "trackdrive")]
    for p in sorted((ROOT / "tests" / "data" / "tracks").glob("*.*")):
        if p.suffix in (".csv", ".yaml"):
            t = load_track(p)
            runs += [(t, m) for m in (("autocross", "trackdrive") if t.closed else (t.kind,))]
    assert len(runs) > 15
    for track, mission in runs:
        assert track_problems(track, mission) == [], (track.name, mission)


if __name__ == "__main__":
    print(json.dumps(_run_cases(Path(sys.argv[1]))))
