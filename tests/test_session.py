"""The run's own session (runtime/session.py, issue 28): a command that is not a session leader
forks one, the caller's signals reach it, the caller ends as it does, and it does not outlive a
killed caller; each case is a small child process (no Ray)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from fsactors.runtime.session import autogroup_on, describe

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not autogroup_on(), reason="no autogroup scheduling here")

# the run's stand-in: own_session(), its session on stdout, then waits for a signal
CHILD = textwrap.dedent("""
    import json, os, signal, sys, time
    from fsactors.runtime.session import own_session
    got = own_session(program=sys.argv[2:3] != ["inside"])  # "inside": as a test's CLI runner
    got["pid"], got["ppid"] = os.getpid(), os.getppid()
    def stop(sig, _):
        print(json.dumps({"signal": signal.Signals(sig).name}), flush=True)
        sys.exit(int(sys.argv[1]))
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(json.dumps(got), flush=True)
    time.sleep(60)
""")


def _start(code: int = 0, as_: str = "program", **popen) -> tuple[subprocess.Popen, dict]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(code), as_], stdout=subprocess.PIPE,
                         text=True, env=env, **popen)
    return p, json.loads(p.stdout.readline())


def _alive(pid: int) -> bool:
    """Running (an orphan that ended may stay a zombie until whoever adopted it reaps it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.parametrize("sig,seen", [(signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM"),
                                      (signal.SIGHUP, "SIGTERM")])
def test_a_command_in_the_callers_session_runs_in_its_own_and_gets_the_callers_signals(sig, seen):
    p, got = _start(code=130)
    try:
        assert got["how"].startswith("own: a new session") and got["leader"]
        assert got["ppid"] == p.pid and got["pid"] != p.pid  # forked: the parent waits
        assert got["sid"] == got["pid"] != os.getsid(0)
        assert got["autogroup"] and got["autogroup"] != describe()["autogroup"]
        p.send_signal(sig)  # the terminal's Ctrl-C (or kill) reaches the parent only
        assert json.loads(p.stdout.readline()) == {"signal": seen}
        assert p.wait(10) == 130  # the parent ends with the child's status
    finally:
        p.kill()


def test_the_caller_ends_by_the_signal_that_ended_the_run():
    p, got = _start()
    try:
        os.kill(got["pid"], signal.SIGKILL)
        assert p.wait(10) == -signal.SIGKILL
    finally:
        p.kill()


def test_a_killed_caller_does_not_leave_the_run_behind():
    p, got = _start(code=0)
    try:
        p.kill()
        p.wait(10)
        assert json.loads(p.stdout.readline()) == {"signal": "SIGTERM"}  # PR_SET_PDEATHSIG
        deadline = time.monotonic() + 10
        while _alive(got["pid"]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(got["pid"])
    finally:
        if _alive(got["pid"]):
            os.kill(got["pid"], signal.SIGKILL)


def test_a_session_leader_keeps_its_session_and_does_not_fork():
    p, got = _start(start_new_session=True)
    try:
        assert got["how"] == "own: already a session leader"
        assert got["pid"] == p.pid and got["sid"] == p.pid and got["leader"]
    finally:
        p.kill()
        p.wait(10)


def test_a_caller_that_runs_the_command_inside_its_own_process_keeps_its_session():
    p, got = _start(as_="inside")
    try:
        assert got["how"].startswith("kept: called inside another program")
        assert got["pid"] == p.pid and got["sid"] == describe()["sid"]  # not forked
    finally:
        p.kill()
        p.wait(10)


def test_only_the_command_itself_counts_as_the_program(monkeypatch):
    from fsactors.runtime import session

    assert not session.started_as_command()  # pytest's process
    monkeypatch.setattr(sys, "argv", ["/venv/bin/fsactors", "start"])
    assert session.started_as_command()


def test_ctrl_c_at_a_terminal_stops_the_run_in_its_own_session(tmp_path):
    """An interactive shell on a pseudo-terminal runs the command as its foreground job; the
    terminal's Ctrl-C (SIGINT to that job's process group) reaches the run in its own session."""
    import pty
    import select

    script = tmp_path / "child.py"
    script.write_text(CHILD)
    pid, fd = pty.fork()
    if pid == 0:  # the shell, as a terminal runs it (session leader, job control on)
        os.environ["PYTHONPATH"] = str(ROOT)
        os.execvp("bash", ["bash", "--norc", "--noprofile", "-i"])
    seen = b""

    def read_until(marker: bytes, timeout: float = 30.0) -> bytes:
        nonlocal seen
        deadline = time.monotonic() + timeout
        while marker not in seen and time.monotonic() < deadline:
            if select.select([fd], [], [], 0.1)[0]:
                try:
                    seen += os.read(fd, 4096)
                except OSError:  # the shell is gone
                    break
        return seen

    try:
        # (what is read back starts with the terminal's echo of the command line)
        os.write(fd, f"{sys.executable} {script} 7; echo ended-$?\n".encode())
        assert b'"how": "own: a new session' in read_until(b'"autogroup"'), seen
        os.write(fd, b"\x03")  # Ctrl-C
        assert b'{"signal": "SIGINT"}' in read_until(b'{"signal"'), seen
        assert b"ended-7" in read_until(b"ended-7"), seen  # the shell got the run's status
    finally:
        os.write(fd, b"exit\n")
        os.close(fd)
        os.waitpid(pid, 0)
