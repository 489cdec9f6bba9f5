"""The command line: errors are one clear line and exit status 2."""

from __future__ import annotations

import os
import subprocess
import sys


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fsactors.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_missions_lists_all_six():
    r = cli("missions")
    assert r.returncode == 0
    names = [line.split()[0] for line in r.stdout.splitlines()]
    assert names == sorted(["acceleration", "autocross", "ebs_test", "inspection", "skidpad",
                            "trackdrive"])


def test_errors_are_one_line_and_exit_2(tmp_path):
    cases = [
        (["start", "--mission", "nosuch"], "--mission: 'nosuch' is not one of"),
        (["start", "--track", str(tmp_path / "none.csv")], "track file not found"),
        (["start", "--fault", "ekf"], "NODE:KIND@SECONDS"),
        (["start", "--address", "127.0.0.1:1"], "cannot reach the Ray cluster"),
        (["dashboard", "--address", "127.0.0.1:1"], "cannot reach the Ray cluster"),
        (["health", "--address", "127.0.0.1:1"], "no fsactors dashboard"),
    ]
    for args, text in cases:
        r = cli(*args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2, (args, r.stderr)
        assert len(lines) == 1 and text in lines[0], (args, r.stderr)


def test_a_run_removes_the_ray_temp_dir_it_made(tmp_path):
    """Without RAY_TMPDIR, the CLI makes its own (token, Ray's session) and removes it at exit."""
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_TMPDIR", "RAY_AUTH_TOKEN_PATH")}
    env["TMPDIR"] = str(tmp_path)
    r = subprocess.run([sys.executable, "-m", "fsactors.cli", "start", "--address",
                        "127.0.0.1:1"], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2 and "cannot reach the Ray cluster" in r.stderr
    assert not list(tmp_path.glob("fsa-ray-*"))
