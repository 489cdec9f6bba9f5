"""bench/abtree.py, bench/simspeed.py and bench/sim.py's A/B without running a mission: the
temporary base worktree, a script run against a given tree, the headline RTF, bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import abtree  # noqa: E402
import simspeed  # noqa: E402


def test_base_tree_checks_a_commit_out_and_removes_it():
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    with abtree.base_tree("HEAD") as (tree, commit):
        assert commit == head
        assert (tree / "fsactors" / "messages.py").is_file()
        listed = subprocess.run(["git", "-C", str(ROOT), "worktree", "list"],
                                capture_output=True, text=True, check=True).stdout
        assert str(tree) in listed
    assert not tree.exists()
    listed = subprocess.run(["git", "-C", str(ROOT), "worktree", "list"], capture_output=True,
                            text=True, check=True).stdout
    assert str(tree) not in listed
    with pytest.raises(abtree.BaseTreeError, match="'no-such-rev' is not a commit"):
        with abtree.base_tree("no-such-rev"):
            pass


def test_run_in_imports_fsactors_from_the_given_tree(tmp_path):
    script = tmp_path / "probe.py"
    script.write_text("import json, os, sys, fsactors\n"
                      "json.dump({'file': fsactors.__file__, 'args': sys.argv[1:-2],"
                      " 'env': os.environ['FSACTORS_PROBE']}, open(sys.argv[-1], 'w'))\n")
    out = abtree.run_in(ROOT, script, ["a", "b"], env={"FSACTORS_PROBE": "yes"})
    assert out == {"file": str(ROOT / "fsactors" / "__init__.py"), "args": ["a", "b"],
                   "env": "yes"}
    script.write_text("raise SystemExit('broken on purpose')\n")
    with pytest.raises(RuntimeError, match="broken on purpose"):
        abtree.run_in(ROOT, script, [])


def test_headline_is_the_median_over_pairs_of_the_pairs_overall_rate():
    runs = [{"pair": 0, "sim_s": 40.0, "rtf": 4.0}, {"pair": 0, "sim_s": 20.0, "rtf": 1.0},
            {"pair": 1, "sim_s": 30.0, "rtf": 3.0}, {"pair": 1, "sim_s": 30.0, "rtf": 3.0},
            {"pair": 2, "sim_s": 10.0, "rtf": 10.0}]
    # pair 0: 60 s in 10 + 20 s of wall = 2.0; pair 1: 3.0; pair 2: 10.0
    assert simspeed.headline(runs) == 3.0


@pytest.mark.parametrize("args, why", [
    (["bench/simspeed.py", "--missions", "skidpad,nosuch"], "--missions takes some of"),
    (["bench/simspeed.py", "--pairs", "0"], "--pairs >= 1"),
    (["bench/simspeed.py", "--base", "no-such-rev", "--pairs", "1"], "is not a commit"),
    (["bench/sim.py", "--base", "no-such-rev"], "is not a commit"),
    (["bench/sim.py", "--repeats", "0"], "--repeats >= 1"),
])
def test_bad_input_is_one_line_and_exit_2(args, why):
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and why in lines[0] and "Traceback" not in proc.stderr
    assert proc.stdout == ""
