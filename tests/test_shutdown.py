"""SIGINT (Ctrl-C) or SIGTERM to a run that drives: it stops at once, writes report.json marked
interrupted, closes run.mcap (readable with its summary) and removes its temp folders (Ray's,
with the auth token, and the data plane's sockets).

Each case is a real run in a subprocess with a clean environment; its temp folders go to a
TMPDIR of the test's own, which must be empty afterwards. SIGINT goes to the ``fsactors start``
command on the simulator; SIGTERM to a run that, as on the car, requests the E-stop first.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from fsactors.runtime.driver import TICK_WINDOW
from fsactors.runtime.interrupt import RETRY_S, Interrupt
from fsactors.runtime.session import autogroup_on

ROOT = Path(__file__).resolve().parent.parent
# the run stops, its recording closed, within STOP_S of the signal (the bound); the
# process, which then shuts Ray's processes down, exits within EXIT_S (a shared 2-core machine)
STOP_S = 2.0
EXIT_S = 8.0
CAR_LIKE = """
import sys
from pathlib import Path
from fsactors.app.mission_run import RunOptions, run_mission
def progress(p):
    print(f"t={p['t']:.2f} AS={p['as']}", file=sys.stderr, flush=True)
run_mission(RunOptions(mission="skidpad", out=Path(sys.argv[1]), estop_on_interrupt=True), progress)
"""


def test_interrupt_aborts_a_start_asks_a_drive_to_stop_and_ignores_the_teardown():
    """The handler's three phases (signals sent to this process), and the handlers restored."""
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with Interrupt() as it:
        with pytest.raises(KeyboardInterrupt):  # starting: abort
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        assert it.signal == "SIGTERM" and it.at is not None
        it.signal = None
        it.phase = "drive"
        os.kill(os.getpid(), signal.SIGINT)  # driving: the loop is asked to stop
        time.sleep(0.05)
        assert it.signal == "SIGINT"
        with pytest.raises(KeyboardInterrupt):  # and a second signal aborts
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        it.phase = "stop"
        os.kill(os.getpid(), signal.SIGTERM)  # tearing down: ignored
        time.sleep(0.05)
        assert it.signal == "SIGINT"
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_a_start_is_aborted_again_when_the_first_raise_was_lost():
    with Interrupt():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        except KeyboardInterrupt:
            pass  # as Python does where it ignores exceptions (an at-fork hook)
        with pytest.raises(KeyboardInterrupt):
            time.sleep(RETRY_S * 3)


def test_a_busy_dashboard_port_is_refused_before_ray_starts(tmp_path):
    """One line, exit 2, in seconds, and nothing left in TMPDIR (Ray never started)."""
    tmp = Path(tempfile.mkdtemp(prefix="fsa-port-", dir="/tmp"))
    busy = socket.socket()
    try:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "FSACTORS_"))}
        env.update(TMPDIR=str(tmp), FSACTORS_IPC_DIR=str(tmp))
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "fsactors.cli", "start", "--dashboard",
                            "--dashboard-port", str(port), "--out", str(tmp_path / "out")],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr[-2000:]
        assert time.monotonic() - t0 < 15
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and f"--dashboard-port {port}" in lines[0], r.stderr
        assert not list(tmp.iterdir())
    finally:
        busy.close()
        shutil.rmtree(tmp, ignore_errors=True)


def _start(case: str, out: Path, tmp: Path) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "FSACTORS_"))}
    env.update(TMPDIR=str(tmp), FSACTORS_IPC_DIR=str(tmp))
    if case == "cli":
        cmd = [sys.executable, "-m", "fsactors.cli", "start", "--mission", "skidpad",
               "--out", str(out)]
    else:
        cmd = [sys.executable, "-c", CAR_LIKE, str(out)]
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("sig,case", [(signal.SIGINT, "cli"), (signal.SIGTERM, "car_like")])
def test_a_signal_stops_a_driving_run_cleanly(sig, case):
    tmp = Path(tempfile.mkdtemp(prefix="fsa-sig-", dir="/tmp"))  # short: Ray's socket paths
    out = tmp / "out"
    try:
        proc = _start(case, out, tmp)
        lines: list[str] = []
        driving = threading.Event()

        def read() -> None:
            for line in proc.stderr:
                lines.append(line)
                if "AS=driving" in line:
                    driving.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        if not driving.wait(300):
            proc.kill()
            pytest.fail("the run never drove:\n" + "".join(lines[-40:]))
        sent = time.monotonic()
        proc.send_signal(sig)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f"still running 60 s after {sig.name}")
        exit_s = time.monotonic() - sent
        reader.join(5)
        assert exit_s < EXIT_S, "".join(lines[-30:])
        assert proc.returncode == (128 + sig.value if case == "cli" else 0)

        report = json.loads((out / "report.json").read_text())
        if case == "cli" and autogroup_on():  # the command's run in a session of its own
            assert report["session"]["how"].startswith("own: a new session")
            assert report["session"]["sid"] != proc.pid and report["session"]["leader"]
        stop = report["interrupted"]
        assert stop["signal"] == sig.name and not report["completed"]
        assert stop["stopped_after_s"] < STOP_S
        # the hosts may have run up to a tick window of 10 ms steps past the driver's view
        ahead_s = TICK_WINDOW * 0.01 + 0.02
        assert report["sim_time_s"] - ahead_s <= stop["t_s"] <= report["sim_time_s"]
        assert report["final_master_state"] in ("driving", "emergency")
        if case == "car_like":  # the AS asked for the E-stop, and the gateway sent it
            assert stop["estop_asked_t_s"] == stop["t_s"]
            assert report["estop_request_t_s"] is not None
            assert 0 <= report["estop_request_t_s"] - stop["estop_asked_t_s"] <= 0.3
        else:
            assert "estop_asked_t_s" not in stop and report["estop_request_t_s"] is None

        with open(out / "run.mcap", "rb") as f:  # closed: summary and footer written
            summary = make_reader(f).get_summary()
            assert summary is not None and summary.statistics.message_count > 1000
            last_ns = max(m.log_time for _, _, m in make_reader(f).iter_messages())
        assert last_ns / 1e9 >= stop["t_s"] - 0.2  # recorded up to the signal

        left = sorted(p.name for p in tmp.iterdir() if p.name != "out")
        assert not left, f"left behind in TMPDIR: {left}"
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
