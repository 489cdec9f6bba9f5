"""The base of an A/B benchmark: another commit of this repository checked out in a temporary git
worktree, and this tree's benchmark code run against either tree in a child process.

The child imports ``fsactors`` from the tree it is given (``PYTHONPATH``) and runs the benchmark
script of *this* tree, so both sides are measured by the same code.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]
#: the commit before issue 27's work (simulation speed): what its benchmarks compare with
SESSION_BASE = "1f0220d"


class BaseTreeError(RuntimeError):
    """The base commit cannot be checked out (not a commit, not a git repository)."""


def _git(*args: str) -> str:
    out = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise BaseTreeError(f"git {' '.join(args)}: {out.stderr.strip() or out.stdout.strip()}")
    return out.stdout.strip()


@contextlib.contextmanager
def base_tree(rev: str) -> Iterator[tuple[Path, str]]:
    """A detached worktree of ``rev`` in a temporary folder, and its full commit hash; removed
    (worktree and folder) on exit."""
    try:
        commit = _git("rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}")
    except BaseTreeError:
        raise BaseTreeError(f"{rev!r} is not a commit of {ROOT}") from None
    tmp = Path(tempfile.mkdtemp(prefix="fsactors-base-"))
    path = tmp / "tree"
    try:
        _git("worktree", "add", "--detach", str(path), commit)
        yield path, commit
    finally:
        with contextlib.suppress(BaseTreeError):
            _git("worktree", "remove", "--force", str(path))
        shutil.rmtree(tmp, ignore_errors=True)
        with contextlib.suppress(BaseTreeError):
            _git("worktree", "prune")


def run_in(tree: Path, script: Path, args: list[str], env: dict[str, str] | None = None,
           timeout_s: float | None = None) -> dict:
    """Run ``script`` (of this tree) with ``fsactors`` imported from ``tree`` (and ``env`` added
    to the environment); it is given ``--json PATH`` and what it writes there is returned."""
    with tempfile.TemporaryDirectory(prefix="fsactors-ab-") as d:
        out = Path(d) / "out.json"
        env = {**os.environ, **(env or {}), "PYTHONPATH": str(tree)}
        proc = subprocess.run([sys.executable, str(script), *args, "--json", str(out)], env=env,
                              cwd=str(tree), capture_output=True, text=True, timeout=timeout_s)
        if proc.returncode != 0 or not out.is_file():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            raise RuntimeError(f"{script.name} on {tree} failed (exit {proc.returncode}): "
                               + " | ".join(tail))
        return json.loads(out.read_text())
